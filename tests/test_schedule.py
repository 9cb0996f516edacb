"""The joint stiffness schedule (stiffness.schedule): Kj per waypoint, jointly with q."""

from __future__ import annotations

import copy
import csv

import numpy as np
import pytest

from gcss_cli.api.pipeline import load_and_resolve, run
from gcss_cli.core.baseline import track
from gcss_cli.core.evaluate import evaluate
from gcss_cli.core.initial_stiffness import choose_stiffness
from gcss_cli.core.sweep import dp_cost
from gcss_cli.errors import GcssError
from gcss_cli.output.files import write_run
from gcss_cli.strategy.method import optimize
from tests.conftest import TASKS, write_task

EXAMPLE = "planar_3r_arc_schedule"


def _read_csv(path):
    rows = list(csv.reader(path.read_text().splitlines()))
    return rows[0], np.array(rows[1:], dtype=float)


def _axis_errors_by_pinocchio(urdf: str, frame: str, q: np.ndarray, kj: np.ndarray):
    """Axis error [deg] in the xy plane, from the URDF by Pinocchio alone: C = J_xy Kj⁻¹ J_xyᵀ,
    the major stiffness axis its least compliant eigenvector, the desired axis the path's
    tangent through the end effector's positions (central differences, one-sided at the ends)."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    fid = model.getFrameId(frame)
    majors, positions = [], []
    for qi, ki in zip(q, kj):
        pin.forwardKinematics(model, data, qi)
        pin.updateFramePlacements(model, data)
        j = pin.computeFrameJacobian(model, data, qi, fid, pin.LOCAL_WORLD_ALIGNED)[:2]
        majors.append(np.linalg.eigh(j @ np.diag(1.0 / ki) @ j.T)[1][:, 0])
        positions.append(data.oMf[fid].translation[:2].copy())
    tangent = np.gradient(np.array(positions), axis=0, edge_order=1)
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    cos = np.abs(np.einsum("ma,ma->m", np.array(majors), tangent))
    return np.rad2deg(np.arccos(np.minimum(cos, 1.0)))


@pytest.mark.slow
def test_example_no_constant_kj_serves_the_arc_and_the_schedule_does(tmp_path):
    import yaml

    task = yaml.safe_load((TASKS / f"{EXAMPLE}.yaml").read_text())
    limit = task["verify"]["max_axis_error_deg"]
    constant = _constant_kj_axis_errors(write_task(tmp_path, EXAMPLE, "constant", **{"stiffness.schedule": None}))
    assert constant.max() > limit + 5.0  # Eq. 13 and the trajectory method miss by > 5°

    scheduled = run(write_task(tmp_path, EXAMPLE))
    out = tmp_path / "out"
    write_run(scheduled, out, plots=False, recording=False, quiet=True)
    header, stiff = _read_csv(out / "stiffness.csv")
    _, joints = _read_csv(out / "joints.csv")
    t, q = joints[:, 0], joints[:, 1:]
    kj = stiff[:, [header.index(f"kj_{n}") for n in scheduled.joint_names]]
    assert np.ptp(kj, axis=0).max() > 50.0  # Kj does change along the path [N·m/rad]
    lo, hi = task["stiffness"]["joint_bounds"]
    assert kj.min() >= lo * (1 - 1e-9) and kj.max() <= hi * (1 + 1e-9)
    rate = task["stiffness"]["schedule"]["rate_limit"]  # [N·m/rad/s]
    assert np.all(np.abs(np.diff(kj, axis=0)) <= rate * np.diff(t)[:, None] * (1 + 1e-6))
    err = _axis_errors_by_pinocchio(str(TASKS / task["robot"]["urdf"]), task["robot"]["end_effector"], q, kj)
    assert err.max() <= limit
    assert np.allclose(err, stiff[:, header.index("axis_error_deg")], atol=1e-6)
    assert scheduled.passed, [c for c in scheduled.verification.checks if not c.passed]


# small tasks of every kind (2-D and 3-D, timed and untimed), each with Kj bounds; all but
# the last miss the threshold with constant Kj
PLANAR_CORNER = {  # timed, 2-D: heading held, no null space; the polyline turns by 125°
    "name": "planar-corner", "robot": {"urdf": str(TASKS / "robots/planar_3r.urdf"), "end_effector": "tool"},
    "trajectory": {"type": "polyline", "points": [[0.40, -0.10, 0.10], [0.40, 0.05, 0.10], [0.30, 0.12, 0.10]],
                   "orientation": {"rpy_deg": [0, 0, 70]}, "samples": 20, "duration": 3.0},
    "constraints": {"pose": ["x", "y", "rz"]},
    "stiffness": {"mode": "along", "alpha": 5, "space": "xy", "joint_bounds": [10, 300]}}

SMALL = {
    "planar-untimed": ("planar_3r_urdf", {"trajectory.samples": 12, "trajectory.duration": None,
                                          "stiffness.mode": "perpendicular"}),
    "planar-corner-timed": (PLANAR_CORNER, {}),
    "panda-3d-untimed": ("insertion_3d", {"trajectory.samples": 12, "trajectory.duration": None,
                                          "solver.strategy": "greedy", "verify.max_axis_error_deg": 0.1}),
    "panda-line-met": ("cutting_perpendicular", {"trajectory.samples": 12, "solver.strategy": "greedy",
                                                 "stiffness.joint": None, "stiffness.joint_bounds": [20, 1200]}),
}


def _with_schedule(tmp_path, base, changes, rate):
    if isinstance(base, dict):
        task = copy.deepcopy(base)
        task["stiffness"]["schedule"] = {"rate_limit": rate}
        if rate is None:
            task["stiffness"].pop("schedule")
        return task
    return write_task(tmp_path, base, **changes, **{"stiffness.schedule": None if rate is None else
                                                    {"rate_limit": rate}})


def _constant_kj_axis_errors(task) -> np.ndarray:
    """The stages without the schedule (and without the diagnosis a miss triggers in `run`):
    baseline, Eq. 13 within the bounds, the trajectory method, evaluated."""
    res = load_and_resolve(task)[2]
    base = track(res)
    kj = choose_stiffness(res, base.q).kj
    return evaluate(res, optimize(res, kj, base.q[0], baseline_q=base.q).q, kj).axis_error_deg


@pytest.mark.slow
@pytest.mark.parametrize("case", SMALL)
def test_the_schedule_is_nowhere_worse_than_constant_kj(tmp_path, case):
    base, changes = SMALL[case]
    a = _constant_kj_axis_errors(_with_schedule(tmp_path, base, changes, None))
    scheduled = run(_with_schedule(tmp_path, base, changes, 100.0))
    limit = scheduled.resolved.verify.max_axis_error_deg
    b = scheduled.axis_error_deg
    # at no waypoint above both the constant Kj's error and the threshold; total cost not higher
    assert np.all(b <= np.maximum(a, limit) + 1e-6), np.c_[a, b]
    assert dp_cost(b, limit).sum() <= dp_cost(a, limit).sum() + 1e-9
    assert all(c.passed for c in scheduled.verification.checks if c.name.startswith("kj_"))


@pytest.mark.slow
def test_rate_limit_zero_gives_the_constant_kj_result(tmp_path):
    changes = {"trajectory.samples": 15, "solver.strategy": "greedy"}
    constant = run(write_task(tmp_path, EXAMPLE, "constant", **changes, **{"stiffness.schedule": None}))
    frozen = run(write_task(tmp_path, EXAMPLE, "frozen", **changes, **{"stiffness.schedule.rate_limit": 0}))
    assert np.array_equal(frozen.q, constant.q)
    assert np.array_equal(frozen.kj_path, np.tile(constant.kj, (len(constant.q), 1)))
    assert np.array_equal(frozen.axis_error_deg, constant.axis_error_deg)


def test_verify_dir_catches_an_edited_kj_and_a_too_fast_change(tmp_path):
    from gcss_cli.output.folder import verify_folder

    r = run(write_task(tmp_path, EXAMPLE, **{"trajectory.samples": 12, "solver.strategy": "greedy"}))
    out = tmp_path / "out"
    write_run(r, out, plots=False, recording=False, quiet=True)
    assert verify_folder(out).verification.passed
    header, stiff = _read_csv(out / "stiffness.csv")
    col = header.index(f"kj_{r.joint_names[0]}")
    lines = (out / "stiffness.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[col] = repr(float(stiff[3, col]) + 150.0)  # waypoint 4: 150 N·m/rad above waypoint 3, a step of
    # 2 s / 11 allows 400 N·m/rad/s · 0.18 s = 73 N·m/rad
    lines[5] = ",".join(cells)
    (out / "stiffness.csv").write_text("\n".join(lines) + "\n")
    failed = {c.name for c in verify_folder(out).verification.checks if not c.passed}
    assert "kj_rate_ratio" in failed and "stiffness_csv_matches" in failed


def test_schedule_without_bounds_and_a_rate_per_joint_of_the_wrong_length_name_the_field(tmp_path):
    with pytest.raises(GcssError, match="joint_bounds"):
        run(write_task(tmp_path, EXAMPLE, **{"stiffness.joint_bounds": None, "stiffness.joint": [50, 50, 50]}))
    with pytest.raises(GcssError, match=r"stiffness\.schedule\.rate_limit"):
        run(write_task(tmp_path, EXAMPLE, **{"stiffness.schedule.rate_limit": [1, 2]}))


@pytest.mark.slow
def test_plots_recording_and_simulation_use_the_schedule(tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    from gcss_cli.sim.simulate import linear_deflection, load_inputs, simulate

    rr.set_strict_mode(True)
    r = run(write_task(tmp_path, EXAMPLE, **{"trajectory.samples": 12, "solver.strategy": "greedy",
                                             "simulate": {"scenarios": ["gcss"], "probe": {"waypoints": 4}}}))
    assert r.schedule.kept, r.schedule.note
    out = tmp_path / "out"
    write_run(r, out, quiet=True)
    assert (out / "plots" / "axis_error.png").stat().st_size > 0
    import matplotlib.pyplot as plt

    from gcss_cli.output import plots

    with np.load(out / "result.npz") as d:
        arrays = {k: d[k] for k in d.files}
    bounds = r.resolved.kj_bounds
    # a schedule that stays just inside its bounds (log Kj mapped onto 1.13·lower … 0.9·upper):
    # autoscaling the data alone would leave each bound within 2 % of the panel's frame
    log_kj = np.log10(arrays["kj_path"])
    a, b = np.log10(1.13 * bounds.min()), np.log10(0.9 * bounds.max())
    arrays["kj_path"] = 10 ** (a + (log_kj - log_kj.min()) / np.ptp(log_kj) * (b - a))
    fig = plots.figure("axis_error.png", arrays)
    lo, hi = np.log10(fig.axes[2].get_ylim())  # its panel (log scale): the bounds in view, off the frame
    plt.close(fig)
    assert np.log10(bounds.min()) - lo > 0.02 * (hi - lo) and hi - np.log10(bounds.max()) > 0.02 * (hi - lo)
    header, stiff = _read_csv(out / "stiffness.csv")
    series = {}
    for c in RrdReader(out / "recording.rrd").stream().to_chunks():
        name = str(c.entity_path)
        if name.startswith("/series/kj/") and not c.is_static:
            b = c.to_record_batch()
            values = dict(zip(b.column("waypoint").to_pylist(), (v[0] for v in b.column("Scalars:scalars").to_pylist())))
            series[name.rsplit("/", 1)[1]] = np.array([values[k] for k in sorted(values)])
    assert sorted(series) == sorted(r.joint_names)
    for name in r.joint_names:
        np.testing.assert_allclose(series[name], stiff[:, header.index(f"kj_{name}")], rtol=1e-12)

    inp = load_inputs(out)
    sim = simulate(inp)
    gcss = sim.scenarios[0]
    np.testing.assert_array_equal(gcss.kj, r.kj_path)  # the joint impedance follows the schedule
    p = sim.probe
    assert p.summary["passed"], p.summary  # MuJoCo's deflection = C·F with each waypoint's own Kj
    probed = np.flatnonzero(p.probed)
    with_constant = np.array([linear_deflection(inp.arm, r.q[i], r.kj, p.force[i]) for i in probed])
    gap = np.linalg.norm(p.deflection_sim[probed] - with_constant, axis=1) / np.linalg.norm(with_constant, axis=1)
    assert gap.max() > 2 * p.summary["tolerance"]  # and not with the constant Kj


@pytest.mark.slow
def test_the_controller_rate_trajectory_uses_kj_between_waypoints(tmp_path):
    from gcss_cli.output.folder import verify_folder

    r = run(write_task(tmp_path, EXAMPLE, **{"trajectory.samples": 12, "solver.strategy": "greedy",
                                             "controller": {"rate_hz": 200, "acceleration_limit": [20, 20, 20],
                                                            "jerk_limit": [2000, 2000, 2000]}}))
    assert r.schedule.kept, r.schedule.note
    out = tmp_path / "out"
    write_run(r, out, plots=False, recording=False, quiet=True)
    with np.load(out / "result.npz") as a:
        kj, wp = a["controller_kj"], a["controller_waypoint"]
        on_waypoint = np.isclose(wp, np.round(wp), atol=1e-12)
        np.testing.assert_allclose(kj[on_waypoint], a["kj_path"][np.round(wp[on_waypoint]).astype(int)], rtol=1e-12)
        lo, hi = a["kj_path"].min(axis=0), a["kj_path"].max(axis=0)
        assert np.all((kj >= lo - 1e-9) & (kj <= hi + 1e-9))
    assert verify_folder(out).verification.passed
