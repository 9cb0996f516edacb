"""The joint-impedance controller every scenario and the probe step MuJoCo with."""

from __future__ import annotations

import numpy as np

from gcss_cli.sim.mjcf import SimModel


class Controller:
    """Joint impedance with exact gravity/Coriolis compensation and an EE force."""

    def __init__(self, sm: SimModel, kj: np.ndarray, zeta: float) -> None:
        import mujoco

        self.mj = mujoco
        self.sm, self.kj, self.zeta = sm, np.asarray(kj, float), zeta
        self.jacp = np.zeros((3, sm.model.nv))
        m, d = sm.model, sm.data
        # diagonal of the mass matrix: last entry of each row of MuJoCo's sparse lower triangle
        self.madr = (m.M_rowadr + m.M_rownnz - 1)[sm.dof] if hasattr(m, "M_rowadr") else m.dof_Madr[sm.dof]
        # views of MuJoCo's buffers, taken once: the step runs tens of thousands of times a
        # scenario, and each attribute lookup on the bindings costs as much as the arithmetic
        self._mass = getattr(d, "M" if hasattr(m, "M_rowadr") else "qM")
        self._qpos, self._qvel, self._bias, self._applied = d.qpos, d.qvel, d.qfrc_bias, d.qfrc_applied
        # an active Cartesian stiffness on the end-effector position (world, [N/m]), or None
        self.k_active: np.ndarray | None = None

    def step(self, q_ref: np.ndarray, f_ext: np.ndarray | None, p_ref: np.ndarray | None = None) -> None:
        """One step towards q_ref [rad]; with `k_active`, also the Cartesian spring and damper
        J_vᵀ (K_a (p_ref − p) − D_c ṗ) towards p_ref [m, world] (`_cartesian_damping`).
        """
        mj, sm = self.mj, self.sm
        m, d = sm.model, sm.data
        mj.mj_step1(m, d)
        q = self._qpos[sm.qadr]
        qd = self._qvel[sm.dof]
        damp = 2.0 * self.zeta * np.sqrt(self.kj * self._mass[self.madr])
        tau = self._applied  # written in place: MuJoCo reads it in mj_step2
        tau[:] = self._bias
        tau[sm.dof] += self.kj * (q_ref - q) - damp * qd
        if self.k_active is not None and p_ref is not None:
            mj.mj_jacSite(m, d, self.jacp, None, sm.site)
            force = self.k_active @ (p_ref - d.site_xpos[sm.site]) - self._cartesian_damping() @ (self.jacp @ d.qvel)
            tau += self.jacp.T @ force
        if f_ext is not None:
            mj.mj_jacSite(m, d, self.jacp, None, sm.site)
            tau += self.jacp.T @ f_ext
        mj.mj_step2(m, d)

    def _cartesian_damping(self) -> np.ndarray:
        """D_c = 2ζ Σᵢ sqrt(kᵢ mᵢ) uᵢuᵢᵀ [N·s/m] over the eigenpairs (kᵢ, uᵢ) of the active
        stiffness, mᵢ = 1/(uᵢᵀ J M⁻¹ Jᵀ uᵢ) the arm's effective mass along uᵢ (after mj_step1).
        """
        m, d = self.sm.model, self.sm.data
        jm = np.empty_like(self.jacp)
        self.mj.mj_solveM(m, d, jm, self.jacp)  # rows of J M⁻¹
        lam_inv = jm @ self.jacp.T
        assert self.k_active is not None  # only called with an active stiffness
        k, u = np.linalg.eigh(self.k_active)
        mass = 1.0 / np.maximum(np.einsum("ji,jk,ki->i", u, lam_inv, u), 1e-12)
        damping: np.ndarray = (u * (2.0 * self.zeta * np.sqrt(np.maximum(k, 0.0) * mass))) @ u.T
        return damping

    def contact_force(self) -> np.ndarray:
        """World force of the slot on the bolt [N]."""
        mj, sm = self.mj, self.sm
        m, d = sm.model, sm.data
        f = np.zeros(3)
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if sm.bolt not in (c.geom1, c.geom2):
                continue
            mj.mj_contactForce(m, d, i, f6)
            fw = c.frame.reshape(3, 3).T @ f6[:3]  # force of geom1 on geom2, world
            f += fw if c.geom2 == sm.bolt else -fw
        return f
