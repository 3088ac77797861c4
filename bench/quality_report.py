"""The campaign's report: markdown tables and PNG plots (matplotlib, headless)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .quality_campaign import TARGET, Results, motion_fa
from .quality_runs import MOTIONS
from .quality_settings import BY_NAME
from .quality_truth import K_NOISE, K_SIGMA

INTENSITY_ORDER = ("light", "medium", "hard")


def _pct(x: float | None) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def _ms(x: float) -> str:
    return "–" if math.isnan(x) else f"{1000 * x:.0f}"


def _fa(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.2f}"


def counts_above(runs, k_sigma: float) -> dict[str, tuple[int, int]]:
    """Per intensity, (detected, hits) over the hits whose load exceeds `k_sigma` σ of the
    joint's torque reading (`HitTruth.load_sigmas`)."""
    out: dict[str, tuple[int, int]] = {}
    for run in runs:
        for h in run.hits:
            tr = h.truth
            if tr.t_contact is None or not tr.load_sigmas > k_sigma:
                continue
            d, n = out.get(tr.intensity, (0, 0))
            out[tr.intensity] = (d + int(h.detected), n + 1)
    return out


def _above(runs, k_sigma: float) -> str:
    got = counts_above(runs, k_sigma)
    return " / ".join(_pct(got[k][0] / got[k][1]) if k in got else "–" for k in INTENSITY_ORDER)


def key_table(res: Results) -> list[str]:
    rows = [
        "| setting | light | medium | hard | latency median / p95 ms | false alarms / min "
        "(all) | worst motion / min | false alarms (count) | proximal flagged | "
        f"first flag on load path | meets targets | light / medium / hard above {K_NOISE:g}σ |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, ok, _ in res.ranking:
        s = res.summaries[name]
        fam = motion_fa(s)
        worst = max(fam.values()) if fam else math.nan
        rec = [_pct(s.recall.get(k)) for k in INTENSITY_ORDER]
        bold = "**" if name == res.winner else ""
        rows.append(
            f"| {bold}{name}{bold} | {' | '.join(rec)} | {_ms(s.latency_median)} / "
            f"{_ms(s.latency_p95)} | {_fa(s.false_alarms_per_minute)} | {_fa(worst)} | "
            f"{s.false_alarms} | {_pct(s.proximal_rate)} | {_pct(s.first_on_path_rate)} | "
            f"{'yes' if ok else 'no'} | {_above(res.runs[name], K_NOISE)} |"
        )
    return rows


def motion_table(res: Results, mount: str) -> list[str]:
    motions = [m for m in MOTIONS]
    head = "| setting | " + " | ".join(motions) + " |"
    rows = [head, "|---" * (len(motions) + 1) + "|"]
    for name, _, _ in res.ranking:
        s = res.by_mount.get(name, {}).get(mount)
        if s is None:
            continue
        cells = []
        for m in motions:
            g = f"{m}/{mount}"
            mins = s.minutes_by_group.get(g, 0.0)
            n = s.fa_by_group.get(g, 0)
            cells.append(f"{n / mins:.2f} ({n})" if mins > 0 else "–")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return rows


def minutes_table(res: Results, mount: str) -> str:
    s = res.by_mount[res.winner].get(mount)
    if s is None:
        return ""
    parts = [f"{m}: {s.minutes_by_group.get(f'{m}/{mount}', 0.0):.1f}" for m in MOTIONS]
    return ", ".join(parts)


def recall_table(res: Results) -> list[str]:
    rows = [
        "| setting | mounting | light | medium | hard | observable hits | unobservable "
        "(flagged anyway) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, _, _ in res.ranking:
        for mount, s in sorted(res.by_mount.get(name, {}).items()):
            n_obs = sum(s.counts.values())
            rec = [_pct(s.recall.get(k)) for k in INTENSITY_ORDER]
            rows.append(
                f"| {name} | {mount} | {' | '.join(rec)} | {n_obs} | {s.unobservable} "
                f"({s.unobservable_flagged}) |"
            )
    return rows


def _plots(res: Results, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n, _, _ in res.ranking]
    files = []
    # 1. False alarms against recall.
    fig, ax = plt.subplots(figsize=(7, 4.5))
    points: dict[float, list[tuple[float, str]]] = {}  # labels per false-alarm column
    for name in names:
        s = res.summaries[name]
        fa = max(s.false_alarms_per_minute, 1e-3)
        for k, mk in zip(INTENSITY_ORDER, ("v", "o", "^")):
            if k in s.recall:
                ax.scatter(
                    fa, 100 * s.recall[k], marker=mk, s=25, color=f"C{names.index(name) % 10}"
                )
        points.setdefault(round(np.log10(fa), 1), []).append((100 * s.recall.get("light", 0), name))
    for col in points.values():  # settings with the same rate: labels stacked, not piled up
        below = math.inf
        for y, name in sorted(col, reverse=True):
            fa = max(res.summaries[name].false_alarms_per_minute, 1e-3)
            below = min(y, below - 4.0)
            ax.annotate(
                name,
                (fa, y),
                xytext=(fa * 2.0, below),
                fontsize=7,
                va="center",
                arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.5"},
            )
    ax.set_xscale("log")
    ax.set_xlabel("false alarms per minute (contact-free time; 0 drawn at 1e-3)")
    ax.set_ylabel("recall % (▼ light, ● medium, ▲ hard)")
    ax.set_title("False alarms against recall per setting")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "quality-fa-recall.png", dpi=80)
    plt.close(fig)
    files.append("quality-fa-recall.png")
    # 2. Latency distributions.
    fig, ax = plt.subplots(figsize=(8, 4))
    data = [1000 * res.summaries[n].latencies for n in names]
    ax.boxplot([d if len(d) else [np.nan] for d in data], showfliers=True)
    ax.set_xticks(range(1, len(names) + 1), names, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("latency ms (first load-path flag − contact)")
    ax.set_title("Detection latency of observable hits")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(out / "quality-latency.png", dpi=80)
    plt.close(fig)
    files.append("quality-latency.png")
    # 3. Recall by intensity.
    fig, ax = plt.subplots(figsize=(8, 4))
    w = 0.27
    x = np.arange(len(names))
    for i, k in enumerate(INTENSITY_ORDER):
        ax.bar(
            x + (i - 1) * w, [100 * res.summaries[n].recall.get(k, 0) for n in names], w, label=k
        )
    ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("recall % (observable hits)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    ax.set_title("Recall by intensity")
    fig.tight_layout()
    fig.savefig(out / "quality-recall.png", dpi=80)
    plt.close(fig)
    files.append("quality-recall.png")
    return files


def missed_table(res: Results) -> list[str]:
    """The winner's missed medium and hard hits whose load exceeds `K_NOISE` σ (observable
    or not): where they were, and their largest load in σ."""
    rows: dict[tuple[str, str, str], list[float]] = {}
    for run in res.runs[res.winner]:
        for h in run.hits:
            tr = h.truth
            if tr.t_contact is None or not tr.load_sigmas > K_NOISE or h.detected:
                continue
            if tr.intensity in ("hard", "medium"):
                rows.setdefault((tr.intensity, tr.group, tr.link), []).append(tr.load_sigmas)
    if not rows:
        return []
    out = [
        f"Medium and hard hits above {K_NOISE:g}σ that `{res.winner}` missed (observable: "
        f"above {K_SIGMA:.2f}σ):",
        "",
        "| intensity | run | link | missed | largest load, σ of the reading |",
        "|---|---|---|---|---|",
    ]
    for (i, g, link), loads in sorted(rows.items()):
        shown = ", ".join(f"{x:.1f}" for x in sorted(loads))
        out.append(f"| {i} | {g} | {link} | {len(loads)} | {shown} |")
    return [*out, ""]


def _options(args) -> str:
    """The campaign's options that change what it runs, as typed."""
    if args.quick:
        return " --quick"
    opts = [f"--minutes {args.minutes:g}"] if args.minutes != 10.0 else []
    opts += [f"--seeds {args.seeds}"] if args.seeds != 3 else []
    return "".join(f" {o}" for o in opts)


def write_report(res: Results, args) -> Path:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plots = _plots(res, out)
    win = res.summaries[res.winner]
    mins = res.sim_minutes
    lines = [
        "# Detection quality: the latest campaign",
        "",
        f"Written by `python -m bench.quality{_options(args)}` on "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Every setting is scored on "
        "the same simulated runs (signals simulated once, settings run offline with "
        "`detector.detect`); reported seeds >= 100, calibration seeds < 100.",
        "",
        f"Simulated: {', '.join(f'{k} {v:.1f} min' for k, v in sorted(mins.items()))}. "
        f"Offline stage: {', '.join(f'{k} {v:.0f} s' for k, v in res.timings.items())}.",
        "",
        "Scoring (`detector/scoring.py`): a hit is detected when a joint on its load path "
        "(chain to the pelvis, plus both legs when free-standing) flags within 0.1 s of "
        "contact; flags up to 1 s after contact are the hit's (propagation); a false alarm "
        "is an event onset (flags grouped as `EventTracker`, quiet 0.3 s) outside every hit "
        "window and away from self-contact. Recall counts observable hits only: some "
        "joint's Jᵀ F, the hit's contact forces at their contact points averaged over a "
        f"control cycle, above {K_SIGMA:.2f}σ of its torque reading in some cycle, the "
        "level the reading's noise alone passes about once an hour over all joints: a "
        "load below it cannot be told from noise at the false-alarm target, by any "
        f"detector (`bench/quality_truth.py`). The key table also gives recall above "
        f"{K_NOISE:g}σ, the level of the first reports.",
        "",
        f"Targets: 0 false alarms in every motion (≤ {TARGET['fa_per_hour']:g} per hour), "
        f"recall ≥ {TARGET['hard']:.0%} hard, {TARGET['medium']:.0%} medium, "
        f"{TARGET['light']:.0%} light, median latency ≤ {1000 * TARGET['latency']:.0f} ms.",
        "",
        "## Key table (all reported runs, mounted and free-standing)",
        "",
        *key_table(res),
        "",
        "An event lasts until no joint has flagged for 0.3 s, so a setting that flags almost "
        "all the time (`paper-any`) shows about one endless false alarm per run.",
        "",
        f"Winner: **{res.winner}** — {BY_NAME[res.winner].description}. "
        f"{win.false_alarms} false alarms in {win.clear_minutes:.0f} contact-free minutes; "
        "observable hits detected: "
        + ", ".join(
            f"{k} {win.detected.get(k, 0)} of {win.counts[k]}"
            for k in INTENSITY_ORDER
            if win.counts.get(k)
        )
        + " (the table rounds: a target is met only by the counts).",
        "",
        "![false alarms against recall](quality-fa-recall.png)",
        "",
        "## False alarms per minute (count) per motion",
        "",
        f"Mounted robot (contact-free minutes per motion: {minutes_table(res, 'mounted')}):",
        "",
        *motion_table(res, "mounted"),
        "",
        f"Free-standing robot (minutes: {minutes_table(res, 'standing')}):",
        "",
        *motion_table(res, "standing"),
        "",
        "## Recall by mounting",
        "",
        *recall_table(res),
        "",
        "![recall by intensity](quality-recall.png)",
        "",
        *missed_table(res),
        "![latency](quality-latency.png)",
        "",
        "## Settings",
        "",
        "| setting | what |",
        "|---|---|",
        *[f"| {n} | {BY_NAME[n].description} |" for n, _, _ in res.ranking],
        "",
        f"`command-aware` scale fitted on the calibration runs: **{res.command_scale:g}** "
        "(false alarms there per candidate scale: "
        + ", ".join(f"{k:g}: {v}" for k, v in res.command_scale_fa.items())
        + ").",
        "",
        "Residual: the observer of the shipped `jointguard calibrate` files "
        "(`configs/residual.toml` mounted, `configs/residual-standing.toml` free-standing); "
        "thresholds 1.5 × max |r| (floor 0.1 N·m) over all calibration data: the files' "
        "(seeds 1-3, 20 s of each motion and 90 s of teleop per seed) and the campaign's "
        "contact-free calibration runs. On the servo law's torque (`residual_torque = "
        '"servo"`, keys `…/servo`: the same observer integrating the fitted servo law) the '
        "thresholds are 1.5 × max |r| of that residual on the campaign's contact-free "
        "calibration runs only (floor 0.1 N·m). Thresholds (N·m, joint ID order): "
        + "; ".join(f"{k}: {v}" for k, v in sorted(res.thresholds.items())),
        "",
    ]
    if res.closed_loop:
        from .quality_closed import closed_loop_lines

        lines += closed_loop_lines(res)
    if res.paper:
        from .quality_paper import paper_lines

        lines += paper_lines(res.paper)
    path = out / ("quality-quick.md" if args.quick else "quality-latest.md")
    path.write_text("\n".join(lines) + "\n")
    _ = plots
    return path
