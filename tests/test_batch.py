"""Batched kinematics (batch.py) against Pinocchio, one configuration at a time."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from gcss_cli.model import batch, ellipse
from gcss_cli.model.kinematics import (
    free_joints,
    kinematics,
    linear_jacobian_derivative,
    pose_residual,
    pose_residual_jacobian,
)
from gcss_cli.model.robots import load_arm


def _arm(name):
    return load_arm(name=name, urdf=None, end_effector=None, locked_joints=None, q0=None, problems=[])


def _assert_frames_match_pinocchio(arm, q, b):
    """The batch's end-effector pose and frame Jacobians equal Pinocchio's, configuration by configuration."""
    for s in range(len(q)):
        k = kinematics(arm, q[s])
        np.testing.assert_allclose(b.position[s], k.position, atol=1e-12)
        np.testing.assert_allclose(b.rotation[s], k.rotation, atol=1e-12)
        np.testing.assert_allclose(b.jv[s], k.jv, atol=1e-12)
        np.testing.assert_allclose(b.jw[s], k.jw, atol=1e-12)


@pytest.mark.parametrize("name", ["panda", "ur10", "kinova"])  # kinova: continuous joints (nq ≠ nv)
def test_batched_kinematics_match_pinocchio(name):
    arm = _arm(name)
    rng = np.random.default_rng(0)
    q = rng.uniform(-3, 3, (12, arm.n))
    b = batch.BatchKinematics(arm)(q)
    target_p, target_R = np.array([0.3, 0.1, 0.4]), pin.exp3(np.array([0.1, 0.2, 0.3]))
    idx = np.arange(6)
    h, a = batch.pose_residual(b, target_p, target_R, idx)
    djv = batch.linear_jacobian_derivative(b)
    _assert_frames_match_pinocchio(arm, q, b)
    for s in range(len(q)):
        k = kinematics(arm, q[s])
        np.testing.assert_allclose(h[s], pose_residual(k, target_p, target_R, idx), atol=1e-10)
        np.testing.assert_allclose(a[s], pose_residual_jacobian(k, target_R, idx), atol=1e-9)
        np.testing.assert_allclose(djv[s], linear_jacobian_derivative(k), atol=1e-12)


def test_batched_log3_and_its_jacobian_match_pinocchio():
    rng = np.random.default_rng(3)
    rots = np.array([pin.exp3(rng.normal(size=3) * scale) for scale in (1e-7, 1e-3, 0.3, 1.0, 2.5)])
    logs = batch.log3(rots)
    np.testing.assert_allclose(logs, [pin.log3(r) for r in rots], atol=1e-12)
    np.testing.assert_allclose(batch.jlog3(logs), [pin.Jlog3(r) for r in rots], atol=1e-9)


def test_projection_onto_the_pose_reaches_each_target():
    arm = _arm("panda")
    kin = batch.BatchKinematics(arm)
    rng = np.random.default_rng(1)
    q_true = np.array(arm.q0) + 0.2 * rng.standard_normal((8, arm.n))
    b = kin(q_true)
    q = batch.project_onto_pose(kin, q_true + 0.01 * rng.standard_normal(q_true.shape), b.position, b.rotation,
                                np.arange(5), arm.lower, arm.upper, steps=8)
    h, _ = batch.pose_residual(kin(q), b.position, b.rotation, np.arange(5), jacobian=False)
    assert np.abs(h).max() < 1e-10


def test_projection_onto_the_pose_converges_with_a_joint_held_at_its_limit():
    """Targets reached with joint 2 at its lower limit, starts perturbed beside them: where
    the minimum-norm step would push joint 2 through its limit, clipping it alone converges
    only linearly; holding it there and stepping with the others reaches the pose in 4 steps."""
    arm = _arm("panda")
    kin = batch.BatchKinematics(arm)
    rng = np.random.default_rng(2)
    q_true = np.array(arm.q0) + 0.2 * rng.standard_normal((16, arm.n))
    q_true[:, 1] = arm.lower[1]
    b = kin(q_true)
    idx = np.arange(5)
    start = q_true + 0.02 * rng.standard_normal(q_true.shape)
    start[:, 1] = arm.lower[1]
    q = batch.project_onto_pose(kin, start, b.position, b.rotation, idx, arm.lower, arm.upper, steps=4)
    h, _ = batch.pose_residual(kin(q), b.position, b.rotation, idx, jacobian=False)
    assert np.abs(h).max() < 1e-10
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)


def test_free_joints_move_neither_the_pose_nor_the_stiffness():
    arm = _arm("panda")
    assert free_joints(arm, np.arange(5)).tolist() == [False] * 6 + [True]  # rz free: the flange joint
    assert not free_joints(arm, np.arange(6)).any()  # rz held: none
    q = np.array([0.3, -0.4, 0.2, -2.0, 0.5, 1.8, 0.1])
    moved = q.copy()
    moved[6] += 1.3
    k0, k1 = kinematics(arm, q), kinematics(arm, moved)
    assert np.abs(pose_residual(k1, k0.position, k0.rotation, np.arange(5))).max() < 1e-12
    assert abs(pose_residual(k1, k0.position, k0.rotation, np.arange(6))[5]) > 1.0  # only rz changes
    kj = np.array([1200, 20, 1200, 20, 250, 20, 20.0])
    np.testing.assert_allclose(ellipse.compliance(k1.jv[:2], kj), ellipse.compliance(k0.jv[:2], kj), atol=1e-15)


MIXED_URDF = """<?xml version="1.0"?>
<robot name="mixed">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.2" rpy="0.1 -0.2 0.3"/><axis xyz="0.3 -0.5 0.8"/>
    <limit lower="-3" upper="3" velocity="2" effort="10"/></joint>
  <joint name="j2" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0.1 0.05 0" rpy="0 0.4 0"/><axis xyz="0.6 0 -0.8"/>
    <limit lower="-0.5" upper="0.5" velocity="1" effort="10"/></joint>
  <joint name="j3" type="revolute"><parent link="b"/><child link="c"/>
    <origin xyz="0 0.2 0.1" rpy="-0.7 0 1.1"/><axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" velocity="2" effort="10"/></joint>
  <joint name="j4" type="continuous"><parent link="c"/><child link="d"/>
    <origin xyz="0.15 0 0" rpy="0.2 0.3 -0.4"/><axis xyz="1 0 0"/>
    <limit velocity="2" effort="10"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="d"/><child link="tool"/>
    <origin xyz="0.05 0.02 0.1" rpy="0.5 0 0.2"/></joint>
</robot>
"""


def test_batched_kinematics_match_pinocchio_for_any_joint_axis(tmp_path):
    # unaligned, negative and axis-aligned revolute axes, a prismatic joint along a tilted axis,
    # a continuous joint and rotated placements: the frames turned onto z must not show
    urdf = tmp_path / "mixed.urdf"
    urdf.write_text(MIXED_URDF)
    arm = load_arm(urdf=urdf, end_effector="tool", locked_joints=[], problems=[])
    q = np.random.default_rng(1).uniform(-0.5, 0.5, (8, arm.n)) * np.array([6.0, 1.0, 6.0, 6.0])[: arm.n]
    _assert_frames_match_pinocchio(arm, q, batch.BatchKinematics(arm)(q))
