"""Benchmark of the running monitor (run on demand, never in the tests).

    .venv/bin/python -m bench.monitor [--duration 60] [--browsers 3] [--ws 3] [--headless]
                                      [--rate HZ] [--update block|sliding]

Starts a real-time `jointguard serve` (the 3D view on unless --headless), connects
`--ws` stream clients (`WS /api/stream`) and `--browsers` headless Chromium pages on
the 3D view, hits the robot every `--hit-every` s, and reports:

- cycle compute time (median, p99) and overruns per minute, from `GET /api/health`
  over the whole measured run;
- per hit: detection latency in session time (first contact → first flag of the
  matched event on the hit's chain) and the time from first contact to that flag
  arriving in a stream client (wall clock, same machine);
- stream delivery: message rate per client and the age of messages on arrival.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, get_args

import httpx
import numpy as np
from websockets.asyncio.client import connect as ws_connect

from app.settings import settings_toml
from app.testing import CHROMIUM, CHROMIUM_FLAGS, ServerProcess
from detector import Mode

LINKS = ["r_arm_wr_p_link", "l_arm_wr_p_link", "head_p_link", "r_leg_kn_p_link"]


class StreamClient:
    """One `WS /api/stream` client recording (arrival wall time, t, wall_time, collided ids)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.rows: list[tuple[float, float, float, tuple[int, ...]]] = []
        self._stop = False

    async def run(self) -> None:
        async with ws_connect(self.url, max_queue=None, close_timeout=1) as ws:
            while not self._stop:
                msg = await ws.recv()
                now = time.time()
                s = json.loads(msg)
                self.rows.append((now, s["t"], s["wall_time"], tuple(s["collided"])))

    def stop(self) -> None:
        self._stop = True


def _run_stream_clients(clients: list[StreamClient], stop: threading.Event) -> None:
    async def main() -> None:
        tasks = [asyncio.create_task(c.run()) for c in clients]
        while not stop.is_set():
            await asyncio.sleep(0.1)
        for c in clients:
            c.stop()
        if tasks:
            await asyncio.wait(tasks, timeout=3)
        for t in tasks:
            t.cancel()

    asyncio.run(main())


def _open_browsers(url: str, n: int) -> tuple[Any, Any, list[Any]]:
    from playwright.sync_api import sync_playwright

    pw = sync_playwright().start()
    browser = pw.chromium.launch(
        executable_path=CHROMIUM,
        args=CHROMIUM_FLAGS,  # Playwright gives the browser a fresh profile directory itself
    )
    pages = []
    for _ in range(n):
        page = browser.new_page(viewport={"width": 480, "height": 360})
        page.goto(url)
        pages.append(page)
    return pw, browser, pages


def _hit_latencies(
    api: httpx.Client, robot: dict, rows: list[tuple[float, float, float, tuple[int, ...]]]
) -> list[dict[str, Any]]:
    chain_of_link = {j["link"]: j["chain"] for j in robot["joints"]}
    ids_of_chain: dict[str, set[int]] = {}
    for j in robot["joints"]:
        ids_of_chain.setdefault(j["chain"], set()).add(j["id"])
    hits = api.get("/api/hits").json()
    events = api.get("/api/events").json()
    t_rows = np.array([r[1] for r in rows])
    out = []
    for h in hits:
        if h["t_contact"] is None:
            out.append({"hit_id": h["hit_id"], "link": h["link"], "detected": False})
            continue
        chain = ids_of_chain[chain_of_link.get(h["link"], "torso")]
        firsts = [
            j["t_first"]
            for e in events
            if e["hit_id"] == h["hit_id"]
            for j in e["joints"]
            if j["id"] in chain and j["t_first"] >= h["t_contact"]
        ]
        rec: dict[str, Any] = {"hit_id": h["hit_id"], "link": h["link"], "detected": bool(firsts)}
        if firsts:
            t_flag = min(firsts)
            rec["detect_s"] = t_flag - h["t_contact"]
            # The wall time of the contact: that of the cycle it fell in, less the rest of
            # the cycle; the flag's arrival: the stream message of the flagged cycle.
            k_contact = int(np.searchsorted(t_rows, h["t_contact"]))
            k_flag = int(np.searchsorted(t_rows, t_flag - 1e-9))
            if k_contact < len(rows) and k_flag < len(rows) and abs(t_rows[k_flag] - t_flag) < 1e-6:
                wall_contact = rows[k_contact][2] - (rows[k_contact][1] - h["t_contact"])
                rec["contact_to_stream_s"] = rows[k_flag][0] - wall_contact
        out.append(rec)
    return out


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of process `pid` so far (Linux /proc), s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="measured s (wall clock)")
    p.add_argument("--ws", type=int, default=3, help="stream clients")
    p.add_argument("--browsers", type=int, default=3, help="Chromium pages on the 3D view")
    p.add_argument("--headless", action="store_true", help="no 3D view (and no browsers)")
    p.add_argument("--hit-every", type=float, default=4.0, help="s between hits")
    p.add_argument("--policy", default="hold")
    p.add_argument("--json", type=Path, default=None, help="write the figures here")
    p.add_argument("--rate", type=float, default=125.0, help="serve --rate HZ (default 125)")
    p.add_argument(
        "--update", choices=["block", "sliding"], default=None, help="detector update mode"
    )
    p.add_argument(
        "--mode", choices=list(get_args(Mode)), default=None, help="detector mode (final flag)"
    )
    args = p.parse_args()

    n_cycles = min(int(args.duration * args.rate) + 2000, 100_000)
    cfg = Path(tempfile.mkdtemp(prefix="jg-bench-")) / "bench.toml"
    detector: dict[str, Any] = {
        k: v for k, v in (("update", args.update), ("mode", args.mode)) if v
    }
    if args.mode not in (None, "conditions"):  # a residual mode: the shipped residual settings
        from sim.robot import detector_calibration

        shipped = detector_calibration(True, residual=True)
        detector = {**{k: v for k, v in shipped.items() if k.startswith("residual_")}, **detector}
    tables = {"app": {"health_window": n_cycles}, "detector": detector}  # stats: the whole run
    cfg.write_text(settings_toml(tables))
    srv_args = ["--config", str(cfg), "--policy", args.policy, "--rate", f"{args.rate:g}"]
    if args.headless:
        srv_args.append("--headless")
    else:
        srv_args += ["--viser-port", "18091"]  # viser moves on if it is taken
    srv = ServerProcess(*srv_args).start()
    pw = browser = None
    stop = threading.Event()
    try:
        api = httpx.Client(base_url=srv.url, timeout=10.0)
        robot = api.get("/api/robot").json()
        if not args.headless and args.browsers and srv.view_url:
            pw, browser, _ = _open_browsers(srv.view_url, args.browsers)
        ws_url = srv.url.replace("http://", "ws://") + "/api/stream"
        clients = [StreamClient(ws_url) for _ in range(args.ws)]
        th = threading.Thread(target=_run_stream_clients, args=(clients, stop), daemon=True)
        th.start()
        time.sleep(2.0)  # let clients connect and the view settle before measuring
        h0 = api.get("/api/health").json()
        pid = srv.pid
        cpu0 = _cpu_seconds(pid)
        t_start = time.monotonic()
        k = 0
        while (elapsed := time.monotonic() - t_start) < args.duration:
            if elapsed >= k * args.hit_every + 1.0:
                api.post("/api/hits", json={"link": LINKS[k % len(LINKS)], "intensity": "hard"})
                k += 1
            time.sleep(0.05)
        h1 = api.get("/api/health").json()
        server_cpu = (_cpu_seconds(pid) - cpu0) / (time.monotonic() - t_start)
        load = os.getloadavg()[0]
        time.sleep(1.5)  # let the last events close and match
        stop.set()
        th.join(timeout=5)
        hits = _hit_latencies(api, robot, clients[0].rows if clients else [])
    finally:
        stop.set()
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        srv.stop()

    minutes = args.duration / 60.0
    cycles = h1["cycles"] - h0["cycles"]
    detect = [h["detect_s"] for h in hits if "detect_s" in h]
    c2s = [h["contact_to_stream_s"] for h in hits if "contact_to_stream_s" in h]
    per_client = []
    for c in clients:
        rows = [r for r in c.rows if r[0] - c.rows[0][0] > 2.0] if c.rows else []
        ages = [r[0] - r[2] for r in rows]
        span = rows[-1][0] - rows[0][0] if len(rows) > 1 else float("nan")
        per_client.append(
            {
                "messages_per_s": len(rows) / span if span else 0.0,
                "age_median_ms": 1e3 * statistics.median(ages) if ages else None,
                "age_p99_ms": 1e3 * float(np.percentile(ages, 99)) if ages else None,
            }
        )
    report = {
        "duration_s": args.duration,
        "view": not args.headless,
        "browsers": 0 if args.headless else args.browsers,
        "stream_clients": args.ws,
        "policy": args.policy,
        "rate_hz": args.rate,
        "detector_update": args.update or "default",
        "detector_mode": args.mode or "default",
        "machine_load_1min": load,
        "server_cpu_cores": server_cpu,  # CPU time of the server process per wall second
        "cycles": cycles,
        "cycle_hz": cycles / args.duration,
        "compute_ms_median": h1["compute_ms"]["median"],
        "compute_ms_p99": h1["compute_ms"]["p99"],
        "compute_ms_max": h1["compute_ms"]["max"],
        "overruns": h1["overruns"] - h0["overruns"],
        "overruns_per_min": (h1["overruns"] - h0["overruns"]) / minutes,
        "stream_dropped": h1["stream_dropped"] - h0["stream_dropped"],
        "gc_collections": h1["gc"]["collections"] - h0["gc"]["collections"],
        "gc_pause_ms_max": h1["gc"]["pause_ms_max"],  # the last 60 s
        "hits": len(hits),
        "hits_detected": sum(h["detected"] for h in hits),
        "detect_ms_median": 1e3 * statistics.median(detect) if detect else None,
        "detect_ms_max": 1e3 * max(detect) if detect else None,
        "contact_to_stream_ms_median": 1e3 * statistics.median(c2s) if c2s else None,
        "contact_to_stream_ms_max": 1e3 * max(c2s) if c2s else None,
        "stream": per_client,
    }
    print(json.dumps(report, indent=2))
    if args.json:
        args.json.write_text(json.dumps({"report": report, "hits": hits}, indent=2))


if __name__ == "__main__":
    main()
