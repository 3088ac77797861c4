"""Instructions per joint-sample of a batch `detect`, counted with valgrind.

    python -m bench.instructions [--update sliding block] [--joints 29] [--cycles 30000]
                                 [--config sim/data/detector-mounted.toml]

Time on a shared machine varies by 2× from one minute to the next; an instruction
count hardly does. For each update mode this runs `detect` (one thread, window 20,
Hampel 9, the benchmark's synthetic signals) under `valgrind --tool=cachegrind` twice,
over 100 and over 100 + `--cycles` cycles of the same data, and prints the difference
per joint-sample: the kernel's instructions and whatever else grows with the data,
not the start-up (the same within about 0.5 % from run to run). `--config`: the
`[detector]` table of a settings file instead of the paper's preset (in mode
"conditions": the synthetic signals have no model terms for the residual), e.g. the
simulator's shipped settings with their grace. On this machine the
kernel runs near the core's instruction throughput (docs/detector.md, "Where the time
goes"), so fewer instructions is less time, give or take mispredicted branches.

valgrind reports a different processor than the host's, so numba compiles the kernel
for that one: once, outside valgrind (`NUMBA_CPU_NAME` and `NUMBA_CPU_FEATURES` set to
valgrind's), into numba's on-disk cache, which the runs under valgrind then load. Needs
valgrind (`apt install valgrind`); not part of the test suite.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

BASE = 100

_CPU = "import llvmlite.binding as b; print(b.get_host_cpu_name()); " + (
    "print(b.get_host_cpu_features().flatten())"
)

_CHILD = """
import sys, tomllib
from bench.detector import synthetic
from detector import DetectorConfig, _kernel, detect
_kernel.warm()
update, joints, cycles = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
sig = synthetic({base} + int(sys.argv[4]), joints, seed=1)
table = {{}}
if sys.argv[5]:
    with open(sys.argv[5], "rb") as f:
        table = tomllib.load(f)["detector"]
    table = {{k: v for k, v in table.items() if not k.startswith("residual")}}
cfg = DetectorConfig(**{{**table, "mode": "conditions", "update": update}})
detect(*(s[:{base}] for s in sig), cfg, workers=1)  # compiled, loaded, warmed
if cycles > {base}:
    detect(*(s[:cycles] for s in sig), cfg, workers=1)
"""


def valgrind_cpu() -> dict[str, str]:
    """The environment that makes numba compile for the processor valgrind emulates."""
    out = subprocess.run(
        ["valgrind", "--tool=none", sys.executable, "-c", _CPU],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return {"NUMBA_CPU_NAME": out[0], "NUMBA_CPU_FEATURES": out[1]}


def refs(
    env: dict[str, str], update: str, joints: int, cycles: int, extra: int, config: str = ""
) -> int:
    """Instructions of the whole child process (cachegrind's `I refs`)."""
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run(
            [
                "valgrind",
                "--tool=cachegrind",
                "--cache-sim=no",
                f"--cachegrind-out-file={Path(tmp) / 'cg.out'}",
                sys.executable,
                "-c",
                _CHILD.format(base=BASE),
                update,
                str(joints),
                str(cycles),
                str(extra),
                config,
            ],
            capture_output=True,
            text=True,
            env=env,
        )
    if proc.returncode != 0:
        raise SystemExit(f"the run under valgrind failed:\n{proc.stderr[-2000:]}")
    found = re.search(r"I\s+refs:\s+([\d,]+)", proc.stderr)
    if found is None:
        raise SystemExit(f"valgrind printed no instruction count:\n{proc.stderr[-2000:]}")
    return int(found.group(1).replace(",", ""))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--update", nargs="+", default=["sliding", "block"])
    ap.add_argument("--joints", type=int, default=29)
    ap.add_argument("--cycles", type=int, default=30000, help="cycles counted beyond the first 100")
    ap.add_argument("--config", type=Path, default=None, help="a settings file's [detector]")
    args = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("bench.instructions needs valgrind (apt install valgrind)", file=sys.stderr)
        return 2
    root = str(Path(__file__).resolve().parents[1])
    # The start-up of two processes differs by up to 0.5 % of its 3.7 G instructions (its
    # hashing, the caches it loads): `--cycles` makes the difference a small part of it.
    # One BLAS thread: OpenBLAS's idle threads spin, and what they count depends on timing
    # (hundreds of instructions per joint-sample on a loaded machine).
    env = {**os.environ, **valgrind_cpu(), "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    # Compile (or load) the kernel for valgrind's processor natively: under valgrind a
    # compile takes minutes.
    subprocess.run(
        [sys.executable, "-c", "from detector import _kernel; _kernel.warm()"], env=env, check=True
    )
    config = "" if args.config is None else str(args.config.resolve())
    which = "the paper's preset" if args.config is None else f"{args.config} (conditions)"
    print(f"{args.joints} joints, {which}, one thread, {env['NUMBA_CPU_NAME']} code")
    for update in args.update:
        short = refs(env, update, args.joints, BASE, args.cycles, config)
        full = refs(env, update, args.joints, BASE + args.cycles, args.cycles, config)
        per = (full - short) / (args.cycles * args.joints)
        print(f"  {update:8} {per:8.0f} instructions per joint-sample")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
