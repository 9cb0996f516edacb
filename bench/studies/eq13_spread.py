"""How far Eq. 13's Kj moves with rounding: one task of bench/compare.py's sets (by its
label), Eq. 13 (`core.initial_stiffness.choose_stiffness`) from the baseline IK
configurations and from the same configurations changed by 1e-13 rad, each start's
solver, iterations, Eq. 13 value and Kj, and the trajectory method's mean axis error
with the Kj chosen (not run by CI).

    .venv/bin/python bench/studies/eq13_spread.py "feasible 5 comp 7"
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: the shared helpers

from compare import task_set
from method_runs import run_method

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import choose_stiffness

PERTURBATION = 1e-13  # [rad], far below any tolerance of the method


def main() -> int:
    label = sys.argv[1] if len(sys.argv) > 1 else "feasible 5 comp 7"
    task = next((t for s in ("bench", "users", "hard", "feasible") for (name, t) in task_set(s, 20) if name == label),
                None)
    if task is None:
        print(f"no task labelled {label!r}", file=sys.stderr)
        return 2
    _, _, res = load_and_resolve(task)
    if res.kj_bounds is None:
        print(f"{label} gives its own Kj: Eq. 13 does not run", file=sys.stderr)
        return 2
    base = track(res)
    for eps in (0.0, PERTURBATION):
        q = base.q + eps * np.random.default_rng(0).standard_normal(base.q.shape)
        chosen = choose_stiffness(res, q)
        print(f"baseline + {eps:g} rad: Eq. 13 {chosen.objective:.4f}, Kj {np.round(chosen.kj).tolist()} [N·m/rad]")
        for s in chosen.starts:
            print(f"    {s['solver']:13s} {s['iterations']:4d} iterations, Eq. 13 {s['objective']:.4f}, "
                  f"Kj {np.round(s['kj']).tolist()}")
        run = run_method(res, chosen.kj, base.q)
        print(f"    trajectory: mean {run.axis_error_deg.mean():.2f}°, max {run.axis_error_deg.max():.2f}°")
    return 0


if __name__ == "__main__":
    sys.exit(main())
