"""The active stiffness the null-space shaping saves (docs/method.md, "Active stiffness").

Runs each task with `stiffness.active` (added as `{}` — ratio ≥ α, no bound — where the task
has none; `--min-ratio R` sets its `min_ratio` on every task, 1: the major axis alone;
`--samples N` sets every task's `trajectory.samples`) and prints, per task, the mean and largest active effort (largest eigenvalue of the
least active Cartesian stiffness [N/m]) along the baseline IK and along the optimised
trajectory, and the saving 1 − optimised/baseline mean.

    PYTHONPATH=. python scripts/active_saving.py [--min-ratio R] [--samples N] tasks/bolt_across_active.yaml ...
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml


def main(paths: list[str], min_ratio: float | None = None, samples: int | None = None) -> None:
    """Print one markdown table row per task file."""
    from gcss_cli.api.pipeline import run

    print("| task | passive axis error mean [°] | baseline effort mean / max [N/m] "
          "| optimised effort mean / max [N/m] | zero waypoints (optimised) | saving |")
    print("|---|---|---|---|---|---|")
    for p in paths:
        data = yaml.safe_load(Path(p).read_text())
        data["stiffness"].setdefault("active", {})
        if min_ratio is not None:
            data["stiffness"]["active"]["min_ratio"] = min_ratio
        if samples is not None:
            data["trajectory"]["samples"] = samples
        r = run(data, base_dir=Path(p).parent)
        s = r.active.summary() if r.active is not None else {}
        b, o = s["baseline"], s["optimized"]
        saving = s["mean_effort_saving"]
        print(f"| {Path(p).stem} | {r.axis_error_deg.mean():.2f} | {b['effort_mean_N_per_m']:.4g} / "
              f"{b['effort_max_N_per_m']:.4g} | {o['effort_mean_N_per_m']:.4g} / {o['effort_max_N_per_m']:.4g} "
              f"| {o['zero_waypoints']} of {len(r.q)} | {'—' if saving is None else f'{100 * saving:.1f} %'} |",
              flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    options: dict[str, str] = {}
    while args[:1] in (["--min-ratio"], ["--samples"]):
        options[args[0]], args = args[1], args[2:]
    main(args, float(options["--min-ratio"]) if "--min-ratio" in options else None,
         int(options["--samples"]) if "--samples" in options else None)
