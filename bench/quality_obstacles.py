"""Obstacle campaign: the robot's own motion into body-region stand-ins, per detector
setting and reaction policy (issue 13). Run: `python -m bench.quality_obstacles`.

Each scenario plays a right-arm motion (`wave`: the wave motion time-scaled; `reach`: the
arm swung forward and in at chest height; `teleop`: an operator streaming targets along the
same reach in steps) at a speed factor, into an obstacle standing in for a region (hand,
lower arm, chest, head) that is fixed (clamping) or free (transient). The obstacle is put
just ahead of the wrist where it moves fastest in an obstacle-free run of the same seed, so
the arm runs into it at its top speed. The simulator, the streaming detector and
`app.reaction.Reaction` run together as in the session loop (hold and retract act on the
cycle of the flag). Per run: the first contact's ground truth (`sim.contacts`), whether and
when the detector flagged a joint moving the link, and the peak force against the limit.

Per setting and policy: recall, median detection latency, median peak force, the share of
contacts within the region's limit, and the highest joint speed (rad/s, the fastest arm
joint's commanded speed) up to which every contact stayed within its limit. A plot of peak
force against approach speed per region with the limits drawn: docs/reports/.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import statistics
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPORTS = Path(__file__).resolve().parent.parent / "docs" / "reports"
MOTIONS = ("wave", "reach", "teleop")
REGIONS = ("hand", "lower_arm", "chest", "head")
MOUNTS = ("fixed", "free")
SPEEDS = (0.5, 1.0, 1.5)
POLICIES = ("monitor", "hold", "stop", "retract")
#: `default`: the simulator's shipped setting (`mode = "either"`); `command-aware` and
#: `residual`: its two halves alone; `paper`: the paper's preset.
SETTINGS = ("default", "command-aware", "residual", "paper")
SEED = 11
MATCH = 0.5  # s after first touch in which a flag counts as detecting it
AFTER = 0.6  # s simulated after the first touch
ARM = ("r_arm_sh_p1", "r_arm_sh_r", "r_arm_sh_p2", "r_arm_el_y", "r_arm_wr_r", "r_arm_wr_y")
#: The region's stand-in shape and size (m): full dimensions as in `ObstacleSpec.size`.
STAND_INS: dict[str, tuple[str, tuple[float, ...]]] = {
    "hand": ("sphere", (0.08,)),
    "lower_arm": ("capsule", (0.07, 0.25)),
    "chest": ("box", (0.25, 0.30, 0.30)),
    "head": ("sphere", (0.18,)),
}
_REACH = {"r_arm_sh_p1": -0.9, "r_arm_sh_r": 0.6, "r_arm_el_y": 0.6}  # rad from the default


@dataclass(frozen=True)
class Scenario:
    motion: str
    region: str
    mount: str
    speed: float
    setting: str = "default"
    policy: str = "monitor"


def _goal_fn(motion: str, speed: float) -> Callable[[float], np.ndarray]:
    """Goal pose (29,) rad at time t (s) since the start, for the scenario's motion."""
    from sim import motions, robot

    if motion == "wave":
        wave = motions.MOTION_FUNCS["wave"]
        return lambda t: wave(speed * t)
    delta = np.zeros(len(robot.JOINTS))
    for name, v in _REACH.items():
        delta[robot.index_of(name)[0]] = v
    duration = 1.5 / speed  # s for the whole reach

    if motion == "reach":
        return lambda t: (
            motions.DEFAULT + delta * 0.5 * (1 - math.cos(math.pi * min(t, duration) / duration))
        )

    def teleop(t: float) -> np.ndarray:  # four operator steps along the reach
        u = math.floor(4 * min(t, duration) / duration) / 4
        return motions.DEFAULT + delta * u

    return teleop


def _targets(goal: np.ndarray) -> dict[str, float]:
    from sim import robot

    return {j.name: float(np.clip(goal[i], j.lower, j.upper)) for i, j in enumerate(robot.JOINTS)}


def _placement(motion: str, speed: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    return _placement_cached(motion, speed)


def _placement_raw(motion: str, speed: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Where the wrist moves fastest in a free run: point (3,), unit direction (3,), the time
    (s) and the fastest arm joint's commanded speed (rad/s) over the run."""
    from sim import SimConfig, Simulator, robot

    s = Simulator(SimConfig(seed=SEED))
    goal = _goal_fn(motion, speed)
    b = s.model.body("r_arm_wr_p_link").id
    arm = robot.index_of(list(ARM))
    fastest, best_p, best_u, best_t = 0.0, np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0
    prev_des, qd_max = None, 0.0
    prev = s.data.xpos[b].copy()
    t_end = _duration(motion, speed)
    while s.t < t_end:
        s.set_targets(_targets(goal(s.t)))
        x = s.step()
        p = s.data.xpos[b].copy()
        v = (p - prev) / s.cfg.control_dt
        prev = p
        if prev_des is not None:
            qd_max = max(
                qd_max, float(np.abs(x.q_des[arm] - prev_des[arm]).max()) / s.cfg.control_dt
            )
        prev_des = x.q_des.copy()
        speed_now = float(np.linalg.norm(v))
        if s.t > 0.3 and speed_now > fastest:
            fastest, best_p, best_u, best_t = speed_now, p, v / speed_now, s.t
    return best_p, best_u, best_t, qd_max


@functools.lru_cache(maxsize=64)
def _placement_cached(motion: str, speed: float) -> tuple[Any, Any, float, float]:
    return _placement_raw(motion, speed)


def _clear_at_start(shape: str, size: tuple[float, ...], centre: np.ndarray) -> bool:
    """The obstacle touches nothing of the robot in its start pose."""
    import mujoco

    from sim import SimConfig, Simulator
    from sim.obstacles_overlap import ObstacleOverlapError

    s = Simulator(SimConfig(seed=SEED))
    try:
        s.add_obstacle(_spec(shape, size, centre, "fixed", "hand"))
    except ObstacleOverlapError:  # deep inside a link: the simulator refuses it
        return False
    mujoco.mj_forward(s.model, s.data)
    g = [s.model.geom(f"obstacle_0_{x}").id for x in ("box", "sphere", "capsule")]
    return not any(a in g or b in g for a, b in s.data.contact.geom[: s.data.ncon])


def _spec(shape: str, size: tuple[float, ...], centre: np.ndarray, mount: str, region: str):
    from sim.obstacles import ObstacleSpec

    c = tuple(float(v) for v in centre)
    return ObstacleSpec(shape, size, c, mount=mount, region=region)  # type: ignore[arg-type]


def _duration(motion: str, speed: float) -> float:
    return (2.2 if motion == "wave" else 1.6) / speed + 0.3


def run(sc: Scenario) -> dict[str, Any]:
    """One scenario: the first contact's ground truth and the detector's flag."""
    from app.reaction import Reaction
    from detector import Detector
    from sim import SimConfig, Simulator, robot

    point, unit, t_fast, qd_max = _placement(sc.motion, sc.speed)
    shape, size = STAND_INS[sc.region]
    half = 0.5 * (size[0] if shape != "box" else float(np.abs(np.asarray(size) * unit).max()))
    for gap in (0.03, 0.08, 0.15, 0.25):  # just ahead of the wrist, clear of the arm at rest
        centre = np.clip(point + unit * (half + gap), (-1.4, -1.4, 0.05), (1.4, 1.4, 2.4))
        if _clear_at_start(shape, size, centre):
            break
    else:
        return {**asdict(sc), "joint_speed": qd_max, "t_fast": t_fast, "contact": False}
    s = Simulator(SimConfig(seed=SEED))
    dt = s.cfg.control_dt
    cfg = _config(sc.setting, dt)
    ids = [j.id for j in s.joints]
    det = Detector(cfg, n_joints=len(ids), joint_ids=ids)
    terms = None
    if cfg.uses_residual:  # the shipped default fuses the momentum residual: its model terms
        from sim.dynamics import DynamicsModel, MomentumTerms

        terms = MomentumTerms(DynamicsModel(mounted=True), dt)
    reaction = Reaction([j.name for j in s.joints], sc.policy, hold_time=1.0)
    s.add_obstacle(_spec(shape, size, centre, sc.mount, sc.region))
    goal = _goal_fn(sc.motion, sc.speed)
    flags: list[tuple[float, np.ndarray]] = []
    t_stop = _duration(sc.motion, sc.speed)
    while s.t < t_stop:
        s.set_targets(_targets(goal(s.t)))
        x = s.step()
        p = b = None
        if terms is not None:
            p, b = terms.step(x.q, x.qd, q_des=x.q_des)
        out = det.step(x.q, x.qd, x.tau, x.q_des, momentum=p, beta=b)
        if out.collision.any():
            flags.append((x.t, out.collision.copy()))
        change = reaction.update(x.t, out.collision)
        if change.resume:
            s.resume(list(change.resume))
        if change.hold:
            (s.retract if sc.policy == "retract" else s.hold)(list(change.hold))
        recs = s.obstacle_contacts
        if recs:
            t_stop = min(t_stop, recs[0].t_contact + AFTER)
    row: dict[str, Any] = {**asdict(sc), "joint_speed": qd_max, "t_fast": t_fast}
    recs = s.obstacle_contacts
    if not recs:
        return {**row, "contact": False}
    c = recs[0]
    chain = {robot.joint_by_link(x) for x in robot.chain_links(c.link)}
    cols = [i for i, j in enumerate(s.joints) if j in chain]
    t_flag = next(
        (t for t, f in flags if c.t_contact - dt <= t <= c.t_contact + MATCH and f[cols].any()),
        None,
    )
    return {
        **row,
        "contact": True,
        "link": c.link,
        "peak_force": c.peak_force,
        "limit": c.limit,
        "within": c.peak_force <= c.limit,
        "approach_speed": c.approach_speed,
        "duration": (c.t_end or c.t_last) - c.t_contact,
        "impulse": c.impulse,
        "detected": t_flag is not None,
        "latency": None if t_flag is None else t_flag - c.t_contact,
        "after_flag_share": c.after_flag_share(t_flag),
        "reaction_latency": (
            None if t_flag is None or c.t_reaction is None else c.t_reaction - t_flag
        ),
    }


def _config(setting: str, dt: float):
    """The `DetectorConfig` of one of `SETTINGS` at control cycle `dt` s."""
    from detector import DetectorConfig
    from sim.robot import detector_calibration

    if setting == "paper":
        return DetectorConfig(dt=dt)
    shipped = DetectorConfig(dt=dt, **detector_calibration(True, residual=True))
    if setting == "default":
        return shipped  # what the monitor runs
    if setting == "command-aware":
        return DetectorConfig(dt=dt, **detector_calibration(True))
    if setting == "residual":
        return shipped.replace(mode="residual")
    raise ValueError(f"unknown setting {setting!r}; one of {SETTINGS}")


def scenarios(
    motions=MOTIONS,
    regions=REGIONS,
    mounts=MOUNTS,
    speeds=SPEEDS,
    settings=SETTINGS,
    policies=POLICIES,
) -> list[Scenario]:
    return [
        Scenario(m, r, mo, sp, se, p)
        for m in motions
        for r in regions
        for mo in mounts
        for sp in (speeds if m != "teleop" else speeds[:2])
        for se in settings
        for p in policies
    ]


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (setting, policy): recall, latency, peak force, share within, safe joint speed."""
    out = []
    keys = sorted({(r["setting"], r["policy"]) for r in rows})
    touched = {
        (r["motion"], r["region"], r["mount"], r["speed"], r["setting"])
        for r in rows
        if r["policy"] == "monitor" and r["contact"]
    }
    for setting, policy in keys:
        mine = [r for r in rows if r["setting"] == setting and r["policy"] == policy]
        rs = [r for r in mine if r["contact"]]
        if not rs:
            continue
        # Runs whose arm never reached the obstacle although it did without a reaction: a
        # flag (false, before any contact) held it on the way.
        stopped = sum(
            not r["contact"]
            and (r["motion"], r["region"], r["mount"], r["speed"], r["setting"]) in touched
            for r in mine
        )
        lat = [r["latency"] for r in rs if r["latency"] is not None]
        by_speed: dict[float, bool] = {}
        for r in rs:
            k = round(r["joint_speed"], 3)
            by_speed[k] = by_speed.get(k, True) and r["within"]
        safe = 0.0
        for k in sorted(by_speed):
            if not by_speed[k]:
                break
            safe = k
        out.append(
            {
                "setting": setting,
                "policy": policy,
                "contacts": len(rs),
                "held_before": stopped,
                "recall": sum(r["detected"] for r in rs) / len(rs),
                "latency_ms": 1e3 * statistics.median(lat) if lat else None,
                "peak_median": statistics.median(r["peak_force"] for r in rs),
                "peak_max": max(r["peak_force"] for r in rs),
                "within": sum(r["within"] for r in rs) / len(rs),
                "impulse_median": statistics.median(r["impulse"] for r in rs),
                "duration_median": statistics.median(r["duration"] for r in rs),
                "safe_joint_speed": safe,
            }
        )
    return out


def plot(rows: list[dict[str, Any]], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    from sim.obstacles import REGIONS as TABLE

    regions = [r for r in REGIONS if any(x["region"] == r and x["contact"] for x in rows)]
    fig, axes = plt.subplots(1, max(1, len(regions)), figsize=(4 * max(1, len(regions)), 3.6))
    axes = np.atleast_1d(axes)
    marks = {"monitor": "o", "hold": "s", "retract": "^", "stop": "x"}
    for ax, region in zip(axes, regions):
        for policy, mk in marks.items():
            for mount, colour in (("fixed", "tab:red"), ("free", "tab:blue")):
                pts = [
                    (x["approach_speed"], x["peak_force"])
                    for x in rows
                    if x["contact"]
                    and x["region"] == region
                    and x["policy"] == policy
                    and x["mount"] == mount
                    and x["setting"] == "default"
                ]
                if pts:
                    a = np.array(pts)
                    ax.scatter(
                        a[:, 0], a[:, 1], marker=mk, c=colour, s=18, label=f"{policy} {mount}"
                    )
        info = TABLE[region]
        ax.axhline(
            info.quasi_static_limit, color="tab:red", ls="--", lw=1, label="quasi-static limit"
        )
        ax.axhline(info.transient_limit, color="tab:blue", ls="--", lw=1, label="transient limit")
        ax.set_title(f"{region} (k = {info.stiffness / 1000:g} N/mm)")
        ax.set_xlabel("approach speed (m/s)")
        ax.set_ylabel("peak force (N)")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def report(rows: list[dict[str, Any]], summary: list[dict[str, Any]], seconds: float) -> str:
    lines = [
        "# Obstacle campaign (bench.quality_obstacles)",
        "",
        f"{len(rows)} runs ({sum(r['contact'] for r in rows)} with a contact), seed {SEED}, "
        f"{seconds:.0f} s wall time. Detector settings: `default` (the simulator's shipped "
        "setting, `mode = either`, as the session starts), its halves `command-aware` "
        "(the conditions) and `residual` (the momentum observer), and `paper` (the paper's "
        "preset). Limits and stiffness: docs/obstacles.md.",
        "",
        "| setting | policy | contacts | held before contact | recall | latency ms (median) | "
        "peak N (median) | peak N (max) | within limit | safe joint speed rad/s | "
        "impulse N·s (median) | contact s (median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        lat = "-" if s["latency_ms"] is None else f"{s['latency_ms']:.0f}"
        lines.append(
            f"| {s['setting']} | {s['policy']} | {s['contacts']} | {s['held_before']} | "
            f"{s['recall']:.2f} | {lat} | "
            f"{s['peak_median']:.0f} | {s['peak_max']:.0f} | {s['within']:.2f} | "
            f"{s['safe_joint_speed']:.2f} | {s['impulse_median']:.2f} | "
            f"{s['duration_median']:.3f} |"
        )
    lines += [
        "",
        "Safe joint speed: the highest commanded speed of the fastest arm joint among the "
        "scenarios up to which every contact stayed within its region's limit (0: even the "
        "slowest exceeded it). Held before contact: runs whose arm reached the obstacle "
        "under `monitor` but not under this policy (a flag before the contact, i.e. a false "
        "alarm, held the arm on its way). Recall: a flag on a joint moving the touching link "
        "within 0.5 s of the first touch.",
        "",
        "![peak force against approach speed](obstacles-force-speed.png)",
        "",
        "Recall per motion (setting default, policy monitor): "
        + ", ".join(f"{m} {_recall(_base(rows, m)):.2f}" for m in MOTIONS),
        "",
        "Per region and mount (setting default): median peak force N per policy",
        "",
        "| region | mount | " + " | ".join(POLICIES) + " | limit |",
        "|---|---|" + "---|" * len(POLICIES) + "---|",
    ]
    for region in REGIONS:
        for mount in MOUNTS:
            cells = []
            limit = None
            for p in POLICIES:
                rs = [
                    r
                    for r in rows
                    if r["contact"]
                    and r["region"] == region
                    and r["mount"] == mount
                    and r["policy"] == p
                    and r["setting"] == "default"
                ]
                cells.append(f"{statistics.median(r['peak_force'] for r in rs):.0f}" if rs else "-")
                limit = rs[0]["limit"] if rs else limit
            lines.append(f"| {region} | {mount} | {' | '.join(cells)} | {limit or '-'} |")
    return "\n".join(lines) + "\n"


def _base(rows: list[dict[str, Any]], motion: str) -> list[dict[str, Any]]:
    """The runs of `motion` with the default setting and no reaction."""
    return [
        r
        for r in rows
        if r["motion"] == motion and r["setting"] == "default" and r["policy"] == "monitor"
    ]


def _recall(rows: list[dict[str, Any]]) -> float:
    hit = [r for r in rows if r["contact"]]
    return sum(r["detected"] for r in hit) / len(hit) if hit else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--smoke", action="store_true", help="one scenario per policy (seconds)")
    ap.add_argument("--out", type=Path, default=REPORTS)
    a = ap.parse_args(argv)
    sc = (
        scenarios(("wave",), ("hand",), ("fixed",), (1.0,), ("default",))
        if a.smoke
        else scenarios()
    )
    t0 = time.monotonic()
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            rows = list(ex.map(run, sc, chunksize=4))
    else:
        rows = [run(x) for x in sc]
    summary = summarise(rows)
    a.out.mkdir(parents=True, exist_ok=True)
    name = "obstacles-smoke" if a.smoke else "obstacles-latest"
    plot(rows, a.out / ("obstacles-smoke.png" if a.smoke else "obstacles-force-speed.png"))
    text = report(rows, summary, time.monotonic() - t0)
    (a.out / f"{name}.md").write_text(text)
    (a.out / f"{name}.json").write_text(json.dumps(rows, indent=1, default=float))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
