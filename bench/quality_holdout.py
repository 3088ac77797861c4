"""False alarms on held-out contact-free runs: seeds the campaign never uses.

    .venv/bin/python -m bench.quality_holdout [--base 200] [--settings either-adaptive,either]

Per base seed B: every motion and teleop, 2 minutes mounted (seeds B..B+4) and 1 minute
free-standing (B+10..B+14), simulated (and cached) as `bench.quality` does; the settings
fitted on the campaign's calibration runs exactly as there; prints each setting's false
alarms per motion. docs/detector.md quotes it for bases 200, 300, 400 and 500; the
campaign's reported seeds are 100-144 at `--minutes 30`.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

from detector import DetectorConfig

from .quality_campaign import calibrate_residual, fit_command_scale
from .quality_runs import MOTIONS, STANDING_MOTIONS, RunSpec, simulate_cached
from .quality_score import score_file
from .quality_settings import BY_NAME, Fitted
from .quality_suite import calibration_suite


def holdout_specs(base: int) -> list[RunSpec]:
    runs = [
        RunSpec(m, s, True, 120.0, (), "holdout") for m in MOTIONS for s in range(base, base + 5)
    ]
    runs += [
        RunSpec(m, s, False, 60.0, (), "holdout")
        for m in STANDING_MOTIONS
        for s in range(base + 10, base + 15)
    ]
    return runs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.quality_holdout", description=__doc__)
    p.add_argument("--base", type=int, action="append", help="base seed (>= 200; repeatable)")
    p.add_argument("--settings", default="either-adaptive,either", help="comma-separated")
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args(argv)
    bases = args.base or [200]
    names = [n for n in args.settings.split(",") if n]
    unknown = [n for n in names if n not in BY_NAME]
    if unknown or any(b < 200 for b in bases) or args.jobs < 1:
        p.error(f"settings must be of {sorted(BY_NAME)}, bases >= 200, jobs >= 1")
    specs = [s for b in bases for s in holdout_specs(b)]
    with ProcessPoolExecutor(args.jobs) as pool:
        paths = list(pool.map(simulate_cached, specs))
        cal = [simulate_cached(s) for s in calibration_suite() if not s.hits]
        thresholds = calibrate_residual(cal, pool)
        scale, _ = fit_command_scale(cal, pool)
        configs: dict[str, dict[str, DetectorConfig]] = {}
        for mount in ("mounted", "standing"):
            fit = Fitted.of(thresholds, scale, mount)
            built = {n: BY_NAME[n].build(fit) for n in names}
            configs[mount] = {n: c for n, c in built.items() if c is not None}
        jobs = [
            pool.submit(score_file, path, configs["mounted" if s.mounted else "standing"])
            for s, path in zip(specs, paths)
        ]
        count: dict[tuple[str, str, str], int] = {}
        minutes: dict[str, float] = {}
        for s, job in zip(specs, jobs):
            _, scored, _ = job.result()
            mount = "mounted" if s.mounted else "standing"
            minutes[mount] = minutes.get(mount, 0.0) + s.duration / 60.0
            for n, rs in scored.items():
                key = (n, mount, s.motion)
                count[key] = count.get(key, 0) + rs.false_alarms
    for n in names:
        for mount in ("mounted", "standing"):
            per = ", ".join(f"{m} {count.get((n, mount, m), 0)}" for m in MOTIONS)
            print(f"{n} {mount} ({minutes[mount]:.0f} min): false alarms {per}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
