"""Velocity, acceleration and jerk limits inside the trajectory problem of a timed path with
a controller: the finite-difference rows against hand-computed values, the bound they put on
the played spline, and a CSV path whose controller checks pass (or whose hint passes on the
first rerun)."""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from tests.conftest import TASKS, invoke


def _resolved(t, v=1.0, a=1.0, j=1.0, n=1, corners=()):
    """What `difference_limits` reads of a resolved task: times, limits, the path's corners."""
    path = SimpleNamespace(t=np.asarray(t, float), timed=True, n=len(t), corners=np.asarray(corners, float))
    return SimpleNamespace(path=path, arm=SimpleNamespace(velocity_limit=np.full(n, v), n=n),
                           motion_limits=(np.full(n, a), np.full(n, j)))


def test_difference_rows_of_a_cubic_are_its_derivatives():
    """q = t³ at uniform spacing h: the central velocity is 3t² + h², the acceleration 6t, the
    jerk 6 and the acceleration's curvature 0 (hand-computed; the rows in task time)."""
    from gcss_cli.core.sweep import MARGINS, difference_limits

    h = 0.1
    t = 0.3 + h * np.arange(9)
    q = t[:, None] ** 3
    velocity, acceleration, curvature, jerk = difference_limits(_resolved(t, 2.0, 3.0, 5.0))
    assert np.allclose(velocity.values(q)[:, 0], 3 * t[1:-1] ** 2 + h**2)
    assert np.allclose(acceleration.values(q)[:, 0], 6 * t[1:-1])
    assert np.allclose(jerk.values(q), 6.0)
    assert np.allclose(curvature.values(q), 0.0, atol=1e-9)
    assert velocity.bound[0] == MARGINS.velocity * 2.0 and acceleration.bound[0] == MARGINS.acceleration * 3.0
    assert jerk.bound[0] == MARGINS.jerk * 5.0 and curvature.bound[0] == (1 - MARGINS.acceleration) * 3.0


@pytest.mark.parametrize("corner", [4.0, 4.5])
def test_no_row_couples_the_waypoints_on_either_side_of_a_corner(corner):
    """The arm stops at a corner, so a kink there (q = |t − t_c|, its velocity jumping from −1 to
    1) is bounded by no row; every row that stays on one side keeps its coefficients (the same
    values as without the corner), and such a row of the kink is 0 (a straight line each side)."""
    from gcss_cli.core.sweep import difference_limits

    t = 0.1 * np.arange(10)
    tc = 0.1 * corner
    q = np.abs(t - tc)[:, None]
    plain = difference_limits(_resolved(t))
    cut = difference_limits(_resolved(t, corners=[corner]))
    for k, (a, b) in enumerate(zip(plain, cut)):
        start = np.arange(len(a.coeff))
        across = (start < corner - 1e-6) & (corner < start + a.order - 1e-6)
        assert across.any() and np.all(b.coeff[across] == 0)
        assert np.array_equal(b.coeff[~across], a.coeff[~across])
        if k > 0:  # (the first, the central velocity, is the slope ±1 on either side)
            assert np.allclose(b.values(q)[~across], 0.0, atol=1e-9)
            assert np.abs(a.values(q)[across]).max() > 1.0  # what the corner would have asked


def test_the_bounds_hold_the_played_splines_acceleration_at_interior_waypoints():
    """Random timed paths (uniform and non-uniform times): with a the smallest acceleration limit
    whose acceleration and curvature rows hold, the not-a-knot spline through the waypoints
    (what the controller plays) has |q̈| ≤ a at every waypoint but the first and last (q̈ is
    linear in between)."""
    from gcss_cli.core.sweep import difference_limits

    rng = np.random.default_rng(3)
    worst = 0.0
    for trial in range(300):
        n_wp = int(rng.integers(6, 25))
        h = rng.uniform(0.05, 0.2, n_wp - 1) if trial % 2 else np.full(n_wp - 1, 0.1)
        t = np.concatenate([[0.0], np.cumsum(h)])
        q = (0.01 * np.cumsum(np.cumsum(rng.normal(size=n_wp))) + 0.002 * (trial % 3) * rng.normal(size=n_wp))[:, None]
        _, acceleration, curvature, _ = difference_limits(_resolved(t))  # bounds at a = 1
        a = max(float(np.abs(lim.values(q)).max() / lim.bound[0]) for lim in (acceleration, curvature))
        m = CubicSpline(t, q[:, 0], bc_type="not-a-knot")(t, 2)
        worst = max(worst, float(np.abs(m[1:-1]).max()) / a)
    assert worst <= 1.0


def test_the_stretch_the_waypoints_need_brings_every_row_to_its_bound():
    """A random timed path too fast for its bounds: `difference_need` names c > 1, and the same
    waypoints at the times stretched by c have their largest row exactly at its bound (the
    velocity row scales as 1/c, the acceleration and its curvature as 1/c², the jerk as 1/c³);
    stretched by 0.99 c, some row is over."""
    from gcss_cli.core.sweep import difference_limits, difference_need

    rng = np.random.default_rng(5)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.1, 11))])
    q = np.cumsum(rng.normal(size=(12, 3)), axis=0)
    c, k, row, joint = difference_need(difference_limits(_resolved(t, 1.0, 2.0, 30.0, n=3)), q)
    assert c > 1.0 and k >= 0 and 0 <= row < 12 and 0 <= joint < 3
    for scale, expect in ((c, 1.0), (0.99 * c, None)):
        again = difference_need(difference_limits(_resolved(scale * t, 1.0, 2.0, 30.0, n=3)), q)[0]
        assert (np.isclose(again, expect, rtol=1e-9) if expect else again > 1.0)


def _csv_task(tmp_path, name: str, duration: float) -> object:
    """A new user's timed Panda task: 80 CSV rows over `duration` s (30 cm along y, smooth
    start and stop), the major axis across the motion, `controller: {}`; one global search."""
    t = np.linspace(0.0, duration, 80)
    y = -0.15 + 0.30 * (0.5 - 0.5 * np.cos(np.pi * t / duration))
    csv = tmp_path / f"{name}.csv"
    csv.write_text("t,x,y,z\n" + "".join(f"{ti:.6f},0.45,{yi:.6f},0.30\n" for ti, yi in zip(t, y)))
    task = (TASKS / "panda_csv_path.yaml").read_text().replace("paths/panda_line_smooth.csv", csv.name)
    task = task.replace("mode: along", "mode: perpendicular") + "solver: {searches: 1}\ncontroller: {}\n"
    path = tmp_path / f"{name}.yaml"
    path.write_text(task)
    return path


def _controller_checks(out) -> dict:
    rep = json.loads((out / "report.json").read_text())
    return {c["name"]: c for c in rep["checks"] if c["name"].startswith("controller_")}


@pytest.mark.slow
def test_a_timed_csv_path_passes_the_controller_checks_or_its_hint_does(tmp_path, runner):
    """80 rows, 8 s: the controller checks pass, or the duration the hint names passes them on
    the first rerun (the CSV's times stretched to it, as the hint says). The axis threshold is
    not what is tested (this task cannot meet 1°)."""
    out = tmp_path / "first"
    r = invoke(runner, "optimize", _csv_task(tmp_path, "first", 8.0), "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    failing = [c for c in _controller_checks(out).values() if not c["passed"]]
    limits = [c for c in failing if c["name"] in ("controller_velocity", "controller_acceleration", "controller_jerk",
                                                  "controller_waypoint_timing")]
    assert len(limits) == len(failing), [c["detail"] for c in failing]  # only the timing can be at fault
    if limits:
        hint = re.search(r"of ([0-9.]+) s fits", limits[0]["detail"])
        assert hint, limits[0]["detail"]
        out = tmp_path / "rerun"
        r = invoke(runner, "optimize", _csv_task(tmp_path, "rerun", float(hint.group(1))), "-o", out, "--no-plots",
                   "--no-recording")
        assert r.exit_code in (0, 1), r.stdout + r.stderr
    checks = _controller_checks(out)
    assert all(c["passed"] for c in checks.values()), [c["detail"] for c in checks.values() if not c["passed"]]
    assert {"controller_velocity", "controller_acceleration", "controller_jerk", "controller_waypoint_timing"} <= set(checks)
