"""`jointguard`: the command line (`serve`, `evaluate`, `sweep`, `simulate`, ...).

`serve` starts the session loop (its own thread), the viser view (unless
`--headless`) and the HTTP API (uvicorn, in the main thread), prints both URLs
and runs until Ctrl-C or SIGTERM, then shuts everything down in reverse order.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from app.calibrate import add_calibrate_arguments
from app.evaluate import add_evaluate_arguments
from app.recover import add_recover_arguments, run_recover
from app.replay import add_replay_arguments
from app.settings import POLICIES, TOKEN_ENV, TOKEN_FILE_ENV, AppSettings, load_settings
from app.simulate import add_simulate_arguments
from app.sweep import add_sweep_arguments

__all__ = ["main"]

log = logging.getLogger("jointguard")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jointguard",
        description="Collision monitor for a position-controlled humanoid from its joint signals.",
    )
    p.add_argument("--version", action="version", version=f"jointguard {_version()}")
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
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="control loop rate of the simulator, 10-1000 Hz in whole 1 ms physics steps "
        "(default 125 = the robot's 8 ms cycle); not with --replay (it runs at its stamps)",
    )
    s.add_argument(
        "--token",
        default=None,
        help=f"require this token for every mutating request (or set {TOKEN_ENV}; visible "
        "in ps: prefer --token-file)",
    )
    s.add_argument(
        "--token-file",
        type=Path,
        default=None,
        metavar="FILE",
        help=f"read the token from FILE (or set {TOKEN_FILE_ENV})",
    )
    s.add_argument(
        "--allow-host",
        action="append",
        default=None,
        metavar="NAME",
        help="accept requests for this Host name besides loopback (repeatable)",
    )
    s.add_argument("--policy", choices=POLICIES, default=None, help="reaction (default hold)")
    add_replay_arguments(s)
    s.add_argument(
        "--record",
        nargs="?",
        const="sessions",
        default=None,
        metavar="DIR",
        help="record the session to MCAP from the start, one file per recording in DIR "
        "(default sessions/); recordings can also be started and stopped from the API and view",
    )
    s.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])

    e = sub.add_parser(
        "evaluate",
        help="re-run the detector over recordings or robot bags offline",
        description="Re-run the detector over recordings (ours or robot bags) as fast as "
        "possible; report events and, where the file holds hits, recall, latency, false alarms.",
    )
    add_evaluate_arguments(e)

    c = sub.add_parser(
        "calibrate",
        help="fit the momentum residual's thresholds on contact-free simulated runs",
        description="Run contact-free motions and teleoperation on the simulator, fit "
        "per-joint residual thresholds and write a settings TOML for serve/evaluate --config.",
    )
    add_calibrate_arguments(c)

    r = sub.add_parser(
        "recover",
        help="rewrite an unfinished recording (a killed writer) as a finished, indexed file",
        description="Copy everything readable of an unfinished MCAP recording into a finished "
        "file with summary and index.",
    )
    add_recover_arguments(r)

    sw = sub.add_parser(
        "sweep",
        help="run every setting of a grid over an archive of recordings (local cores or Dask)",
        description="Run the batch detector with every combination of a grid of settings over "
        "recordings; report recall, latency, false alarms/h per setting, the Pareto front and "
        "the best setting as a settings file (docs/sweep.md).",
    )
    add_sweep_arguments(sw)

    sm = sub.add_parser(
        "simulate",
        help="write a synthetic archive of recordings with ground truth from the simulator",
        description="Record simulated sessions (random motions, teleoperation, mallet hits) "
        "faster than real time into OUT_DIR, with /hits ground truth.",
    )
    add_simulate_arguments(sm)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "evaluate":
        from app.evaluate import run_evaluate

        return run_evaluate(args)
    if args.command == "calibrate":
        from app.calibrate import run_calibrate

        return run_calibrate(args)
    if args.command == "recover":
        return run_recover(args)
    if args.command == "sweep":
        from app.sweep import run_sweep

        return run_sweep(args)
    if args.command == "simulate":
        from app.simulate import run_simulate

        return run_simulate(args)
    control_dt = None
    if args.rate is not None:
        from app.rate import control_dt_for_rate
        from sim.config import SimConfig

        if args.replay is not None:
            parser.exit(
                2,
                "jointguard serve: --rate is for the simulator; a --replay runs at "
                "its recording's stamps (--speed scales them)\n",
            )
        try:
            control_dt = control_dt_for_rate(args.rate, SimConfig().timestep)
        except ValueError as e:
            parser.exit(2, f"jointguard serve: {e}\n")
    try:
        settings = load_settings(
            args.config,
            control_dt=control_dt,
            host=args.host,
            port=args.port,
            viser_port=args.viser_port,
            seed=args.seed,
            headless=args.headless,
            fast=args.fast,
            token=args.token,
            token_file=args.token_file,
            policy=args.policy,
            allow_hosts=tuple(args.allow_host) if args.allow_host else None,
            record=True if args.record is not None else None,
            record_dir=Path(args.record) if args.record is not None else None,
        )
    except ValueError as e:
        parser.exit(2, f"jointguard serve: {e}\n")
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    source = None
    if args.replay is not None:
        from app.replay import open_replay

        try:
            source = open_replay(args)
        except ValueError as e:  # RecordingError included: names the file and the problem
            parser.exit(2, f"jointguard serve: --replay {e}\n")
        if source.model is None and not settings.headless:
            print(
                "jointguard: no 3D model for this robot (give --model FILE.xml): API only",
                file=sys.stderr,
            )
            settings = settings.replace(headless=True)
    return serve(settings, log_level=args.log_level, source=source)


def serve(settings: AppSettings, log_level: str = "info", source: Any = None) -> int:
    """Run the monitor until a signal (fed by `source`, default the simulator); returns the
    process exit code."""
    import uvicorn

    from app.api import create_app
    from app.health import freeze_startup_heap
    from app.session import Session

    # Nothing else is printed until the URLs: a first start compiles the detector's kernel
    # and builds the 3D scene (a minute or more on a slow machine), later ones load it.
    print("jointguard: starting (a first start compiles the detector: about a minute)", flush=True)
    try:
        session = Session(settings, source=source)
    except ValueError as e:  # bad detector/event settings from the config file
        print(f"jointguard serve: {e}", file=sys.stderr)
        return 2
    if settings.record:  # asked to record from the start: refuse to run without it
        try:
            session.recorder.prepare()
        except ValueError as e:
            session.close()
            print(f"jointguard serve: --record: {e}", file=sys.stderr)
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
        app = create_app(session, settings)
        freeze_startup_heap()  # no collector pause over it, from any thread (app.health)
        session.start()
        if settings.record:
            _start_recording(session)
        config = uvicorn.Config(
            app,
            host=settings.host,
            port=settings.port,
            log_level=log_level,
            lifespan="off",
            # Stalled clients (a stream reader that stopped reading) must not hold the
            # shutdown: after this many seconds their tasks are cancelled.
            timeout_graceful_shutdown=SHUTDOWN_GRACE,
        )
        server = _make_server_class()(config, session)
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


def _start_recording(session: Any) -> None:
    try:
        status = session.start_recording(sender="cli")
    except (ValueError, RuntimeError) as e:  # the monitor runs on without the recording
        print(f"jointguard: --record failed: {e}", file=sys.stderr, flush=True)
        return
    print(f"jointguard recording: {Path(status['dir']) / status['file']}", flush=True)


SHUTDOWN_GRACE = 1  # s given to open connections at shutdown before they are cancelled


def _make_server_class() -> type:
    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server with the monitor's signal semantics: the first SIGINT/SIGTERM
        shuts down gracefully (stream clients are told at once), a second one exits now."""

        def __init__(self, config: Any, session: Any) -> None:
            super().__init__(config)
            self._session = session

        def handle_exit(self, sig: int, frame: Any) -> None:
            if self.should_exit:
                sys.stderr.write("jointguard: second signal, exiting now\n")
                sys.stderr.flush()
                os._exit(128 + sig)
            super().handle_exit(sig, frame)
            # The stream handlers are waiting for cycles: closing the hub ends them now.
            self._session.stream.close()

    return Server


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jointguard")
    except PackageNotFoundError:
        return "0 (not installed)"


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
        ViewerConfig(
            host=settings.host,
            port=settings.viser_port,
            token=settings.token,
            allow_hosts=settings.allow_hosts,
        ),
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
