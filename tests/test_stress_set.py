"""The stress set's generator (bench/stress.py) and its summary (bench/stress_summary.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import stress  # a bench script, importable once bench/ is on the path
import stress_summary

from gcss_cli.task.path import sample_path
from gcss_cli.task.schema import task_from_dict


@pytest.mark.parametrize("shape", stress.SHAPES)
def test_path_starts_and_ends_at_the_drawn_points(shape: str) -> None:
    # gcss samples the written trajectory: its ends must be the first and last drawn points
    # (for an arc, the circle through three of them, with gcss's own start angle)
    centre = np.array([0.4, 0.1, 0.5])
    rng = np.random.default_rng(3)
    traj, length = stress._path(rng, shape, centre, 0.2)
    rng = np.random.default_rng(3)
    count = int(rng.integers(3, 5)) if shape == "polyline" else 3
    pts = [np.round(centre + rng.uniform(-0.1, 0.1, 3), 4) for _ in range(count)]
    traj.update({"orientation": {"rpy_deg": [180, 0, 0]}, "samples": 400})
    task = task_from_dict({"robot": {"name": "panda"}, "trajectory": traj,
                           "stiffness": {"mode": "along", "alpha": 10, "joint": [100.0] * 7}})
    path = sample_path(task.trajectory, np.zeros(3), np.eye(3), ROOT)
    np.testing.assert_allclose(path.position[0], pts[0], atol=2e-5)
    np.testing.assert_allclose(path.position[-1], pts[-1], atol=2e-5)
    if shape == "arc":  # the circle passes through the middle point too
        assert np.linalg.norm(path.position - pts[1], axis=1).min() < length / 399
    sampled = float(np.linalg.norm(np.diff(path.position, axis=0), axis=1).sum())
    # a polyline sampled evenly by arc length cuts its corners between two samples
    assert sampled == pytest.approx(length, rel=3e-3 if shape == "polyline" else 1e-4)


def test_kind_label_names_every_factor() -> None:
    task = {"robot": {"name": "ur5"}, "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
            "trajectory": {"type": "circle", "samples": 24, "duration": 2.0},
            "stiffness": {"mode": "perpendicular", "space": "yz", "joint_bounds": [20, 1200]}}
    assert stress.kind_label(task) == "ur5 xyz+rx,ry yz perpendicular timed circle eq13 N=24"


def _run(mean: float | None, passed: bool, clear: bool | None = True, pos: float = 0.0, step: float = 0.5) -> dict:
    if mean is None:
        return {"timeout": True, "wall_s": 300.0}
    return {"mean": mean, "max": 2 * mean, "passed": passed, "clear": clear, "pos": pos, "step": step,
            "opt_ms_wp": 10.0}


@pytest.mark.parametrize(("new", "old", "lost"), [
    (_run(0.5, False), _run(0.4, True), "fails where the revision passes"),
    (_run(None, False), _run(0.4, True), "fails where the revision passes"),
    (_run(0.55, True), _run(0.5, True), ""),  # 0.05° above: within the 0.1° margin
    (_run(3.0, False), _run(2.8, False), "mean 0.20° above"),
    (_run(3.0, False), _run(None, False), ""),  # the revision timed out: nothing to lose against
    (_run(0.1, True), _run(0.4, False), ""),
])
def test_lost_follows_the_issue_rule(new: dict, old: dict, lost: str) -> None:
    assert stress_summary.lost({"new": new, "old": old}, 0.1) == lost


@pytest.mark.parametrize(("old", "flaw"), [
    (_run(0.0, False, pos=0.05), "held position missed by 0.05 m"),
    (_run(0.0, False, step=1.2), "a joint step 1.2 × its bound"),
    (_run(0.0, True, clear=False), "not clear of the scene"),
])
def test_a_loss_to_a_flawed_trajectory_is_counted_apart(old: dict, flaw: str) -> None:
    row = {"new": _run(0.5, False), "old": old}
    assert stress_summary.lost(row, 0.1).endswith(f"(the revision's trajectory: {flaw})")
    assert not stress_summary.fair_loss(row, 0.1)
    assert stress_summary.fair_loss({"new": _run(0.5, False), "old": _run(0.0, True)}, 0.1)
