"""`jointguard`: the command line (`serve`, `evaluate`).

`serve` starts the session loop (its own thread), the viser view (unless
`--headless`) and the HTTP API (uvicorn, in the main thread), prints both URLs
and runs until Ctrl-C or SIGTERM, then shuts everything down in reverse order.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from app.settings import POLICIES, TOKEN_ENV, AppSettings, load_settings

__all__ = ["main"]

log = logging.getLogger("jointguard")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jointguard",
        description="Collision monitor for a position-controlled humanoid from its joint signals.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser(
        "serve",
        help="run the monitor: simulated humanoid, detector, 3D view, HTTP API",
        description="Run the monitor. Prints the API and 3D view URLs; Ctrl-C stops it.",
    )
    s.add_argument("--host", default=None, help="interface to bind (default 127.0.0.1)")
    s.add_argument("--port", type=int, default=None, help="HTTP API port (default 8000; 0 = any)")
    s.add_argument("--viser-port", type=int, default=None, help="3D view port (default 8080)")
    s.add_argument("--config", type=Path, default=None, metavar="FILE", help="settings (TOML)")
    s.add_argument("--seed", type=int, default=None, help="simulator noise seed (default 0)")
    s.add_argument("--headless", action="store_true", default=None, help="no 3D view, API only")
    s.add_argument(
        "--fast", action="store_true", default=None, help="run as fast as possible, not real time"
    )
    s.add_argument(
        "--token",
        default=None,
        help=f"require this token for every mutating request (or set {TOKEN_ENV})",
    )
    s.add_argument("--policy", choices=POLICIES, default=None, help="reaction (default hold)")
    s.add_argument("--replay", type=Path, default=None, metavar="FILE.mcap", help="not yet")
    s.add_argument("--speed", type=float, default=None, help="replay speed (with --replay)")
    s.add_argument("--loop", action="store_true", help="loop the replay (with --replay)")
    s.add_argument("--record", nargs="?", const="recordings", default=None, metavar="DIR")
    s.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])

    e = sub.add_parser("evaluate", help="re-run the detector over a recording (not yet)")
    e.add_argument("file", type=Path, metavar="FILE.mcap")
    e.add_argument("--config", type=Path, default=None, metavar="FILE")
    e.add_argument("--json", type=Path, default=None, metavar="OUT")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "evaluate":
        parser.exit(
            2,
            "jointguard evaluate: not available yet (offline evaluation comes with the MCAP "
            "recordings issue)\n",
        )
    if args.replay is not None:
        parser.exit(2, "jointguard serve: --replay is not available yet (needs recordings)\n")
    if args.record is not None:
        parser.exit(2, "jointguard serve: --record is not available yet (needs recordings)\n")
    try:
        settings = load_settings(
            args.config,
            host=args.host,
            port=args.port,
            viser_port=args.viser_port,
            seed=args.seed,
            headless=args.headless,
            fast=args.fast,
            token=args.token,
            policy=args.policy,
        )
    except ValueError as e:
        parser.exit(2, f"jointguard serve: {e}\n")
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    return serve(settings, log_level=args.log_level)


def serve(settings: AppSettings, log_level: str = "info") -> int:
    """Run the monitor until a signal; returns the process exit code."""
    import uvicorn

    from app.api import create_app
    from app.session import Session

    try:
        session = Session(settings)
    except ValueError as e:  # bad detector/event settings from the config file
        print(f"jointguard serve: {e}", file=sys.stderr)
        return 2
    # The loop thread is busy (always in --fast): with CPython's default 5 ms switch interval
    # every GIL hand-over to the API/stream threads could wait that long; 0.5 ms keeps the API
    # responsive for a few percent of loop throughput.
    sys.setswitchinterval(0.0005)
    viewer = None
    try:
        # The view first: building its scene is heavy, and the loop's clock starts at 0 with
        # its first cycle, so starting it afterwards keeps start-up out of the loop's health.
        viewer = _start_viewer(session, settings)
        session.start()
        app = create_app(session, settings)
        config = uvicorn.Config(
            app, host=settings.host, port=settings.port, log_level=log_level, lifespan="off"
        )
        server = uvicorn.Server(config)
        threading.Thread(
            target=_announce, args=(server, settings, viewer), daemon=True, name="announce"
        ).start()
        # uvicorn traps SIGINT/SIGTERM while it runs and re-raises them after a graceful
        # shutdown; these handlers make that re-raise harmless so the cleanup below runs.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: None)
        server.run()
        return 0 if server.started else 1
    finally:
        if viewer is not None:
            try:
                viewer.stop()
            except Exception:
                log.exception("stopping the 3D view")
        session.close()
        print("jointguard: stopped", flush=True)


def _start_viewer(session: Any, settings: AppSettings) -> Any:
    if settings.headless:
        return None
    try:
        from web import Viewer, ViewerConfig
    except ImportError as e:
        log.warning("3D view not available (%s): running headless", e)
        return None
    viewer = Viewer(
        session,
        ViewerConfig(host=settings.host, port=settings.viser_port, token=settings.token),
    )
    viewer.start()
    return viewer


def _announce(server: Any, settings: AppSettings, viewer: Any) -> None:
    """Print the URLs once uvicorn listens (with the real port when --port 0)."""
    while not server.started:
        if server.should_exit:
            return
        time.sleep(0.02)
    port = settings.port
    for s in getattr(server, "servers", ()):
        for sock in s.sockets:
            port = sock.getsockname()[1]
    host = settings.host
    api = f"http://{host}:{port}"
    print(f"jointguard API:     {api}  (docs: {api}/docs)", flush=True)
    if viewer is not None:
        print(f"jointguard 3D view: http://{host}:{viewer.port}", flush=True)
    else:
        print("jointguard 3D view: off (--headless)", flush=True)
    if settings.token:
        print("jointguard: commands need the token (Authorization: Bearer ...)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
