"""Scoring stored runs offline: ground truth from the npz, residual terms, every setting.

Functions here run in worker processes (`bench.quality_campaign` maps them over the runs).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from detector import DetectorConfig, detect
from detector.scoring import HitTruth, RunScore, ScoringConfig, score_run

from .quality_runs import WARMUP, load
from .quality_truth import hit_truth_arrays

SELF_CONTACT_MARGIN = 0.3  # s around a self-contact in which flags are the contact's


def spec_of(arrays: dict) -> dict:
    return json.loads(str(arrays["spec"]))


def group_of(spec: dict) -> str:
    return f"{spec['motion']}/{'mounted' if spec['mounted'] else 'standing'}"


def truths(arrays: dict, spec: dict) -> list[HitTruth]:
    return hit_truth_arrays(arrays, not spec["mounted"], group_of(spec))


def self_contact_spans(t: np.ndarray, contact: np.ndarray) -> list[tuple[float, float]]:
    """Spans (s) around runs of self-contact cycles, widened by `SELF_CONTACT_MARGIN`."""
    idx = np.flatnonzero(contact)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = idx[np.r_[0, breaks + 1]]
    ends = idx[np.r_[breaks, idx.size - 1]]
    m = SELF_CONTACT_MARGIN
    return [(float(t[a]) - m, float(t[b]) + m) for a, b in zip(starts, ends)]


#: Bump when `sim.dynamics` changes what it computes: cached terms and residual flags go.
TERMS_VERSION = 3


def terms_path(path: Path) -> Path:
    return path.with_name(f"terms{TERMS_VERSION}-{path.name}")


def terms(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Momentum and β `(T, 29)` of the perturbed model for the run at `path` (cached)."""
    tp = terms_path(path)
    if tp.exists():
        with np.load(tp) as z:
            return z["p"], z["beta"]
    from sim.dynamics import offline_terms

    a = load(path)
    mounted = bool(spec_of(a)["mounted"])
    src = {"q": a["q"], "qd": a["qd"], "q_des": a["q_des"]}
    if not mounted:
        src.update(base_qpos=a["base_qpos"], base_qvel=a["base_qvel"], sole_wrench=a["sole_wrench"])
    p, beta = offline_terms(src, mounted=mounted, model=_model(mounted))
    tmp = tp.with_suffix(".tmp.npz")
    np.savez(tmp, p=p, beta=beta)
    tmp.replace(tp)
    return p, beta


_MODELS: dict[bool, object] = {}


def _model(mounted: bool):
    from sim.dynamics import DynamicsModel

    if mounted not in _MODELS:
        _MODELS[mounted] = DynamicsModel(mounted=mounted)
    return _MODELS[mounted]


def residual_max(path: Path, cfgs: dict[bool, DetectorConfig]) -> tuple[bool, np.ndarray]:
    """(mounted, max |r| per joint) of the residual of `cfgs[mounted]` (its thresholds
    unused) over a contact-free run, after the warm-up and away from self-contacts: what
    the residual thresholds are fitted on."""
    a = load(path)
    cfg = cfgs[bool(spec_of(a)["mounted"])]
    p, beta = terms(path)
    big = cfg.replace(residual_threshold=(1e9,) * a["q"].shape[1])
    s = detect(a["q"], a["qd"], a["tau"], a["q_des"], big, a["joint_ids"], momentum=p, beta=beta)
    r, valid = s.residual, s.joint_ready
    t = a["t"]
    keep = t >= WARMUP + 0.5
    for lo, hi in self_contact_spans(t, a["self_contact"]):
        keep &= ~((t >= lo) & (t <= hi))
    r = np.where(valid & keep[:, None], np.abs(r), 0.0)
    return bool(spec_of(a)["mounted"]), r.max(axis=0)


def _flags_path(path: Path, cfg: DetectorConfig) -> Path:
    key = {**cfg.to_dict(), "terms": TERMS_VERSION if cfg.uses_residual else 0}
    blob = json.dumps(key, sort_keys=True).encode()
    return path.parent / "flags" / f"{path.stem}-{hashlib.sha1(blob).hexdigest()[:12]}.npy"


def flags_of(path: Path, a: dict, cfg: DetectorConfig, p, beta) -> np.ndarray:
    """Final flags `(T, n)` of `cfg` over the stored run (cached, bit-packed, on disk)."""
    fp = _flags_path(path, cfg)
    n = a["q"].shape[1]
    if fp.exists():
        return np.unpackbits(np.load(fp), axis=1, count=n).astype(bool)
    kw = {"momentum": p, "beta": beta} if cfg.uses_residual else {}
    s = detect(a["q"], a["qd"], a["tau"], a["q_des"], cfg, a["joint_ids"], **kw)
    fp.parent.mkdir(exist_ok=True)
    tmp = fp.with_suffix(f".tmp{id(cfg)}.npy")
    np.save(tmp, np.packbits(s.collision, axis=1))
    tmp.replace(fp)
    return s.collision.copy()  # alone: the Series' other fields share its buffer


def _residual_part(cfg: DetectorConfig) -> DetectorConfig:
    """The residual-only setting with `cfg`'s observer and what its flag reads of the rest
    (the grace, for the adaptive limit); the conditions do not matter."""
    keep = ("dt", "window", "grace", "grace_jerk", "grace_trigger")
    res = {f: getattr(cfg, f) for f in cfg.to_dict() if f.startswith("residual_") or f in keep}
    return DetectorConfig(mode="residual", **res)


def scale_false_alarms(path: Path, base: DetectorConfig, scales) -> dict[float, int]:
    """False alarms of `base` with thresholds × each of `scales` over the run at `path`,
    from ONE detector pass (scale 1, floor 0): thresholds `max(T·b·s, floor·b)` for each
    scale, up to rounding at exact ties (for fitting only; reported runs use `detect`)."""
    from detector.command import grace_series
    from detector.identify import fuse

    a = load(path)
    spec = spec_of(a)
    t = a["t"]
    start = np.searchsorted(t, WARMUP)
    one = base.replace(scale=(1.0, 1.0, 1.0), floor=(0.0, 0.0, 0.0))
    s = detect(a["q"], a["qd"], a["tau"], a["q_des"], one, a["joint_ids"])
    own, boost = grace_series(a["q_des"], base)
    floor = np.asarray(base.floor) * boost[..., None]
    hits = truths(a, spec)
    exclude = self_contact_spans(t, a["self_contact"])
    out = {}
    for sc in scales:
        thr = np.maximum(s.thresholds * sc, floor)
        cond = (s.values > thr) & s.joint_ready[..., None]
        flags = fuse(cond, base.fusion) & ~own & ~s.fault & s.ready[:, None]
        run = score_run(t[start:], flags[start:], a["joint_ids"], hits, exclude=exclude)
        out[sc] = run.false_alarms
    return out


def score_file(
    path: Path, configs: dict[str, DetectorConfig], scoring: ScoringConfig | None = None
) -> tuple[dict, dict[str, RunScore], dict[str, np.ndarray]]:
    """Every setting of `configs` over the run at `path`: (spec, {name: RunScore},
    {name: (T, n) flags packed along the joints}) — scored after the warm-up."""
    a = load(path)
    spec = spec_of(a)
    t = a["t"]
    hits = truths(a, spec)
    exclude = self_contact_spans(t, a["self_contact"])
    start = np.searchsorted(t, WARMUP)
    need_terms = any(c.uses_residual for c in configs.values())
    p = beta = None
    if need_terms:
        p, beta = terms(path)
    out: dict[str, RunScore] = {}
    packed: dict[str, np.ndarray] = {}
    for name, cfg in configs.items():
        if cfg.mode == "either":
            # Exactly the OR of the two flags `detect` would fuse (no faults in these runs):
            # both halves are cached as settings of their own.
            parts = (cfg.replace(mode="conditions"), _residual_part(cfg))
            flags = flags_of(path, a, parts[0], p, beta) | flags_of(path, a, parts[1], p, beta)
            flags = flags[start:]
        else:
            flags = flags_of(path, a, cfg, p, beta)[start:]
        out[name] = score_run(
            t[start:], flags, a["joint_ids"], hits, scoring, group=group_of(spec), exclude=exclude
        )
        packed[name] = np.packbits(flags, axis=1)
    return spec, out, packed
