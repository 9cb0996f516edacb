"""Pinocchio kinematics: a planar 2R URDF against its closed form, derivatives against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli.model.kinematics import kinematics, linear_jacobian_derivative, pose_residual, pose_residual_jacobian
from gcss_cli.model.robots import load_arm
from tests.test_ellipse import planar_2r_jacobian

URDF_2R = """<?xml version="1.0"?>
<robot name="planar2r">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.7 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="tip_fixed" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0.4 0 0"/></joint>
</robot>
"""


@pytest.fixture
def arm_2r(tmp_path):
    path = tmp_path / "planar2r.urdf"
    path.write_text(URDF_2R)
    return load_arm(urdf=path, end_effector="tip", q0=[0.3, 0.8])


def test_2r_urdf_matches_closed_form(arm_2r):
    for q in ([0.0, np.pi / 2], [0.3, 0.8], [-1.0, 2.0]):
        k = kinematics(arm_2r, np.array(q))
        np.testing.assert_allclose(k.jv[:2], planar_2r_jacobian(q[0], q[1], 0.7, 0.4), atol=1e-12)
        x = 0.7 * np.cos(q[0]) + 0.4 * np.cos(q[0] + q[1])
        assert k.position[0] == pytest.approx(x)


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova", "xarm7"])
def test_jacobian_derivatives_against_finite_differences(name):
    arm = load_arm(name)
    rng = np.random.default_rng(11)
    q = arm.q0 + 0.2 * rng.standard_normal(arm.n)
    k = kinematics(arm, q)
    h = linear_jacobian_derivative(k)
    target_p = k.position + 0.01
    target_R = k.rotation @ np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])
    idx = np.arange(6)
    jac = pose_residual_jacobian(k, target_R, idx)
    eps = 1e-6
    for j in range(arm.n):
        e = np.zeros(arm.n)
        e[j] = eps
        kp, km = kinematics(arm, q + e), kinematics(arm, q - e)
        np.testing.assert_allclose(h[:, :, j], (kp.jv - km.jv) / (2 * eps), atol=1e-8)
        fd = (pose_residual(kp, target_p, target_R, idx) - pose_residual(km, target_p, target_R, idx)) / (2 * eps)
        np.testing.assert_allclose(jac[:, j], fd, atol=1e-8)


def test_continuous_joints_round_trip():
    arm = load_arm("kinova")
    q = arm.q0 + 0.3
    np.testing.assert_allclose(arm.from_pin(arm.to_pin(q)), q, atol=1e-12)
    assert arm.model.nq == 9 and arm.n == 6
