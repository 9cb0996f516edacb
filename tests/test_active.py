"""The least active stiffness (model/active.py) and its stage (core/active.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from gcss_cli.model import active, ellipse


def _rotation(phi: float) -> np.ndarray:
    return np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])


def test_plane_matches_the_hand_computed_root():
    # K_p = [[p, r], [r, s]] in the frame (a, b), turned by 30°: the least x solves
    # x² + (p − αs)x − αr² = 0 (x ≥ |r|), and K_a = [[x, −r], [−r, r²/x]] in that frame
    p, s, r, alpha = 10.0, 4.0, 3.0, 2.0
    x = (-(p - alpha * s) + np.sqrt((p - alpha * s) ** 2 + 4 * alpha * r * r)) / 2  # 3.3589
    rot = _rotation(np.deg2rad(30))
    k_p = rot @ np.array([[p, r], [r, s]]) @ rot.T
    a = rot[:, 0]
    k_a = active.least_active(k_p, a, alpha, margin=0.0)
    expected = rot @ np.array([[x, -r], [-r, r * r / x]]) @ rot.T
    np.testing.assert_allclose(k_a, expected, rtol=1e-12, atol=1e-12)
    assert active.effort(k_a) == pytest.approx(x + r * r / x, rel=1e-12)  # 6.0384 N/m
    e = active.total_ellipse(k_p + k_a)
    assert ellipse.axis_angle(e.major, a) < 1e-7
    assert e.ratio == pytest.approx(alpha, rel=1e-12)


def _brute_force(k_p: np.ndarray, a: np.ndarray, alpha: float, rng, starts: int = 4) -> float:
    """The least trace of K_a = LLᵀ meeting the same conditions, by SLSQP from random starts."""
    m = len(a)
    _, _, vt = np.linalg.svd(a[None])
    b = vt[1:]

    def k_a(v):
        lo = np.zeros((m, m))
        lo[np.tril_indices(m)] = v
        return lo @ lo.T

    def ratio(v):
        k = k_p + k_a(v)
        return np.linalg.eigvalsh((a @ k @ a) / alpha * np.eye(m - 1) - b @ k @ b.T)

    cons = [{"type": "eq", "fun": lambda v: b @ (k_p + k_a(v)) @ a}, {"type": "ineq", "fun": ratio}]
    best = np.inf
    for _ in range(starts):
        sol = minimize(lambda v: np.trace(k_a(v)), rng.standard_normal(m * (m + 1) // 2), constraints=cons,
                       method="SLSQP", options={"maxiter": 500, "ftol": 1e-12})
        v = sol.x
        if np.abs(b @ (k_p + k_a(v)) @ a).max() < 1e-7 and ratio(v).min() > -1e-7:
            best = min(best, float(np.trace(k_a(v))))
    return best


@pytest.mark.parametrize("m", [2, 3])
def test_least_active_is_no_larger_than_a_brute_force_search(m):
    rng = np.random.default_rng(7 + m)
    g = rng.standard_normal((m, m))
    k_p = g @ g.T + 0.1 * np.eye(m)
    a = rng.standard_normal(m)
    a /= np.linalg.norm(a)
    k_a = active.least_active(k_p, a, 5.0)
    w = np.linalg.eigvalsh(k_a)
    assert w[0] >= -1e-12 * w[-1]  # PSD; rank one: trace = largest eigenvalue
    assert np.trace(k_a) == pytest.approx(active.effort(k_a), rel=1e-9)
    e = active.total_ellipse(k_p + k_a)
    assert ellipse.axis_angle(e.major, a) < 1e-7 and e.ratio >= 5.0
    brute = _brute_force(k_p, a, 5.0, rng)
    assert np.isfinite(brute) and active.effort(k_a) <= brute * (1 + 1e-6)


def test_zero_where_the_passive_stiffness_meets_the_task():
    d = np.array([1.0, 0.0])
    rot = _rotation(np.deg2rad(0.05))
    k_p = rot @ np.diag([20.0, 1.0]) @ rot.T  # ratio 20, major axis 0.05° off d
    js = np.linalg.cholesky(np.linalg.inv(k_p))  # J_S J_Sᵀ = K_p⁻¹: with Kj = 1 its stiffness is K_p
    assert np.array_equal(active.waypoint_active(js, np.ones(2), d, "along", 10.0, np.deg2rad(0.1)), np.zeros((2, 2)))
    # α above its ratio asks nothing where the axis is met (the passive result passes as it is) ...
    assert np.array_equal(active.waypoint_active(js, np.ones(2), d, "along", 30.0, np.deg2rad(0.1)), np.zeros((2, 2)))
    # ... a threshold below its 0.05° does, and the total then reaches α too
    k_a = active.waypoint_active(js, np.ones(2), d, "along", 30.0, np.deg2rad(0.01))
    e = active.total_ellipse(k_p + k_a)
    assert active.effort(k_a) > 0 and e.ratio >= 30.0 and ellipse.axis_angle(e.major, d) < 1e-7


def test_perpendicular_in_3d_puts_the_axis_in_the_normal_plane():
    rng = np.random.default_rng(3)
    g = rng.standard_normal((3, 3))
    k_p = g @ g.T + 0.1 * np.eye(3)
    d = np.array([0.0, 0.6, 0.8])
    a = active.target_axis(k_p, d, "perpendicular")
    assert abs(a @ d) < 1e-12
    # the passive stiffness's stiffest direction within the plane: no unit vector there is stiffer
    for phi in np.linspace(0, np.pi, 37):
        u = np.cos(phi) * np.array([1.0, 0, 0]) + np.sin(phi) * np.array([0, 0.8, -0.6])
        assert u @ k_p @ u <= a @ k_p @ a + 1e-12
    js, kj = np.linalg.cholesky(np.linalg.inv(k_p)), np.ones(3)
    k_a = active.waypoint_active(js, kj, d, "perpendicular", 8.0, np.deg2rad(1.0))
    e = active.total_ellipse(k_p + k_a)
    assert ellipse.axis_error(ellipse.axis_angle(e.major, d), "perpendicular") < 1e-7 and e.ratio >= 8.0


def test_the_joint_space_image_gives_the_same_total_stiffness():
    # J_Sᵀ K_a J_S added to diag(Kj): the compliance J_S (Kj + J_Sᵀ K_a J_S)⁻¹ J_Sᵀ is (K_p + K_a)⁻¹
    rng = np.random.default_rng(5)
    js, kj = rng.standard_normal((2, 7)), rng.uniform(20, 1200, 7)
    k_p = active.passive_stiffness(js, kj)
    k_a = active.least_active(k_p, np.array([0.6, 0.8]), 10.0)
    joint = np.diag(kj) + js.T @ k_a @ js
    np.testing.assert_allclose(np.linalg.inv(js @ np.linalg.solve(joint, js.T)), k_p + k_a, rtol=1e-9)


def _run_into(tmp_path, name: str, **changes):
    from gcss_cli.api.pipeline import run
    from gcss_cli.output.files import write_run
    from tests.conftest import write_task

    task = write_task(tmp_path, "bolt_pulling", name, **changes)
    r = run(task)
    write_run(r, tmp_path / name, plots=False, recording=False)
    return r, tmp_path / name


ACROSS = {"stiffness.mode": "perpendicular", "trajectory.samples": 12, "trajectory.duration": None,
          "verify.max_axis_error_deg": 1.0, "stiffness.active": {"max_eigenvalue": 1e5},
          "simulate": {"scenarios": ["gcss"], "duration": 0.3, "hold": 0.1, "probe": {"waypoints": 3}}}


@pytest.fixture(scope="module")
def across(tmp_path_factory):
    """The bolt path with the major axis ACROSS the motion and the paper's Kj (made for along),
    12 waypoints, untimed, with `stiffness.active`: the run and its output folder."""
    return _run_into(tmp_path_factory.mktemp("across"), "across", **ACROSS)


def test_bolt_across_the_motion_total_meets_the_task_recomputed_from_the_files(across):
    # the passive shaping misses by tens of degrees; passive + active meets the task everywhere
    import csv
    import json

    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.model.kinematics import kinematics

    r, out = across
    assert r.passed
    _, _, res = load_and_resolve(out / "task.yaml")
    with open(out / "joints.csv") as f:
        q = np.array([[float(v) for v in row[1:]] for row in list(csv.reader(f))[1:]])
    rows = np.loadtxt(out / "active_stiffness.csv", delimiter=",", skiprows=1)
    kj = np.asarray(json.loads((out / "report.json").read_text())["kj"])
    errors, passive_errors = [], []
    for i in range(len(q)):
        jv = kinematics(res.arm, q[i]).jv[:2]  # space xy
        k_p = np.linalg.inv(jv @ np.diag(1 / kj) @ jv.T)
        k_a = np.array([[rows[i, 1], rows[i, 2]], [rows[i, 2], rows[i, 4]]])  # k_xx, k_xy, k_yy
        assert np.allclose(rows[i, [3, 5, 6]], 0.0)  # nothing outside the stiffness space
        w_a = np.linalg.eigvalsh(k_a)
        assert w_a[0] >= -1e-9 * w_a[-1] and w_a[-1] <= 1e5
        assert rows[i, 7] == pytest.approx(w_a[-1], rel=1e-9, abs=1e-9)
        for k, errs in ((k_p + k_a, errors), (k_p, passive_errors)):
            w, v = np.linalg.eigh(k)
            d = res.desired[i]
            errs.append(90.0 - np.rad2deg(np.arcsin(min(1.0, abs(v[0, -1] * d[1] - v[1, -1] * d[0])))))
            if errs is errors:
                assert w[-1] / w[0] >= 10.0
    assert max(errors) <= 1.0 and np.mean(passive_errors) > 10.0
    report = json.loads((out / "report.json").read_text())["active"]
    assert report["optimized"]["effort_mean_N_per_m"] < report["baseline"]["effort_mean_N_per_m"]


def test_bolt_example_needs_no_active_stiffness_and_is_unchanged(tmp_path):
    # the bolt example meets its axis alone: with the section's defaults the active part is zero
    # everywhere and joints.csv is the one without `active:`
    r0, out0 = _run_into(tmp_path, "plain")
    r1, out1 = _run_into(tmp_path, "active", **{"stiffness.active": {}})
    assert (out0 / "joints.csv").read_bytes() == (out1 / "joints.csv").read_bytes()
    assert (out0 / "stiffness.csv").read_bytes() == (out1 / "stiffness.csv").read_bytes()
    assert not (out0 / "active_stiffness.csv").exists()
    rows = np.loadtxt(out1 / "active_stiffness.csv", delimiter=",", skiprows=1)
    assert np.abs(rows[:, 1:8]).max() <= 1e-9
    assert r0.passed and r1.passed


def test_the_total_ellipse_is_drawn_beside_the_passive_one(across):
    import matplotlib.pyplot as plt

    from gcss_cli.output.files import read_result_npz
    from gcss_cli.output.plots import figure

    _, out = across
    arrays = read_result_npz(out / "result.npz")
    fig = figure("ellipses_top.png", arrays)
    titles = [ax.get_title() for ax in fig.axes]
    plt.close(fig)
    assert len(titles) == 3 and titles[2].startswith("optimised + active (total)\naxis error max 0°")


def test_simulate_plays_the_active_term_and_the_probe_meets_the_total_stiffness(across):
    # MuJoCo: the probe's static deflection is the total stiffness's (within the probe's 10 %),
    # and far from what the passive stiffness alone predicts (so the active term is played)
    pytest.importorskip("mujoco")
    from gcss_cli.sim.simulate import linear_deflection, load_inputs, simulate

    _, out = across
    inp = load_inputs(out)
    pr = simulate(inp).probe
    assert pr is not None and pr.probed.sum() == 3
    assert np.nanmax(pr.rel_error) <= 0.10
    q, kj = np.asarray(inp.arrays["q"]), np.asarray(inp.arrays["kj"])
    passive = [np.linalg.norm(pr.deflection_sim[i] - linear_deflection(inp.arm, q[i], kj, pr.force[i]))
               / np.linalg.norm(linear_deflection(inp.arm, q[i], kj, pr.force[i])) for i in np.flatnonzero(pr.probed)]
    assert max(passive) > 0.3


def test_controller_csv_carries_the_active_stiffness(tmp_path):
    # the bolt controller example across the motion with `active: {}` (its passive shaping misses
    # the axis there): controller.csv's ka_* columns are active_stiffness.csv's
    # matrices at each sample's fractional waypoint, and `gcss verify` recomputes them
    from gcss_cli.api.pipeline import run
    from gcss_cli.output.files import write_run
    from gcss_cli.output.folder import verify_folder
    from tests.conftest import write_task

    task = write_task(tmp_path, "bolt_pulling_controller", **{"trajectory.samples": 20, "stiffness.active": {},
                                                               "stiffness.mode": "perpendicular",
                                                               "verify.max_axis_error_deg": 1.0,
                                                               "controller.rate_hz": 100})
    write_run(run(task), tmp_path / "out", plots=False, recording=False)
    with open(tmp_path / "out" / "controller.csv") as f:
        header = f.readline().strip().split(",")
    samples = np.loadtxt(tmp_path / "out" / "controller.csv", delimiter=",", skiprows=1)
    wp = np.loadtxt(tmp_path / "out" / "active_stiffness.csv", delimiter=",", skiprows=1)
    assert header[-6:] == ["ka_xx", "ka_xy", "ka_xz", "ka_yy", "ka_yz", "ka_zz"]
    assert np.abs(wp[:, 1:7]).max() > 0
    at = samples[:, header.index("waypoint")]
    for col in range(6):
        expected = np.interp(at, np.arange(len(wp)), wp[:, 1 + col])
        np.testing.assert_allclose(samples[:, len(header) - 6 + col], expected, rtol=1e-12, atol=1e-9)
    checks = {c.name: c for c in verify_folder(tmp_path / "out").verification.checks}
    assert checks["controller_csv_matches"].passed and checks["active_stiffness_csv_matches"].passed


def test_verify_trajectory_checks_the_total_with_an_active_section(across):
    import yaml

    from gcss_cli.api.pipeline import verify_trajectory

    r, out = across
    task = yaml.safe_load((out / "task.yaml").read_text())
    with_active = {c.name: c.passed for c in verify_trajectory(task, r.q).checks}
    assert with_active["axis_error_deg"] and with_active["active_total_ratio"] and with_active["active_psd"]
    del task["stiffness"]["active"]
    assert not {c.name: c.passed for c in verify_trajectory(task, r.q).checks}["axis_error_deg"]


def test_a_bound_below_the_need_fails_and_says_where(across):
    import yaml

    from gcss_cli.api.pipeline import verify_trajectory

    r, out = across
    task = yaml.safe_load((out / "task.yaml").read_text())
    need = float(r.active.optimized.effort.max())
    task["stiffness"]["active"]["max_eigenvalue"] = 0.5 * need
    bound = {c.name: c for c in verify_trajectory(task, r.q).checks}["active_bound"]
    over = int((r.active.optimized.effort > 0.5 * need).sum())
    assert not bound.passed and bound.value == pytest.approx(need)
    assert f"{over} waypoints need more than the bound" in bound.detail
    hinted = float(bound.detail.split("max_eigenvalue ≥ ")[1].split(" N/m")[0])  # following the hint passes
    task["stiffness"]["active"]["max_eigenvalue"] = hinted
    assert {c.name: c for c in verify_trajectory(task, r.q).checks}["active_bound"].passed


@pytest.mark.parametrize("section, expected", [
    ({"max_eigenvalue": 0}, ["stiffness.active.max_eigenvalue", "must be > 0; found 0"]),
    ({"kind": "joint"}, ["stiffness.active.kind", "cartesian"]),
    ({"min_ratio": 0.5}, ["stiffness.active.min_ratio"]),
    ({"max_eigen": 10}, ["stiffness.active.max_eigen", "did you mean 'max_eigenvalue'"]),
])
def test_bad_active_section_exits_2_naming_the_field(tmp_path, runner, section, expected):
    from tests.test_task_errors import mutate, run_bad, write

    run_bad(runner, write(tmp_path, mutate(lambda d: d["stiffness"].__setitem__("active", section))), *expected)
