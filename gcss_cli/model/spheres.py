"""The broad phase of the clearance: lower bounds of the pairs' distances from the geometries'
bounding spheres, batched over configurations, and how far those bounds can fall between two
configurations (conservative advancement).

A pair's bound is the least over its sphere pairs of the centres' distance less the radii (a
sphere against a plane: the centre's height over it less the radius); it is never above the
pair's signed distance. Between configurations q and q′ a sphere centre moves by at most
Σ_i ρ_i·|q′_i − q_i| (`SphereBounds.reach`), so a bound at q less both sides' moves bounds the
distance at q′ without any kinematics there.
"""

from __future__ import annotations

import numpy as np

from gcss_cli.model.batch import JointChains
from gcss_cli.model.collision import Geometry
from gcss_cli.model.robots import Arm


class SphereBounds:
    """The sphere bounds of the pairs of `geometries` (module docstring).

    Args:
        arm: the arm (its joint placements and limits bound how far a sphere moves).
        geometries: the arm's and the scene's geometries, each with its spheres.
        pairs: (a, b) index pairs into `geometries` (b a plane: its spheres are not used).
        chains: the joints that move each joint's link (`batch.joint_chains`).

    Attributes:
        reach: (S, n) ρ: a sphere centre moves by at most Σ_i ρ[s, i]·|Δq_i| [m] between any
            two configurations; None when a prismatic joint's range is unbounded.
        point_reach: (S, n) the same for any point within each sphere; None as `reach`.
        geometry_reach: (G, n) the largest `reach` over each geometry's spheres (0 for a fixed
            one); None as `reach`.
        geometry_point_reach: (G, n) the same of `point_reach`; None as `reach`.
    """

    def __init__(self, arm: Arm, geometries: list[Geometry], pairs: list[tuple[int, int]],
                 chains: JointChains) -> None:
        self._n_pairs = len(pairs)
        self._a = np.array([a for a, _ in pairs], dtype=int)
        self._b = np.array([b for _, b in pairs], dtype=int)
        self._sphere_rows(geometries, pairs)
        self.reach, self.point_reach = self._reaches(arm, chains)
        self.geometry_reach: np.ndarray | None = None
        self.geometry_point_reach: np.ndarray | None = None
        if self.reach is not None and self.point_reach is not None:
            self.geometry_reach = np.zeros((len(geometries), arm.n))
            self.geometry_point_reach = np.zeros((len(geometries), arm.n))
            np.maximum.at(self.geometry_reach, self._sph_owner, self.reach)
            np.maximum.at(self.geometry_point_reach, self._sph_owner, self.point_reach)

    def _sphere_rows(self, geometries: list[Geometry], pairs: list[tuple[int, int]]) -> None:
        """The sphere pairs of every pair (a sphere against the plane: its row alone), and
        `bounds`' operands.
        """
        sph = [(i, row) for i, g in enumerate(geometries) for row in g.spheres]
        self._sph_joint = np.array([geometries[i].joint for i, _ in sph], dtype=int)
        self._sph_centre = np.array([row[:3] for _, row in sph]).reshape(-1, 3)
        self._sph_radius = np.array([row[3] for _, row in sph])
        owner = self._sph_owner = np.array([i for i, _ in sph], dtype=int)
        sa: list[int] = []
        sb: list[int] = []
        seg: list[int] = []
        for a, b in pairs:
            seg.append(len(sa))
            ia = np.flatnonzero(owner == a)
            ib = np.flatnonzero(owner == b) if geometries[b].normal is None else np.array([-1])
            sa += np.repeat(ia, len(ib)).tolist()
            sb += np.tile(ib, len(ia)).tolist()
        self._sa, self._sb, self._seg = np.array(sa, dtype=int), np.array(sb, dtype=int), np.array(seg, dtype=int)
        plane_of = np.array([b for a, b in pairs], dtype=int)[np.searchsorted(self._seg, np.arange(len(sa)),
                                                                             side="right") - 1]
        self._sph_plane = self._sb < 0
        sph_normal = np.array([geometries[b].normal if geometries[b].normal is not None
                               else np.zeros(3) for b in plane_of]).reshape(-1, 3)
        sph_offset = np.array([geometries[b].offset for b in plane_of])
        # `bounds`' operands: the sphere pairs' two centres and their radius sums, and the plane
        # rows' centres, normals and offset + radius
        far, plane = ~self._sph_plane, self._sph_plane
        self._sphere_pairs = (self._sa[far], self._sb[far], self._sph_radius[self._sa[far]] + self._sph_radius[self._sb[far]])
        self._plane_pairs = (self._sa[plane], sph_normal[plane], sph_offset[plane] + self._sph_radius[self._sa[plane]])

    def _reaches(self, arm: Arm, chains: JointChains) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(S, n) ρ such that a sphere centre moves by at most Σ_i ρ[s, i]·|Δq_i| [m] between any
        two configurations — turning revolute joint i moves it by at most its distance to the
        joint's origin, which the link lengths along the chain bound whatever the joints do; a
        prismatic joint moves it by its own change — and the same for any point within each
        sphere (its radius added to the revolute joints' ρ). (None, None) when a prismatic
        joint's range is unbounded (no such bound).
        """
        model = arm.model
        rho = np.zeros((len(self._sph_joint), arm.n))
        point = np.zeros_like(rho)
        for s, (j, c) in enumerate(zip(self._sph_joint, self._sph_centre)):
            reach = float(np.linalg.norm(c))  # from the origin of its joint
            for i, kind, _, iv in reversed(chains[int(j)]):
                rho[s, iv] = reach if kind == "R" else 1.0
                point[s, iv] = reach + self._sph_radius[s] if kind == "R" else 1.0
                extension = 0.0 if kind == "R" else max(abs(arm.lower[iv]), abs(arm.upper[iv]))
                if not np.isfinite(extension):
                    return None, None
                reach += float(np.linalg.norm(model.jointPlacements[i].translation)) + extension
        return rho, point

    def bounds(self, rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Sphere lower bounds of the pairs' distances.

        Args:
            rot: (M, J, 3, 3) the joint frames' rotations (joint 0: the world, the identity).
            pos: (M, J, 3) the joint frames' origins [m].

        Returns:
            (M, pairs) a lower bound of each pair's signed distance [m].
        """
        if not self._n_pairs:
            return np.zeros((len(rot), 0))
        # every array has the configurations last (contiguous): sums and differences over
        # spheres are then row operations, and the reduction over each pair's rows one pass
        j = self._sph_joint
        rot_t = np.ascontiguousarray(rot.transpose(1, 2, 3, 0))[j]  # (S, 3, 3, M)
        centres = np.ascontiguousarray(pos.transpose(1, 2, 0))[j]  # (S, 3, M)
        for k in range(3):
            centres += rot_t[:, :, k, :] * self._sph_centre[:, k, None, None]
        (sa, sb, radii), (sa_plane, normal, offset) = self._sphere_pairs, self._plane_pairs
        gaps = np.empty((len(self._sa), len(rot)))
        diff = centres[sa] - centres[sb]  # (F, 3, M)
        diff *= diff
        gaps[~self._sph_plane] = np.sqrt(diff.sum(axis=1)) - radii[:, None]
        gaps[self._sph_plane] = (centres[sa_plane] * normal[:, :, None]).sum(axis=1) - offset[:, None]
        return np.minimum.reduceat(gaps, self._seg, axis=0).T

    def advanced(self, bounds: np.ndarray, q_ref: np.ndarray, q: np.ndarray,
                 dq: np.ndarray | None = None) -> np.ndarray | None:
        """Lower bounds of the pairs' distances at q from the bounds at q_ref, without kinematics at q.

        Args:
            bounds: (pairs,) the sphere bounds at q_ref [m] (`bounds`).
            q_ref: (n,) the configuration they are of [rad].
            q: (n,) the configuration asked about [rad].
            dq: (n,) a step from q [rad]: then also less how far the points of both sides move
                under dq at first order (|J(p)·dq| ≤ Σ_i (ρ_i + radius)·|dq_i|).

        Returns:
            (pairs,) the bounds less how far each side's spheres can have moved since q_ref
            (`geometry_reach`) [m]; None when no such bound exists (`reach` None).
        """
        if self.geometry_reach is None or self.geometry_point_reach is None:
            return None
        motion = self.geometry_reach @ np.abs(np.asarray(q, dtype=float) - q_ref)
        if dq is not None:
            motion = motion + self.geometry_point_reach @ np.abs(dq)
        return np.asarray(bounds - motion[self._a] - motion[self._b])
