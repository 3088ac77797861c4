"""The campaign's simulated runs: what each one is, simulating it once, caching it on disk.

A run is a motion (or teleop) on the mounted or free-standing robot for some
seconds, optionally with a list of hits. Its joint signals (q, qd, tau, q_des,
(T, 29)), cycle times, self-contact cycles and the hits' ground truth (contact
time, peak force, load per joint: `bench.quality_truth.HitLoads`) are stored in
one compressed npz under the cache directory, keyed by the run's spec: settings are
then scored offline on the same signals (`bench.quality`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from sim import Intensity, robot
from sim.config import MOTIONS as SIM_MOTIONS
from sim.config import MotionName

#: Bump when the simulation or what is stored changes: old cache entries are ignored.
CACHE_VERSION = 4
CACHE_DIR = Path(__file__).resolve().parent.parent / ".cache" / "quality"
#: A run's motion: one of the simulator's, or "teleop" (random operator targets on "idle").
RunMotion = Literal[MotionName, "teleop", "switch"]
#: "switch": a different scripted motion every `sim.motions.SWITCH_PERIOD` s.
MOTIONS = cast(tuple[RunMotion, ...], (*SIM_MOTIONS, "teleop", "switch"))
#: The free-standing robot's: switching motions at the smoother's limits topples it (as
#: random leg targets would), so "switch" runs mounted only.
STANDING_MOTIONS: tuple[RunMotion, ...] = tuple(m for m in MOTIONS if m != "switch")
INTENSITIES: tuple[Intensity, ...] = ("light", "medium", "hard")
#: A scheduled hit: (launch time s, link, intensity).
HitPlan = tuple[float, str, Intensity]
#: Links hit in the campaign: arms (wrist, elbow, shoulder), head, chest, legs.
HIT_LINKS = (
    "r_arm_wr_p_link",
    "l_arm_wr_p_link",
    "r_arm_el_y_link",
    "l_arm_el_y_link",
    "r_arm_sh_r_link",
    "l_arm_sh_p2_link",
    "head_p_link",
    "chest_link",
    "r_leg_hip_p_link",
    "l_leg_hip_y_link",
    "r_leg_kn_p_link",
    "l_leg_kn_p_link",
    "r_leg_an_p_link",
    "l_leg_an_r_link",
)
TELEOP_PERIOD = 1.5  # s between new operator targets
#: Teleop moves the upper body (arms, torso, head): random leg targets topple a standing robot.
TELEOP_JOINTS = tuple(j.name for j in robot.JOINTS if "_leg_" not in j.name)
WARMUP = 1.0  # s at the start of every run that is not scored (the detector's start-up)


@dataclass(frozen=True)
class RunSpec:
    """One simulated run. `hits`: (launch time s, link, intensity)."""

    motion: RunMotion
    seed: int
    mounted: bool
    duration: float
    hits: tuple[HitPlan, ...] = ()
    role: str = "report"  # "report" or "calibrate": which seeds the run belongs to

    @property
    def key(self) -> str:
        blob = json.dumps([CACHE_VERSION, asdict(self)], sort_keys=True).encode()
        digest = hashlib.sha1(blob).hexdigest()[:12]
        mount = "mounted" if self.mounted else "standing"
        kind = f"hits{len(self.hits)}" if self.hits else "free"
        return f"{self.role}-{self.motion}-{mount}-{kind}-s{self.seed}-{digest}"


def start_motion(motion: RunMotion) -> MotionName:
    """The simulator's motion a run starts in: teleop and switch start from idle."""
    return "idle" if motion in ("teleop", "switch") else motion


def hit_schedule(
    seed: int, links=HIT_LINKS, intensities=INTENSITIES, spacing: float = 1.5, start: float = 2.0
) -> tuple[HitPlan, ...]:
    """Every link × intensity once, in a seeded random order, `spacing` s apart."""
    pairs = [(lk, i) for lk in links for i in intensities]
    order = np.random.default_rng(seed + 104729).permutation(len(pairs))
    return tuple((start + spacing * k, pairs[j][0], pairs[j][1]) for k, j in enumerate(order))


def _teleop_targets(rng: np.random.Generator, free=None) -> dict[str, float]:
    """1-4 random upper-body joints, each to a random angle within ±1 rad of its default
    (inside its limits). `free(targets) -> bool`: a path check; targets that would make
    the robot touch itself are drawn again (up to 50 times)."""
    for _ in range(50):
        names = rng.choice(TELEOP_JOINTS, size=int(rng.integers(1, 5)), replace=False)
        out = {}
        for name in names:
            j = robot.joint_by_name(str(name))
            d = robot.DEFAULT_POSE.get(j.name, 0.0)
            lo, hi = max(j.lower, d - 1.0), min(j.upper, d + 1.0)
            out[j.name] = float(rng.uniform(lo, hi))
        if free is None or free(out):
            return out
    return out


class _PathCheck:
    """Whether moving the commanded pose to new targets keeps the robot off itself:
    5 poses along the straight line in joint space, each checked in a scratch MjData."""

    def __init__(self, sim) -> None:
        import mujoco

        self.mj, self.sim = mujoco, sim
        self.data = mujoco.MjData(sim.model)
        m = sim.model
        self.qadr = np.array([m.jnt_qposadr[m.joint(j.name).id] for j in robot.JOINTS])
        self.bodies = np.array([m.body(name).id for name in robot.LINKS])
        self.index = {j.name: i for i, j in enumerate(robot.JOINTS)}

    def __call__(self, targets: dict[str, float]) -> bool:
        mj, d, sim = self.mj, self.data, self.sim
        start = sim.last.q_des if sim.last is not None else sim.true_state()[0]
        goal = start.copy()
        for name, v in targets.items():
            goal[self.index[name]] = v
        for a in np.linspace(0.25, 1.0, 4):
            d.qpos[:] = sim.data.qpos
            d.qpos[self.qadr] = start + a * (goal - start)
            mj.mj_forward(sim.model, d)
            if d.ncon:
                bodies = sim.model.geom_bodyid[d.contact.geom[: d.ncon]]
                if np.isin(bodies, self.bodies).all(axis=1).any():
                    return False
        return True


def simulate(spec: RunSpec) -> dict[str, np.ndarray]:
    """Run `spec` on the simulator; the arrays stored for it (see module doc)."""
    from sim import SimConfig, Simulator
    from sim.motions import switch_plan

    from .quality_truth import HitLoads

    cfg = SimConfig(seed=spec.seed, mounted=spec.mounted, motion=start_motion(spec.motion))
    s = Simulator(cfg)
    loads = HitLoads(s)
    s.watch_hit_forces(loads)
    s.watch_self_contact()  # at every physics step: touches of a few ms are contacts too
    n_cycles = round((WARMUP + spec.duration) / cfg.control_dt)
    n = len(s.joints)
    sig = np.empty((4, n_cycles, n))
    t = np.empty(n_cycles)
    self_contact = np.zeros(n_cycles, dtype=bool)
    standing = not spec.mounted
    if standing:  # what the momentum residual needs of a floating base (sim.dynamics)
        from sim.dynamics import sole_wrenches

        base_qpos = np.empty((n_cycles, 7))
        base_qvel = np.empty((n_cycles, 6))
        sole = np.empty((n_cycles, 2, 6))
    hit_meta = {}
    # Launched when due (aimed at the link where it is then), not queued ahead: the
    # simulator bounds how many hits may wait.
    schedule = sorted(spec.hits)
    rng = np.random.default_rng(spec.seed + 7919)
    next_teleop = WARMUP if spec.motion == "teleop" else math.inf
    path_free = _PathCheck(s) if spec.motion == "teleop" else None
    switches = (
        switch_plan(spec.seed, WARMUP, n_cycles * cfg.control_dt) if spec.motion == "switch" else []
    )
    for k in range(n_cycles):
        while switches and s.t >= switches[0][0] - 1e-9:
            s.set_motion(switches.pop(0)[1])
        if s.t >= next_teleop - 1e-9:
            s.set_targets(_teleop_targets(rng, path_free))
            next_teleop += TELEOP_PERIOD
        while schedule and s.t >= WARMUP + schedule[0][0] - 1e-9:
            _, link, intensity = schedule.pop(0)
            hit_meta[s.hit(link, intensity=intensity)] = intensity
        x = s.step()
        t[k] = x.t
        sig[0, k], sig[1, k], sig[2, k], sig[3, k] = x.q, x.qd, x.tau, x.q_des
        d = s.data
        if standing:
            base_qpos[k], base_qvel[k] = d.qpos[:7], d.qvel[:6]
            sole[k] = sole_wrenches(s.model, d)
        self_contact[k] = s.self_contact_in_cycle
    recs = s.hits
    load = np.array([loads.peak(r.hit_id) for r in recs]).reshape(len(recs), n)
    extra = {}
    if standing:
        extra = {"base_qpos": base_qpos, "base_qvel": base_qvel, "sole_wrench": sole}
    return {
        **extra,
        "t": t,
        "q": sig[0],
        "qd": sig[1],
        "tau": sig[2],
        "q_des": sig[3],
        "self_contact": self_contact,
        "joint_ids": np.array(robot.JOINT_IDS),
        "hit_id": np.array([r.hit_id for r in recs], dtype=np.int64),
        "hit_link": np.array([r.link for r in recs], dtype=str),
        "hit_intensity": np.array([hit_meta[r.hit_id] for r in recs], dtype=str),
        "hit_t_contact": np.array(
            [np.nan if r.t_contact is None else r.t_contact for r in recs], dtype=float
        ),
        "hit_t_launch": np.array(
            [np.nan if r.t_launch is None else r.t_launch for r in recs], dtype=float
        ),
        "hit_peak_force": np.array([r.peak_force for r in recs], dtype=float),
        "hit_status": np.array([r.status for r in recs], dtype=str),
        "hit_load": load,
        "spec": np.array(json.dumps(asdict(spec))),
    }


def cache_path(spec: RunSpec, cache_dir: Path = CACHE_DIR) -> Path:
    return Path(cache_dir) / f"{spec.key}.npz"


def simulate_cached(spec: RunSpec, cache_dir: Path = CACHE_DIR) -> Path:
    """Simulate `spec` unless its npz is cached; the npz's path."""
    path = cache_path(spec, cache_dir)
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.nice(5)  # a background campaign yields to interactive work
    except OSError:
        pass
    arrays = simulate(spec)
    tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
    np.savez_compressed(tmp, allow_pickle=False, **arrays)  # `load` reads no pickles
    tmp.replace(path)
    return path


def load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def step_with_hits(s: Any, det: Any, terms: Any, schedule: list[Any]) -> tuple[Any, Any]:
    """Launch the hits of `schedule` ((t, link, intensity), sorted; popped) that are due, run
    one simulator cycle and the streaming detector on it (with the residual's `terms`, a
    `sim.dynamics.MomentumTerms`, or None). Returns the sample and the detector output."""
    while schedule and s.t >= schedule[0][0] - 1e-9:
        _, link, intensity = schedule.pop(0)
        s.hit(link, intensity=intensity)
    x = s.step()
    kw = {}
    if terms is not None:
        p, b = terms.step(x.q, x.qd)
        kw = {"momentum": p, "beta": b}
    return x, det.step(x.q, x.qd, x.tau, x.q_des, **kw)
