"""Clearance (model/clearance.py, the `scene:` section): distances and their gradients, the
constraints in the solvers, the checks and what the report says."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcss_cli.model.clearance import Clearance
from gcss_cli.model.collision import MOUNTING_PLANE, Obstacle
from gcss_cli.model.robots import load_arm
from tests.clearance_recompute import mesh_clearance
from tests.conftest import ROOT, invoke, write_task

SCENES = ROOT / "tasks" / "clearance"


@pytest.fixture(scope="module")
def panda_scene():
    arm = load_arm("panda")
    box = Obstacle("fixture", "box", (0.08, 0.08, 0.08), (0.0, 0.25, 0.65))
    return arm, Clearance(arm, [Obstacle(MOUNTING_PLANE, "plane"), box], 0.01, srdf=arm.srdf_path)


def test_signed_distance_gradient_matches_finite_differences(panda_scene):
    arm, c = panda_scene
    q = np.array([0.3, 0.4, -0.2, -1.6, 0.3, 1.8, 0.5])
    values, grads, pairs = c.rows(q, 10.0)  # every pair
    assert len(pairs) == len(c.pairs)
    batched, batched_grads = c.rows_along(q[None], np.column_stack([np.zeros_like(pairs), pairs]))
    np.testing.assert_allclose(batched, values, atol=1e-12)
    np.testing.assert_allclose(batched_grads, grads, atol=1e-10)
    step = 1e-5
    for j in range(arm.n):
        dq = np.zeros(arm.n)
        dq[j] = step
        up = c.rows_along(np.stack([q + dq, q - dq]), np.array([[0, k] for k in pairs] + [[1, k] for k in pairs]))[0]
        fd = (up[: len(pairs)] - up[len(pairs):]) / (2 * step)
        np.testing.assert_allclose(fd, grads[:, j], atol=1e-6)


def test_batched_clear_and_least_agree_with_each_configuration(panda_scene):
    arm, c = panda_scene
    rng = np.random.default_rng(3)
    qs = np.clip(arm.q0 + 0.8 * rng.standard_normal((60, arm.n)), arm.lower, arm.upper)
    exact = np.array([c.least(q).distance for q in qs])
    assert (exact < c.margin).any() and (exact > c.margin).any()  # both kinds among them
    np.testing.assert_array_equal(c.clear(qs), exact >= c.margin)
    least, _ = c.least_along(qs)
    np.testing.assert_allclose(least, exact, atol=1e-12)
    # the plane alone: the hull's lowest vertex is its distance, as coal's half-space says
    plane = Clearance(arm, [Obstacle(MOUNTING_PLANE, "plane")], 0.0)
    d = np.array([min(x.distance for x in plane.distances(q, np.inf)) for q in qs])
    np.testing.assert_array_equal(plane.clear(qs), d >= 0.0)


def _dense_path(arm, seed, samples=400):
    """Joint angles (samples, n) [rad] along a smooth random motion from q0, densely sampled
    as the controller's samples are."""
    rng = np.random.default_rng(seed)
    knots = arm.q0 + np.cumsum(0.6 * rng.standard_normal((4, arm.n)), axis=0)
    s = np.linspace(0.0, 3.0, samples)
    return np.clip(np.array([np.interp(s, np.arange(4), knots[:, j]) for j in range(arm.n)]).T, arm.lower, arm.upper)


@pytest.mark.parametrize(("seed", "below"), [(0, 0.06), (1, 0.06), (0, -0.01)])
def test_least_along_a_dense_path_is_exact_where_it_must_be(panda_scene, seed, below):
    """With a finite `exact_below`, each configuration's least distance is the exact one
    where that is below `exact_below`, at least `exact_below` elsewhere, and the least of
    all is exact, against coal at every configuration (the bounds carried from one
    configuration to the next skip most of these calls; they must not skip a needed one).
    `below` < 0: below the least of all (a clear path, as the controller's check mostly sees),
    else relative to the margin [m]."""
    arm, c = panda_scene
    qs = _dense_path(arm, seed)
    exact = np.array([c.least(q).distance for q in qs])
    below = exact.min() + below if below < 0 else c.margin + below
    least, pair = c.least_along(qs, below)
    near = exact < below
    np.testing.assert_allclose(least[near], exact[near], atol=1e-12)
    assert (least[~near] >= below).all() and (least <= exact + 1e-12).all()
    assert least.min() == pytest.approx(exact.min(), abs=1e-12)
    assert pair[np.argmin(least)] == c.least(qs[np.argmin(exact)]).pair


def test_known_distances_carried_along_give_the_same_verdict_as_fresh_ones(panda_scene):
    """`clear_known` with the pairs' bounds known at the previous configuration (a pair's
    distance falls at most as fast as its two sides can move apart from each other) says
    what `clear` says at every configuration of a dense path, the margin set near the
    path's distances so that both verdicts occur."""
    arm, c = panda_scene
    qs = _dense_path(arm, 2)
    exact = np.array([c.least(q).distance for q in qs])
    tol = c.margin - float(np.median(exact))  # half the configurations are within the margin less tol
    fresh = c.clear(qs, tol)
    assert fresh.any() and (~fresh).any()
    carried, known = [], None
    for q in qs:
        ok, known = c.clear_known(q[None], tol, known)
        carried.append(bool(ok[0]))
    np.testing.assert_array_equal(carried, fresh)


def test_a_pairs_distance_falls_no_faster_than_its_sides_move_apart(panda_scene):
    """A pair's exact distance at q, carried to a nearby q' (`clear_known`), may not say the
    pair is clear where it is not: at 40 random q, q' a step against the gradient of the
    closest pair's distance (where it falls fastest), with the margin just above the least
    distance at q' (so `clear` says no), `clear_known` from every pair's exact distance at q
    says no as well. (The bound has slack: here the closest pair falls at most 0.4 times as
    fast as it allows, so a bound a third as large passes; a tenth fails.)"""
    arm, c = panda_scene
    rng = np.random.default_rng(5)
    for _ in range(40):
        q = np.clip(arm.q0 + 0.8 * rng.standard_normal(arm.n), arm.lower, arm.upper)
        values, grads, _ = c.rows(q, 100.0)
        q2 = np.clip(q - rng.uniform(0.002, 0.05) * np.sign(grads[np.argmin(values)]), arm.lower, arm.upper)
        _, known = c.clear_known(q[None], c.margin - 100.0)  # every pair's distance at q, exact
        tol = c.margin - (c.least(q2).distance + 1e-6)  # the least pair at q2 is just inside the margin
        assert not c.clear(q2[None], tol)[0]
        assert not c.clear_known(q2[None], tol, known)[0][0]


def _sphere_centres(arm, c, q):
    """Every bounding sphere's centre in the world at q (S,3) [m], from Pinocchio's joint
    placements (an independent forward kinematics)."""
    import pinocchio as pin

    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, arm.to_pin(q))
    spheres = [(g.joint, row[:3]) for g in c.geometries for row in g.spheres]
    return np.array([data.oMi[j].rotation @ centre + data.oMi[j].translation for j, centre in spheres])


def test_no_sphere_moves_farther_than_its_reach_bound(panda_scene):
    """The conservative-advancement bound of `distances`: each sphere centre moves by at most
    Σ_i ρ_i·|Δq_i| between two configurations, near and far apart."""
    arm, c = panda_scene
    rng = np.random.default_rng(7)
    reach = c._reach
    for scale in (1e-4, 1e-2, 0.5, 2.0):
        q0 = np.clip(arm.q0 + 0.8 * rng.standard_normal(arm.n), arm.lower, arm.upper)
        q1 = q0 + scale * rng.standard_normal(arm.n)
        moved = np.linalg.norm(_sphere_centres(arm, c, q1) - _sphere_centres(arm, c, q0), axis=1)
        bound = reach @ np.abs(q1 - q0)
        assert np.all(moved <= bound + 1e-12), scale
    step = np.zeros(arm.n)
    step[0] = 1e-3  # the first joint alone: the hand turns about the base at a good part of the reach
    moved = np.linalg.norm(_sphere_centres(arm, c, arm.q0 + step) - _sphere_centres(arm, c, arm.q0), axis=1)
    assert moved.max() > 0.25 * (reach @ step).max()  # not loose by orders of magnitude


def test_distances_near_a_kept_configuration_match_a_fresh_clearance(panda_scene):
    """`distances` after a nearby configuration (the kept state, conservative advancement)
    gives the pairs and distances a fresh object computes from scratch, and the solver's gap
    is exact wherever a pair is closer than the margin."""
    from gcss_cli.core.problem import WaypointProblem

    arm, c = panda_scene
    fresh = Clearance(arm, c.scene, c.margin, srdf=arm.srdf_path)
    rng = np.random.default_rng(11)
    qs = np.clip(arm.q0 + 0.8 * rng.standard_normal((20, arm.n)), arm.lower, arm.upper)
    prob = WaypointProblem(arm, np.eye(3)[:2], np.ones(arm.n), "along", 10.0, np.zeros(3), np.eye(3),
                           np.array([1.0, 0.0]), np.arange(6), clearance=c)
    seen_close = seen_apart = False
    for q in qs:
        least = fresh.least(q).distance
        for dq in (1e-7, 1e-3):
            q1 = q + dq * rng.standard_normal(arm.n)
            for within in (least + 1e-6, least - 1e-6, 0.5 * least, c.margin):
                c.distances(q, within)  # keep q's state
                got = {d.pair: d.distance for d in c.distances(q1, within)}
                want = {d.pair: d.distance for d in fresh.distances(q1, within)}
                assert got.keys() == want.keys()
                np.testing.assert_allclose(list(got.values()), list(want.values()), atol=1e-12)
            c.distances(q, c.margin)
            gap, exact = prob.clearance_gap(q1), fresh.least(q1).distance - c.margin
            if exact < 0:
                seen_close = True
                assert gap == pytest.approx(exact, abs=1e-12)
            else:
                seen_apart = True
                assert gap >= 0
    assert seen_close and seen_apart


def test_a_step_certified_free_meets_no_clearance_row(panda_scene):
    """`step_free` (the solver skips the clearance rows where it holds): wherever it says so,
    every pair's distance at q is above the margin and so is its linearisation along dq, as a
    fresh object's rows of all pairs say."""
    arm, c = panda_scene
    fresh = Clearance(arm, c.scene, c.margin, srdf=arm.srdf_path)
    rng = np.random.default_rng(5)
    said = []
    for _ in range(30):
        q_ref = np.clip(arm.q0 + 0.6 * rng.standard_normal(arm.n), arm.lower, arm.upper)
        c.distances(q_ref, c.margin)  # keep q_ref's state
        for scale in (1e-4, 1e-2, 0.1):
            q = q_ref + scale * rng.standard_normal(arm.n)
            dq = scale * rng.standard_normal(arm.n)
            free = c.step_free(q, dq)
            said.append(free)
            if free:
                values, grads, _ = fresh.rows(q, 10.0)  # every pair
                assert values.min() > 0 and (values + grads @ dq).min() > 0
    assert any(said) and not all(said)


def _joints(folder):
    rows = (folder / "joints.csv").read_text().splitlines()
    return np.array([r.split(",") for r in rows[1:]], dtype=float)[:, 1:]


def test_bolt_joints_do_not_change_with_the_scene(tmp_path):
    """The Panda stays clear on the bolt path: no clearance constraint is active, and the
    solver takes the same steps as without any scene."""
    from gcss_cli.api.pipeline import run

    with_scene = run(write_task(tmp_path, "bolt_pulling", "scene", **{"trajectory.samples": 20}))
    without = run(write_task(tmp_path, "bolt_pulling", "none", **{
        "trajectory.samples": 20, "scene": {"mounting_plane": False, "self_collision": False}}))
    assert with_scene.resolved.clearance is not None and without.resolved.clearance is None
    np.testing.assert_array_equal(with_scene.q, without.q)


def test_a_box_the_unconstrained_optimum_passes_through_is_cleared_and_named(tmp_path, runner):
    out, free = tmp_path / "scene", tmp_path / "free"
    task = write_task(tmp_path, "clearance/bolt_fixture", "fixture", **{"trajectory.samples": 20})
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    check = next(c for c in json.loads((out / "report.json").read_text())["checks"]
                 if c["name"] == "collision_clearance_m")
    assert check["passed"] and check["value"] >= 0.01 - 1e-6
    assert [b["pair"] for b in check["binding"]] == ["panda_link3–fixture"]
    if r.exit_code == 1:  # a miss says which pair binds, where
        assert "clearance binds: panda_link3–fixture" in " ".join(r.stdout.split())
    # without the block in the scene the optimum passes through it
    bare = write_task(tmp_path, "clearance/bolt_fixture", "bare", **{"trajectory.samples": 20, "scene.obstacles": []})
    assert invoke(runner, "optimize", bare, "-o", free, "--no-plots", "--no-recording").exit_code == 0
    arm = load_arm("panda")
    block = Clearance(arm, [Obstacle("fixture", "box", (0.08, 0.08, 0.08), (0.0, 0.25, 0.65))], 0.0)
    assert block.least_along(_joints(free))[0].min() < 0.0
    assert block.least_along(_joints(out))[0].min() >= 0.01 - 1e-6


def test_the_whole_path_problem_adds_the_pairs_its_solution_comes_close_to(tmp_path):
    """Its clearance rows are the pairs near the start; from a start far from the block the
    solution of one solve passes through it, and the rounds that add the pairs the solution
    comes close to end clear of it (a fresh object of the block alone says), the pose held."""
    from dataclasses import replace

    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.baseline import track
    from gcss_cli.strategy import pathnlp, wholepath
    from gcss_cli.strategy.candidates import path_nlp

    _, _, res = load_and_resolve(write_task(tmp_path, "clearance/bolt_fixture", "fixture", **{"trajectory.samples": 20}))
    start = track(res).q
    assert res.kj is not None  # the task's fixed Kj
    p = path_nlp(res, res.kj)
    assert len(pathnlp.clearance_pairs(p, start)[0]) == 0  # no pair near the start
    block = Clearance(load_arm("panda"), [Obstacle("fixture", "box", (0.08, 0.08, 0.08), (0.0, 0.25, 0.65))], 0.0)
    once = wholepath.solve(p, start, tuning=replace(wholepath.IPOPT, clearance_rounds=0))
    assert block.least_along(once.q)[0].min() < 0.0
    sol = wholepath.solve(p, start)
    assert block.least_along(sol.q)[0].min() >= 0.01 - 1e-6
    assert sol.constraint_violation < 1e-9


@pytest.mark.parametrize("name, code", [("ur5_line_position", 0), ("ur5_line_five", 1)])
def test_ur5_on_its_table_stays_clear_and_passes_or_misses_honestly(tmp_path, runner, name, code):
    out = tmp_path / "out"
    task = write_task(tmp_path, f"clearance/{name}", name, **{"trajectory.samples": 12})
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == code, r.stdout + r.stderr
    arm = load_arm("ur5")
    plane, pairs = mesh_clearance(arm, _joints(out), arm.srdf_path)
    assert plane.min() >= 0.01 - 1e-6 and pairs.min() >= 0.01 - 1e-6
    if code:
        assert "axis error above" in r.stdout and "worst" in r.stdout


def test_scene_errors_name_the_field(tmp_path, runner):
    task = write_task(tmp_path, "bolt_pulling", "bad", scene={
        "obstacles": [{"box": [0.1, 0.1, 0.1], "sphere": {"radius": 0.1}}, {"mesh": {"file": "nowhere.stl"}}]})
    r = invoke(runner, "validate", task)
    assert r.exit_code == 2
    text = " ".join(r.stderr.split()) + " ".join(r.stdout.split())
    assert "scene.obstacles[0]" in text and "exactly one of 'box', 'cylinder', 'sphere' or 'mesh'" in text
    task = write_task(tmp_path, "bolt_pulling", "missing", scene={"obstacles": [{"mesh": {"file": "no.stl"}}]})
    r = invoke(runner, "validate", task)
    assert r.exit_code == 2
    assert "scene.obstacles[0].mesh.file" in " ".join((r.stderr + r.stdout).split())


def test_the_recording_draws_the_obstacles(tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    import gcss_cli as gcss

    rr.set_strict_mode(True)  # a malformed archetype raises instead of being dropped
    task = write_task(tmp_path, "clearance/bolt_fixture", "fixture", **{
        "trajectory.samples": 4, "solver.strategy": "greedy",
        "scene.obstacles": [{"name": "fixture", "box": [0.08, 0.08, 0.08], "position": [0.0, 0.25, 0.65]},
                            {"name": "post", "cylinder": {"radius": 0.03, "length": 0.2}, "position": [0.6, 0, 0.1]},
                            {"name": "ball", "sphere": {"radius": 0.05}, "position": [0.6, 0.3, 0.1]}]})
    gcss.write_run(gcss.optimize_task(task), tmp_path / "out", plots=False, recording=True)
    entities = {str(c.entity_path) for c in RrdReader(tmp_path / "out" / "recording.rrd").stream().to_chunks()}
    assert {f"/world/scene/{n}" for n in ("mounting_plane", "fixture", "post", "ball")} <= entities
