"""What clearance costs: the sweep (per-waypoint solves) with and without the scene, and the
clearance calls themselves, measured side by side in one run (docs/benchmarks.md, "Clearance").

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/clearance_cost.py
"""

from __future__ import annotations

import time

import numpy as np

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.sweep import greedy

ROUNDS = 3


def _best(fn, rounds: int = ROUNDS) -> float:
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def cost_row(name: str) -> str:
    """One table row for tasks/<name>.yaml."""
    _, _, res = load_and_resolve(f"tasks/{name}.yaml")
    base = track(res)
    kj = res.kj if res.kj is not None else np.full(res.arm.n, 500.0)
    c = res.clearance
    assert c is not None
    with_scene = _best(lambda: greedy(res, kj, base.q[0])) / res.path.n
    res.clearance = None
    without = _best(lambda: greedy(res, kj, base.q[0])) / res.path.n
    res.clearance = c
    rows = _best(lambda: [c.rows(q, res.clearance_activation) for q in base.q]) / res.path.n
    rng = np.random.default_rng(0)
    qs = np.clip(base.q[0] + 0.5 * rng.standard_normal((2000, res.arm.n)), res.arm.lower, res.arm.upper)
    clear = _best(lambda: c.clear(qs)) / len(qs)
    return (f"| {name} | {len(c.pairs)} | {1e3 * without:.3g} | {1e3 * with_scene:.3g} | "
            f"{with_scene / without:.2g} | {1e3 * rows:.2g} | {1e6 * clear:.3g} |")


def main() -> None:
    """Print, per task, the sweep's time per waypoint with and without the scene, and the
    time of one constraint evaluation and of the global search's clear test per sample."""
    print("| task | pairs | sweep / waypoint, no scene [ms] | with the scene [ms] | ratio "
          "| rows(q) [ms] | clear(q) per sample [µs] |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in ("bolt_pulling", "ur5_wiping"):
        print(cost_row(name))


if __name__ == "__main__":
    main()
