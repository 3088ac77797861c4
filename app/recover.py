"""`jointguard recover FILE [-o OUT]`: mend a recording cut short by a killed writer."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_recover_arguments", "run_recover"]


def add_recover_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="the unfinished recording")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        metavar="OUT",
        help="where to write the finished copy (default FILE.recovered.mcap beside it)",
    )
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")


def run_recover(args: argparse.Namespace) -> int:
    """Exit 0 with a one-line summary; 2 with the problem on stderr."""
    from app.outputs import check_output_file
    from recordings import RecordingError
    from recordings.recover import recover

    try:
        if args.output is not None:
            check_output_file(args.output)
        r = recover(args.file, args.output, overwrite=args.force)
    except (RecordingError, ValueError) as e:
        print(f"jointguard recover: {e}", file=sys.stderr)
        return 2
    span = 0.0 if r.t_start_ns is None or r.t_end_ns is None else (r.t_end_ns - r.t_start_ns) / 1e9
    how = "the input was complete" if r.cut is None else f"read up to the cut ({r.cut})"
    print(f"jointguard recover: wrote {r.path}: {r.total} messages, {span:.3f} s; {how}")
    return 0
