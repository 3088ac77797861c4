"""`jointguard calibrate`: fit the momentum residual's per-joint thresholds on contact-free runs.

Runs the simulator (every motion of `sim.motions` and teleoperation: 1-4 random upper-body
joint targets every 1.5 s, as the quality campaign does) on calibration seeds (default 1-3,
kept apart from the campaign's reported seeds >= 100), computes the residual of the
perturbed model (`sim.dynamics`) with the observer settings asked for, and sets each joint's
threshold to `safety × max |r|` over all runs (after a warm-up second, skipping cycles near
a self-contact: those are real contacts), never below `floor` N·m. Writes a settings TOML
whose `[detector]` table `serve --config` and `evaluate --config` take.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NotRequired, TypedDict, TypeGuard, get_args

import numpy as np

from app.outputs import check_output_file, write_text_atomic

if TYPE_CHECKING:
    from detector.config import Mode, ResidualTorque
    from sim.config import MotionName
    from sim.dynamics import Stance

__all__ = ["CalibrationConfig", "CalibrationResult", "calibrate", "simulate_run", "write_toml"]

#: Where `calibrate` writes by default (its directory is created if missing, not others).
DEFAULT_OUT = Path("configs/residual.toml")
GATE_FLOOR = 0.05  # N·m, lowest servo-gate width (about 3 current units of a 20 W servo)
WARMUP = 1.0  # s not used at the start of a run (observer and motion fade-in)
TELEOP_PERIOD = 1.5  # s between operator targets
#: A joint this close to (or past) its range's end is on its end stop: a contact too.
END_STOP = 2e-3  # rad
SELF_CONTACT_GUARD = 0.5  # s of residual skipped after a self-contact (a real contact; a
# contact may also come and go between the cycle-end snapshots that see it)


@dataclass(frozen=True)
class CalibrationConfig:
    """What `calibrate` runs. Times in s; `gain` 1/s; thresholds N·m."""

    seeds: tuple[int, ...] = (1, 2, 3)
    motions: tuple[str, ...] = (
        "idle",
        "head_sweep",
        "wave",
        "squat",
        "twist",
        "teleop",
        "switch",
    )
    seconds: float = 20.0  # per motion and seed, after the warm-up
    #: Teleop and "switch" (a new scripted motion every 6 s) run longer: each joint is
    #: commanded only now and then (1-4 of 17 per target; a switch every 6 s).
    teleop_seconds: float = 90.0
    mounted: bool = True
    #: Observer gain K (1/s): 100 caught more light and medium hits than 50 with no false
    #: alarm on the campaign's calibration and held-out runs; 200 raised some
    #: (docs/detector.md, "The momentum residual").
    gain: float = 100.0
    median: int = 1
    safety: float = 1.5
    floor: float = 0.1
    mode: Mode = "residual"
    #: Fit the servo law and write the servo gate (glitches removed without delay).
    gate: bool = True
    #: The torque the observer integrates: the reading, or "servo": the fitted servo law
    #: (needs the gate; docs/detector.md "The servo law's torque").
    torque: ResidualTorque = "reading"

    def __post_init__(self) -> None:
        from sim.config import MOTIONS

        known = (*MOTIONS, "teleop", "switch")
        for m in self.motions:
            if m not in known:
                raise ValueError(f"motions: unknown motion {m!r}; known: {', '.join(known)}")
        if not self.mounted and "switch" in self.motions:
            if self.motions == CalibrationConfig.motions:  # the default: what can run
                object.__setattr__(self, "motions", tuple(m for m in self.motions if m != "switch"))
            else:
                raise ValueError(
                    "motions: 'switch' topples a free-standing robot (motion changes at the "
                    "command smoother's limits); it runs mounted only"
                )
        if not self.motions:
            raise ValueError("motions: at least one motion is needed")
        from detector.config import ResidualTorque

        if self.torque not in get_args(ResidualTorque):
            raise ValueError(
                f"torque must be one of {get_args(ResidualTorque)}, got {self.torque!r}"
            )
        if self.torque == "servo" and not self.gate:
            raise ValueError(
                "torque 'servo' integrates the fitted servo law: it needs the servo gate "
                "(not --no-gate)"
            )
        if not self.seeds or any(not isinstance(s, int) or s < 0 for s in self.seeds):
            raise ValueError(f"seeds must be non-negative integers, got {self.seeds!r}")
        for name in ("seconds", "teleop_seconds"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 1.0 <= v <= 3600.0):
                raise ValueError(f"{name} must be between 1 and 3600, got {v!r}")
        for name in ("safety", "floor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")


class DetectorSettings(TypedDict):
    """The `[detector]` table `calibrate` writes (`DetectorConfig` field names); the servo
    gate's lists (n,) only when the gate was fitted."""

    mode: Mode
    residual_gain: float
    residual_median: int
    residual_margin: float
    residual_threshold: list[float]
    residual_gate: NotRequired[list[float]]
    residual_servo_kp: NotRequired[list[float]]
    residual_servo_kv: NotRequired[list[float]]
    residual_servo_limit: NotRequired[list[float]]
    residual_torque: NotRequired[ResidualTorque]


@dataclass(frozen=True)
class CalibrationResult:
    """Thresholds (n,) N·m in JOINTS order and what they came from."""

    threshold: np.ndarray
    max_abs: np.ndarray  # (n,) max |r| over every run
    per_run: dict[str, np.ndarray] = field(default_factory=dict)  # "motion/seed" -> (n,) max
    cycles: int = 0
    skipped: int = 0  # cycles left out near self-contacts
    joint_names: tuple[str, ...] = ()
    config: CalibrationConfig = field(default_factory=CalibrationConfig)
    servo: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # kp, kv, gate (n,) each

    def detector_settings(self) -> DetectorSettings:
        c = self.config
        settings: DetectorSettings = {
            "mode": c.mode,
            "residual_gain": c.gain,
            "residual_median": c.median,
            "residual_margin": 1.0,
            "residual_threshold": [round(float(v), 4) for v in self.threshold],
        }
        if self.servo is not None:
            settings["residual_gate"] = [round(float(v), 4) for v in self.servo[2]]
            settings["residual_servo_kp"] = [round(float(v), 3) for v in self.servo[0]]
            settings["residual_servo_kv"] = [round(float(v), 4) for v in self.servo[1]]
            settings["residual_servo_limit"] = [float(v) for v in _torque_limits()]
        if c.torque != "reading":
            settings["residual_torque"] = c.torque
        return settings


def _torque_limits() -> np.ndarray:
    from sim import robot

    return np.array([j.servo_class.torque_limit for j in robot.JOINTS])


def _teleop_targets(rng: np.random.Generator) -> dict[str, float]:
    from sim import robot

    names = [j.name for j in robot.JOINTS if "_leg_" not in j.name]
    out = {}
    for name in rng.choice(names, size=int(rng.integers(1, 5)), replace=False):
        j = robot.joint_by_name(str(name))
        d = robot.DEFAULT_POSE.get(j.name, 0.0)
        out[j.name] = float(rng.uniform(max(j.lower, d - 1.0), min(j.upper, d + 1.0)))
    return out


def _is_sim_motion(name: str) -> TypeGuard[MotionName]:
    from sim import MOTIONS

    return name in MOTIONS


def simulate_run(
    motion: str, seed: int, seconds: float, mounted: bool = True
) -> dict[str, np.ndarray]:
    """One contact-free run with the residual's terms: arrays `q, qd, tau, q_des, momentum,
    beta` (T, 29) and `self_contact` (T,) bool (links touching each other, or a joint on its
    end stop: teleop targets may lie on a joint's limit); `WARMUP + seconds` of simulated
    time."""
    from sim import MOTIONS, SimConfig, Simulator, robot
    from sim.dynamics import DynamicsModel, MomentumTerms, sole_wrenches
    from sim.motions import switch_plan

    if motion in ("teleop", "switch"):
        sim_motion: MotionName = "idle"
    elif _is_sim_motion(motion):
        sim_motion = motion
    else:  # SimConfig's own check, made here so that the motion's type is known
        raise ValueError(f"SimConfig.motion must be one of {MOTIONS}, got {motion!r}")
    cfg = SimConfig(seed=seed, mounted=mounted, motion=sim_motion)
    s = Simulator(cfg)
    s.watch_self_contact()  # at every physics step: a touch of a few ms is a contact too
    stance: Stance | None = None if mounted else "right"  # as SimSource does
    terms = MomentumTerms(DynamicsModel(mounted=mounted), dt=cfg.control_dt, stance=stance)
    n_cycles = round((WARMUP + seconds) / cfg.control_dt)
    out: dict[str, np.ndarray] = {
        k: np.empty((n_cycles, len(s.joints))) for k in ("q", "qd", "tau", "q_des")
    }
    out["momentum"] = np.empty_like(out["q"])
    out["beta"] = np.empty_like(out["q"])
    out["self_contact"] = np.zeros(n_cycles, dtype=bool)
    lower = np.array([j.lower for j in robot.JOINTS]) + END_STOP
    upper = np.array([j.upper for j in robot.JOINTS]) - END_STOP
    rng = np.random.default_rng(seed + 7919)
    next_teleop = WARMUP if motion == "teleop" else math.inf
    switches = switch_plan(seed, WARMUP, n_cycles * cfg.control_dt) if motion == "switch" else []
    d = s.data
    for k in range(n_cycles):
        while switches and s.t >= switches[0][0] - 1e-9:
            s.set_motion(switches.pop(0)[1])
        if s.t >= next_teleop - 1e-9:
            s.set_targets(_teleop_targets(rng))
            next_teleop += TELEOP_PERIOD
        x = s.step()
        if mounted:
            p, b = terms.step(x.q, x.qd, q_des=x.q_des)
        else:
            wrench = sole_wrenches(s.model, d)
            p, b = terms.step(x.q, x.qd, d.qpos[:7], d.qvel[:6], wrench, x.q_des)
        out["q"][k], out["qd"][k], out["tau"][k], out["q_des"][k] = x.q, x.qd, x.tau, x.q_des
        out["momentum"][k], out["beta"][k] = p, b
        stop = bool((x.q < lower).any() or (x.q > upper).any())
        out["self_contact"][k] = stop or s.self_contact_in_cycle
    return out


def _usable(run: dict[str, np.ndarray], dt: float) -> np.ndarray:
    """(T,) bool: cycles after the warm-up and away from self-contacts and end stops."""
    use = np.ones(len(run["q"]), dtype=bool)
    use[: round(WARMUP / dt)] = False
    guard = round(SELF_CONTACT_GUARD / dt)
    for k in np.flatnonzero(run["self_contact"]):  # rare and short
        use[max(0, k - 6) : k + guard] = False
    return use


def _lstsq2(x1: np.ndarray, x2: np.ndarray, y: np.ndarray, w: np.ndarray):
    """Weighted two-column least squares `y ≈ a x1 + b x2`, per column (joint)."""
    a11, a12, a22 = (w * x1 * x1).sum(0), (w * x1 * x2).sum(0), (w * x2 * x2).sum(0)
    b1, b2 = (w * x1 * y).sum(0), (w * x2 * y).sum(0)
    det = a11 * a22 - a12 * a12
    with np.errstate(invalid="ignore", divide="ignore"):
        return (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det


def fit_servo(
    runs: Sequence[dict[str, np.ndarray]], uses: Sequence[np.ndarray], factor: float = 4.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per joint, the servo law `τ ≈ kp (q_des − q) − kv q̇` and the gate width.

    Least squares over the usable cycles with the servo below 90 % of its torque limit,
    trimmed once (samples off by more than 5× the median error, the glitches among them,
    are left out of the second pass). A joint that hardly moved in the runs (velocity
    spread < 0.05 rad/s: the fit would be ill-posed) keeps its class's nominal gains, with
    the physics step's sample delay (`kv − kp·timestep`). Gate: `factor ×` the 99th
    percentile of the law's error, at least `GATE_FLOOR`.
    """
    from sim import SimConfig, robot

    x1 = np.concatenate([r["q_des"][u] - r["q"][u] for r, u in zip(runs, uses)])
    x2 = np.concatenate([-r["qd"][u] for r, u in zip(runs, uses)])
    y = np.concatenate([r["tau"][u] for r, u in zip(runs, uses)])
    limit = np.array([j.servo_class.torque_limit for j in robot.JOINTS])
    w = (np.abs(y) < 0.9 * limit).astype(float)
    kp, kv = _lstsq2(x1, x2, y, w)
    err = np.abs(y - kp * x1 - kv * x2)
    w *= err <= 5 * np.median(err, axis=0)
    kp, kv = _lstsq2(x1, x2, y, w)
    h = SimConfig().timestep
    nominal_kp = np.array([j.servo_class.kp for j in robot.JOINTS])
    nominal_kv = np.array([j.servo_class.kv for j in robot.JOINTS]) - nominal_kp * h
    still = (x2.std(axis=0) < 0.05) | ~np.isfinite(kp) | ~np.isfinite(kv)
    kp, kv = np.where(still, nominal_kp, kp), np.where(still, nominal_kv, kv)
    err = np.abs(y - kp * x1 - kv * x2)
    sel = np.where(w > 0, err, np.nan)
    gate = np.maximum(factor * np.nanpercentile(sel, 99, axis=0), GATE_FLOOR)
    return kp, kv, gate


def calibrate(cfg: CalibrationConfig | None = None, log=None) -> CalibrationResult:
    """Run every (motion, seed) of `cfg` and fit the thresholds (see the module docstring)."""
    from detector.residual import residual_series
    from sim import robot

    cfg = cfg or CalibrationConfig()
    dt = 0.008
    n = len(robot.JOINTS)
    runs, uses, names = [], [], []
    for seed in cfg.seeds:
        for motion in cfg.motions:
            t0 = time.perf_counter()
            seconds = cfg.teleop_seconds if motion in ("teleop", "switch") else cfg.seconds
            runs.append(simulate_run(motion, seed, seconds, cfg.mounted))
            uses.append(_usable(runs[-1], dt))
            names.append(f"{motion}/{seed}")
            if log is not None:
                log(f"  {names[-1]:<14} simulated in {time.perf_counter() - t0:.1f} s")
    servo = fit_servo(runs, uses) if cfg.gate else None
    limit = _torque_limits()
    gate_args = () if servo is None else (servo[2], servo[0], servo[1], limit)
    max_abs = np.zeros(n)
    per_run: dict[str, np.ndarray] = {}
    cycles = skipped = 0
    for name, run, use in zip(names, runs, uses):
        extra = () if servo is None else (run["q"], run["qd"], run["q_des"])
        r, valid = residual_series(
            run["tau"], run["momentum"], run["beta"], cfg.gain, cfg.median, dt, *gate_args, *extra,
            torque=cfg.torque,
        )  # fmt: skip
        use = use & valid.all(axis=1)
        skipped += int((~use[round(WARMUP / dt) :]).sum())
        run_max = np.abs(r[use]).max(axis=0) if use.any() else np.zeros(n)
        per_run[name] = run_max
        max_abs = np.maximum(max_abs, run_max)
        cycles += int(use.sum())
        if log is not None:
            j = int(run_max.argmax())
            log(f"  {name:<14} max |r| {run_max[j]:.3f} N·m ({robot.JOINTS[j].name})")
    threshold = np.maximum(cfg.safety * max_abs, cfg.floor)
    return CalibrationResult(
        threshold=threshold,
        max_abs=max_abs,
        per_run=per_run,
        cycles=cycles,
        skipped=skipped,
        joint_names=tuple(j.name for j in robot.JOINTS),
        config=cfg,
        servo=servo,
    )


def write_toml(result: CalibrationResult, path: Path, extra: Sequence[str] = ()) -> None:
    """The `[detector]` table of `result` as a settings file (joint order in a comment)."""
    c = result.config
    s = result.detector_settings()
    lines = [
        "# Written by `jointguard calibrate`: momentum-residual thresholds fitted on",
        f"# contact-free runs ({', '.join(c.motions)}; seeds {', '.join(map(str, c.seeds))};",
        f"# {c.seconds:g} s each, teleop and switch {c.teleop_seconds:g} s; "
        f"{'mounted' if c.mounted else 'free-standing'} robot):",
        f"# threshold = max(safety {c.safety:g} x max |r|, {c.floor:g} N·m), per joint; "
        f"servo gate {'on' if result.servo is not None else 'off'}; the observer integrates "
        f"the {'servo law' if c.torque == 'servo' else 'torque reading'}.",
        "#   jointguard serve --config THIS_FILE",
        *extra,
        "[detector]",
        f'mode = "{s["mode"]}"',
        f"residual_gain = {float(s['residual_gain'])!r}",
        f"residual_median = {int(s['residual_median'])}",
        f"residual_margin = {float(s['residual_margin'])!r}",
        "# N·m, in joint order (THORMANG3 ID 1..29):",
        "residual_threshold = [",
    ]
    for name, thr, mx in zip(result.joint_names, s["residual_threshold"], result.max_abs):
        lines.append(f"  {float(thr)!r},  # {name} (max |r| {mx:.3f})")
    lines.append("]")
    if result.servo is not None:
        lines.append(
            "# Servo gate: a torque reading farther than residual_gate (N·m) from the fitted"
        )
        lines.append("# servo law kp·(q_des − q) − kv·q̇ is a glitch (replaced by the law's value).")
        for key in (
            "residual_gate",
            "residual_servo_kp",
            "residual_servo_kv",
            "residual_servo_limit",
        ):
            lines.append(f"{key} = [{', '.join(repr(float(v)) for v in s[key])}]")
    if "residual_torque" in s:
        lines.append("# The observer integrates the servo law's torque (not the reading).")
        lines.append(f'residual_torque = "{s["residual_torque"]}"')
    write_text_atomic(Path(path), "\n".join(lines) + "\n")


def add_calibrate_arguments(p) -> None:
    """The `jointguard calibrate` options on the argparse (sub)parser `p`."""
    from detector.config import ResidualTorque

    d = CalibrationConfig()
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="FILE",
        help="settings file to write (default configs/residual.toml)",
    )
    p.add_argument(
        "--seeds",
        default=",".join(map(str, d.seeds)),
        metavar="N,N,...",
        help="simulator seeds to calibrate on (default 1,2,3; the campaign reports seeds >= 100)",
    )
    p.add_argument(
        "--motions",
        default=",".join(d.motions),
        metavar="NAME,...",
        help="contact-free motions to run, 'teleop' and 'switch' (a new scripted motion every "
        "6 s) included (default: all)",
    )
    p.add_argument("--seconds", type=float, default=d.seconds, help="per motion and seed")
    p.add_argument(
        "--teleop-seconds", type=float, default=d.teleop_seconds, help="per teleop and switch run"
    )
    p.add_argument("--free-standing", action="store_true", help="the robot stands (unmounted)")
    p.add_argument("--gain", type=float, default=d.gain, help="observer gain K, 1/s")
    p.add_argument(
        "--median", type=int, default=d.median, help="glitch median, odd samples (default 1)"
    )
    p.add_argument(
        "--no-gate",
        action="store_true",
        help="no servo gate (then use --median 5 against the sensors' glitches)",
    )
    p.add_argument("--safety", type=float, default=d.safety, help="factor on max |r|")
    p.add_argument("--floor", type=float, default=d.floor, help="lowest threshold, N·m")
    p.add_argument(
        "--mode",
        default=d.mode,
        choices=("residual", "either", "both"),
        help="detector mode written to the file (default residual)",
    )
    p.add_argument(
        "--torque",
        default=d.torque,
        choices=get_args(ResidualTorque),
        help="torque the observer integrates: the reading (default) or the fitted servo law "
        "(what the simulator's shipped default uses: thresholds are fitted on that residual)",
    )


def _csv(name: str, text: object, kind: type) -> list:
    """A comma-separated option's items: no empty item, no repeat (ValueError naming it)."""
    items = [x.strip() for x in str(text).split(",")]
    if not all(items):
        raise ValueError(f"{name}: an empty item in {text!r} (separate items by one comma)")
    try:
        values = [kind(x) for x in items]
    except ValueError:
        what = "integers" if kind is int else "names"
        msg = f"{name} must be {what} separated by commas, got {text!r}"
        raise ValueError(msg) from None
    if len(set(values)) != len(values):
        raise ValueError(f"{name}: an item is given twice in {text!r}")
    return values


def run_calibrate(args) -> int:
    """`jointguard calibrate`: returns the exit code (2 on bad options)."""
    import sys

    from detector import DetectorConfig

    try:
        check_output_file(args.out, make_parent=args.out == DEFAULT_OUT)
        seeds = tuple(_csv("seeds", args.seeds, int))
        cfg = CalibrationConfig(
            seeds=seeds,
            motions=tuple(_csv("motions", args.motions, str)),
            seconds=float(args.seconds),
            teleop_seconds=float(args.teleop_seconds),
            mounted=not args.free_standing,
            gain=float(args.gain),
            median=int(args.median),
            safety=float(args.safety),
            floor=float(args.floor),
            mode=args.mode,
            gate=not args.no_gate,
            torque=args.torque,
        )
        # The observer settings are validated by the detector before minutes of simulation.
        DetectorConfig(
            mode=cfg.mode,
            residual_gain=cfg.gain,
            residual_median=cfg.median,
            residual_threshold=(1.0,),
        )
    except ValueError as e:
        print(f"jointguard calibrate: {e}", file=sys.stderr)
        return 2
    print(
        f"jointguard calibrate: {len(cfg.motions)} motions x {len(cfg.seeds)} seeds x "
        f"{cfg.seconds:g} s",
        flush=True,
    )
    result = calibrate(cfg, log=lambda line: print(line, flush=True))
    write_toml(result, args.out)
    worst = int(result.threshold.argmax())
    print(
        f"jointguard calibrate: wrote {args.out} ({result.cycles} cycles; thresholds "
        f"{result.threshold.min():.3f}-{result.threshold.max():.3f} N·m, highest "
        f"{result.joint_names[worst]})",
        flush=True,
    )
    return 0
