"""The certified lower bound (diagnose/certificate.py): its dynamic programme against brute
force, the covered-error bound by hand, the covering radius recomputed from fresh points of
the curve, the bound against trajectories that are executable, and report.json's fields."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from conftest import invoke, write_task

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.verify import verify
from gcss_cli.diagnose import certificate as cert
from gcss_cli.model import batch

# coarse, so that a test takes a second or two; the bound holds at any resolution
COARSE = cert.CertifySettings(walk=0.2, cell=0.1, seeds=40)


def bolt(tmp_path, samples: int = 4, **changes):
    """The bolt path, perpendicular with the along Kj (infeasible), untimed, short."""
    task = write_task(tmp_path, "bolt_pulling", "bolt", **{"stiffness.mode": "perpendicular",
                                                          "trajectory.samples": samples,
                                                          "trajectory.duration": None, "simulate": None, **changes})
    return load_and_resolve(task)[2]


def test_least_path_is_the_brute_force_minimum():
    rng = np.random.default_rng(3)
    samples = [rng.uniform(0, 1, (4, 2)) for _ in range(3)]
    costs = [rng.uniform(0, 10, 4) for _ in range(3)]
    limits = [np.array([0.6, 0.5])] * 2
    best = np.inf
    for path in itertools.product(range(4), repeat=3):
        steps_ok = all(np.all(np.abs(samples[i + 1][path[i + 1]] - samples[i][path[i]]) <= limits[i]) for i in range(2))
        if steps_ok:
            best = min(best, sum(costs[i][k] for i, k in enumerate(path)))
    value, path = cert._least_path(samples, costs, limits)
    assert value == pytest.approx(best)
    assert sum(costs[i][k] for i, k in enumerate(path)) == pytest.approx(best)


def test_covered_error_by_hand():
    # samples 0.1 apart on a line, radius 0.1: each sees the samples within 0.2 of it
    x = np.array([[0.0], [0.1], [0.2], [0.3]])
    err = np.array([5.0, 3.0, 4.0, 8.0])
    rate = np.array([1.0, 2.0, 10.0, 1.0])
    got = cert.covered_error(x, err, rate, 0.1)
    # sample 0 sees 0, 1, 2: min error 3, largest rate 10 → 3 − 0.1·10 = 2
    # sample 3 sees 1, 2, 3: min 3, rate 10 → 2; sample 1 and 2 see all: 3 − 1 = 2
    np.testing.assert_allclose(got, [2.0, 2.0, 2.0, 2.0])
    # radius 0.04: each sees only itself (the others are 0.1 > 2·0.04 away)
    assert cert.covered_error(x, err, np.zeros(4), 0.04).tolist() == [5.0, 3.0, 4.0, 8.0]


def test_the_covering_radius_holds_for_fresh_points_of_the_curve(tmp_path):
    res = bolt(tmp_path, samples=2)
    rel, why = cert.curve_joints(res)
    assert rel is not None, why
    base = track(res)
    curve = cert._Curve(res, batch.BatchKinematics(res.arm), 0, rel, COARSE)
    scale = np.full(int(rel.sum()), res.solver.jump_threshold_rad)
    rng = np.random.default_rng(0)
    seeds = np.vstack([base.q[:1], rng.uniform(*res.arm.sampling_range, (60, res.arm.n))])
    qs, radius, closed = cert.sample_curve(curve, seeds, scale)
    assert closed and radius >= COARSE.cell
    # points of the curve found independently: other random seeds, onto the pose
    fresh = rng.uniform(*res.arm.sampling_range, (400, res.arm.n))
    q, on, inside = curve.project(fresh)
    q = q[on & inside]
    assert len(q) > 20
    d = np.abs((q[:, None, rel] - qs[None, :, rel]) / scale).max(axis=2).min(axis=1)
    assert d.max() <= radius


def test_bound_is_below_every_executable_trajectory(tmp_path):
    res = bolt(tmp_path, samples=3)
    base = track(res)
    c = cert.certify(res, res.kj, base.q, COARSE)
    assert c.computed and c.closed
    assert c.feasible_q is not None
    ver = verify(res, c.feasible_q, res.kj)  # the sampled path, recomputed independently
    steps = next(ch for ch in ver.checks if ch.name == "joint_step_ratio")
    assert steps.passed
    assert ver.evaluation.axis_error_deg.mean() == pytest.approx(c.feasible_mean_deg, abs=1e-9)
    assert 0.0 < c.lower_bound_deg <= c.feasible_mean_deg
    base_ver = verify(res, base.q, res.kj)
    if next(ch for ch in base_ver.checks if ch.name == "joint_step_ratio").passed:
        assert c.lower_bound_deg <= base_ver.evaluation.axis_error_deg.mean()


def test_not_computed_where_the_self_motion_is_not_a_curve(tmp_path):
    res = bolt(tmp_path, **{"constraints.pose": ["x", "y", "z"]})
    c = cert.certify(res, res.kj, track(res).q)
    assert not c.computed
    assert "3 dimensions" in c.reason
    assert c.summary(10.0) == {"computed": False, "reason": c.reason}


@pytest.mark.slow
def test_report_has_the_certificate(tmp_path, runner):
    task = write_task(tmp_path, "bolt_pulling", "bolt", **{"stiffness.mode": "perpendicular",
                                                          "trajectory.samples": 8, "trajectory.duration": None,
                                                          "simulate": None})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording", "--certify")
    assert r.exit_code == 1, r.output
    assert "certificate: no executable trajectory has a mean axis error below" in r.output
    rep = json.loads((out / "report.json").read_text())
    c = rep["reachable"]["certificate"]
    mean = rep["metrics"]["optimized"]["axis_error_deg"]["mean"]
    q = np.loadtxt(out / "joints.csv", delimiter=",", skiprows=1)
    res = load_and_resolve(task)[2]
    recomputed = verify(res, q[:, 1:], np.array(rep["kj"])).evaluation.axis_error_deg.mean()
    assert c["trajectory_mean_deg"] == pytest.approx(recomputed, abs=1e-6)
    assert mean == pytest.approx(recomputed, abs=1e-6)
    assert c["gap_deg"] == pytest.approx(c["trajectory_mean_deg"] - c["lower_bound_deg"])
    assert 0.0 < c["lower_bound_deg"] <= c["trajectory_mean_deg"]
    assert c["walks_closed"] and c["assumptions"]
    assert c["step_slack"] == pytest.approx(1 + 2 * c["covering_radius_step_bounds"])


def test_not_computed_where_the_curve_needs_too_many_samples(tmp_path):
    res = bolt(tmp_path, samples=2)
    c = cert.certify(res, res.kj, track(res).q, cert.CertifySettings(walk=0.2, cell=0.1, seeds=60, max_samples=5))
    assert not c.computed
    assert "more than 5 samples" in c.reason


def test_certificate_line_names_the_bound_and_the_gap():
    from gcss_cli.cli.summary import certificate_line

    c = cert.Certificate(computed=True, lower_bound_deg=26.9, closed=True, covering_radius=0.02,
                         samples_per_waypoint=1000.0, time_s=90.0)
    s = c.summary(27.15)
    assert s["gap_deg"] == pytest.approx(0.25)
    line = certificate_line(s)
    assert "below 26.900°" in line and "0.250° above it" in line
    s["lower_bound_deg"] = None
    assert "no path through the samples" in certificate_line(s)
    assert "not computed (the self-motion" in certificate_line({"computed": False, "reason": "the self-motion has 3"})


@pytest.mark.slow
def test_refined_keeps_the_better_of_the_result_and_the_certificate_path(tmp_path):
    from gcss_cli.core.sweep import greedy

    res = bolt(tmp_path)
    base = track(res)
    opt = greedy(res, res.kj, base.q[0])
    before = verify(res, opt.q, res.kj).evaluation.axis_error_deg.mean()
    c = cert.certify(res, res.kj, opt.q, COARSE)
    out = cert.refined(res, res.kj, opt, c)
    after = verify(res, out.q, res.kj).evaluation.axis_error_deg.mean()
    assert after <= before
    assert out.stages[-1]["stage"] == cert.CERTIFICATE_STAGE
    assert (out.chosen == cert.CERTIFICATE_STAGE) == (after < before)
    assert c.lower_bound_deg <= after
    assert next(ch for ch in verify(res, out.q, res.kj).checks if ch.name == "joint_step_ratio").passed


def test_the_task_file_field_reaches_the_solver_settings(tmp_path):
    assert bolt(tmp_path, **{"solver.certify": True}).solver.certify
    assert not bolt(tmp_path).solver.certify
