"""Clearance: signed distances between the arm's collision geometry, the scene around it
and the arm's own links, with their derivatives in the joint angles.

The geometries and the pairs checked are `model.collision`'s; the broad phase and the
conservative advancement, `model.spheres`'. Cost: coal computes a pair's distance only where
the pair's bounding spheres come within the distance asked for. A pair's signed distance d,
with witness points p1, p2 and the normal n from the first to the second, has the
derivative ∂d/∂q = nᵀ(J(p2) − J(p1)), J(p) = J_v − [p − o]× J_ω the velocity Jacobian of
the point p fixed to its link (o the link's joint origin, world-aligned axes).
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from gcss_cli.model.batch import BatchKinematics, joint_chains
from gcss_cli.model.collision import MOUNTING_PLANE, Obstacle, arm_geometries, checked_pairs, obstacle_geometry
from gcss_cli.model.kinematics import cross
from gcss_cli.model.robots import Arm
from gcss_cli.model.spheres import SphereBounds

# GJK's and EPA's tolerance [m]: coal's default 1e-6 makes the distance noisy at that level,
# which a finite-difference check of its derivative sees; the cost is a few iterations more
DISTANCE_TOL = 1e-9


@dataclass(frozen=True)
class Distance:
    """One pair's signed distance, from coal.

    Attributes:
        pair: the pair's index into `Clearance.pairs`.
        distance: the signed distance [m] (negative: the shapes overlap).
        p1: (3,) the first geometry's witness point, world [m].
        p2: (3,) the second geometry's witness point, world [m].
        normal: (3,) the unit normal from the first geometry to the second, world.
    """

    pair: int
    distance: float
    p1: np.ndarray
    p2: np.ndarray
    normal: np.ndarray


@dataclass(frozen=True)
class Known:
    """Lower bounds of the pairs' signed distances (M, pairs) [m] at configurations q (M,n)
    [rad] (exact where computed), carried with samples that move on (`Clearance.clear_known`):
    a pair's distance falls by at most its relative reach · |Δq| (`Clearance._relative_reach`).
    """

    q: np.ndarray
    lower: np.ndarray

    def take(self, rows: np.ndarray) -> Known:
        """The rows `rows` (indices or a mask)."""
        return Known(self.q[rows], self.lower[rows])

    @staticmethod
    def none(q: np.ndarray, pairs: int) -> Known:
        """Nothing known at configurations q (M,n) of `pairs` pairs."""
        return Known(np.array(q, dtype=float), np.full((len(q), pairs), -np.inf))

    @staticmethod
    def stack(parts: Sequence[Known]) -> Known:
        """The rows of `parts`, one after the other."""
        return Known(np.vstack([p.q for p in parts]), np.vstack([p.lower for p in parts]))


class Clearance:
    """The arm's clearance to a scene and to itself (see the module's docstring).

    Args:
        arm: the arm (its URDF's collision geometry is loaded).
        obstacles: the scene's fixed shapes, the mounting plane among them.
        margin: the least distance every pair must keep [m].
        srdf: an SRDF whose `disable_collisions` pairs are left out; None: no self-collision pairs.
        package_dirs: folders searched for the URDF's `package://` meshes first.
        plane_names: obstacles that are mounting surfaces (paired from PLANE_FIRST_JOINT on).
    """

    def __init__(self, arm: Arm, obstacles: list[Obstacle], margin: float, srdf: Path | None = None,
                 package_dirs: Sequence[Path | str] = (), plane_names: tuple[str, ...] = (MOUNTING_PLANE,)) -> None:
        self.arm, self.margin = arm, float(margin)
        self.scene = list(obstacles)
        self.links = list(arm_geometries(arm, package_dirs))
        self.obstacles = [obstacle_geometry(o) for o in obstacles]
        self.geometries = self.links + self.obstacles
        pairs = checked_pairs(arm, self.links, self.obstacles, srdf, plane_names)
        self.pairs = pairs
        self.names = [f"{self.geometries[a].name}–{self.geometries[b].name}" for a, b in pairs]
        self._a = np.array([a for a, _ in pairs], dtype=int)
        self._b = np.array([b for _, b in pairs], dtype=int)
        model = arm.model
        chains = joint_chains(model)
        self._spheres = SphereBounds(arm, self.geometries, pairs, chains)
        self._joints = [c[-1] for i, c in chains.items() if i > 0]
        self._moves = np.zeros((model.njoints, model.njoints), dtype=bool)  # [link's joint, moving joint]
        for i, chain in chains.items():
            self._moves[i, [c[0] for c in chain]] = True
        self._joint = np.array([g.joint for g in self.geometries], dtype=int)
        self._pair_reach = self._relative_reach()
        self._prismatic = np.array([iv for _, kind, _, iv in self._joints if kind == "P"], dtype=int)
        # every geometry's shape and placement on its joint, by geometry index
        self._shapes = [g.shape for g in self.geometries]
        self._local_r = np.array([g.rotation for g in self.geometries], dtype=float).reshape(-1, 3, 3)
        self._local_t = np.array([g.translation for g in self.geometries], dtype=float).reshape(-1, 3)
        self._data = arm.model.createData()
        # (key, q, (frames, origins, sphere bounds)) of the last q whose state was computed (`_state`)
        self._state_of: tuple[bytes, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._kin = BatchKinematics(arm)
        self._request = coal.DistanceRequest()
        self._request.gjk_tolerance = self._request.epa_tolerance = DISTANCE_TOL

    def _relative_reach(self) -> np.ndarray | None:
        """(pairs, n) [m/rad]: pair k's distance falls by at most Σ_i reach[k, i]·|Δq_i|. A joint that
        moves both sides moves them rigidly together; one that moves one side, its points by at
        most that side's `SphereBounds.geometry_point_reach` (None as that).
        """
        reach = self._spheres.geometry_point_reach
        if reach is None:
            return None
        out = np.zeros((len(self.pairs), self.arm.n))
        for k, (a, b) in enumerate(self.pairs):
            for m, _, _, iv in self._joints:
                moves_a, moves_b = self._moves[self._joint[a], m], self._moves[self._joint[b], m]
                if moves_a != moves_b:
                    out[k, iv] = reach[a if moves_a else b, iv]
        return out

    def scene_arrays(self) -> dict[str, np.ndarray]:
        """The obstacles as arrays (for result.npz and the recording): names, shapes, sizes
        (K,3) [m] (box: edge lengths; cylinder: radius, length, 0; sphere: radius, 0, 0; a
        mesh: its scale), positions (K,3) [m], rotations (K,3,3), mesh files ("" if none).
        """
        size = [list(o.size)[:3] + [0.0] * (3 - len(o.size[:3])) for o in self.scene]
        return {"obstacle_names": np.array([o.name for o in self.scene], dtype=str),
                "obstacle_shapes": np.array([o.shape for o in self.scene], dtype=str),
                "obstacle_sizes": np.array(size, dtype=float).reshape(-1, 3),
                "obstacle_positions": np.array([o.position for o in self.scene], dtype=float).reshape(-1, 3),
                "obstacle_rotations": np.array([o.rotation for o in self.scene], dtype=float).reshape(-1, 3, 3),
                "obstacle_meshes": np.array([str(o.mesh or "") for o in self.scene], dtype=str)}

    @property
    def active(self) -> bool:
        """Whether any pair is checked."""
        return bool(self.pairs)

    @property
    def _reach(self) -> np.ndarray | None:
        """(S, n) how far each bounding sphere's centre can move per joint [m/rad] (`SphereBounds.reach`)."""
        return self._spheres.reach

    def _state(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The joint frames (J,3,3), (J,3) [m] and the pairs' sphere bounds (pairs,) [m] at
        joint angles q (n,), with the joint Jacobians at q left in `self._data`; kept for the
        last q asked (a solver asks for the gap and the rows at the same point).
        """
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if self._state_of is None or self._state_of[0] != key:
            pin.computeJointJacobians(self.arm.model, self._data, self.arm.to_pin(q))
            oMi, frames = self._data.oMi, np.empty((self.arm.model.njoints, 4, 4))
            for i in range(len(frames)):  # one conversion a joint (iterating over oMi copies each)
                frames[i] = oMi[i].homogeneous
            rot, pos = frames[:, :3, :3], frames[:, :3, 3]
            self._state_of = (key, q.copy(), (rot, pos, self._spheres.bounds(rot[None], pos[None])[0]))
        return self._state_of[2]

    def _advanced_bounds(self, q: np.ndarray, dq: np.ndarray | None = None) -> np.ndarray | None:
        """(pairs,) lower bounds [m] of the pairs' distances at q (n,) without kinematics there:
        the kept configuration's sphere bounds less how far each side's spheres can have moved
        since and, with dq, less how far the points of both sides move under dq at first order
        (`SphereBounds.advanced`); None without a kept state or a bound.
        """
        if self._state_of is None:
            return None
        _, q_ref, (_, _, lb) = self._state_of
        return self._spheres.advanced(lb, q_ref, q, dq)

    def step_free(self, q: np.ndarray, dq: np.ndarray) -> bool:
        """Whether every pair is certainly farther than the margin at q (n,) and its linearised
        distance d + ∂d/∂q·dq stays so for the step dq [rad]: the kept sphere bounds less how
        much closer the pair can have come and how far its points move under dq at first order
        (|J(p)·dq| ≤ Σ_i (ρ_i + radius)·|dq_i|, `SphereBounds.reach`) are above the margin. Needs no
        kinematics at q.
        """
        if not self.pairs:
            return True
        lb = self._advanced_bounds(q, dq)
        return lb is not None and bool(lb.min() > self.margin)

    def _apart(self, q: np.ndarray, within: float) -> bool:
        """Whether no pair's spheres can come within `within` [m] at q (n,): the sphere bounds
        at the last configuration whose state is kept, less how much closer each pair can have
        come since (`_advanced_bounds`), are at least that far apart (conservative advancement).
        """
        lb = self._advanced_bounds(q)
        return lb is not None and bool(lb.min(initial=np.inf) >= within)

    def _transform(self, rot: np.ndarray, pos: np.ndarray, i: int) -> coal.Transform3s:
        g = self.geometries[i]
        if g.joint == 0:
            return coal.Transform3s(g.rotation, g.translation)
        r = rot[g.joint]
        return coal.Transform3s(r @ g.rotation, r @ g.translation + pos[g.joint])

    def _distance(self, rot: np.ndarray, pos: np.ndarray, k: int) -> Distance:
        """Pair k's signed distance for joint frames (J,3,3), (J,3)."""
        r = coal.DistanceResult()
        self._distance_only(rot, pos, k, r)
        return Distance(k, float(r.min_distance), np.array(r.getNearestPoint1()), np.array(r.getNearestPoint2()),
                        np.array(r.normal))

    def distances(self, q: np.ndarray, within: float) -> list[Distance]:
        """Signed distances [m] at joint angles q (n,) of the pairs whose bounding spheres
        come within `within` [m] of each other (the others are farther than that).
        """
        if self._apart(q, within):
            return []
        rot, pos, lb = self._state(q)
        return [self._distance(rot, pos, int(k)) for k in np.flatnonzero(lb < within)]

    def least(self, q: np.ndarray) -> Distance | None:
        """The pair of least signed distance at q (n,) (exact: a pair is skipped only when
        its bounding spheres are farther apart than the least distance found); None
        without pairs.
        """
        if not self.pairs:
            return None
        rot, pos, lb = self._state(q)
        best: Distance | None = None
        for k in np.argsort(lb):
            if best is not None and lb[k] >= best.distance:
                break
            d = self._distance(rot, pos, int(k))
            if best is None or d.distance < best.distance:
                best = d
        return best

    def rows(self, q: np.ndarray, within: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The constraints d − margin ≥ 0 of the pairs closer than margin + `within` [m]
        at q (n,): values (k,) [m], their gradients (k,n) [m/rad] and the pair indices (k,).
        One configuration: Pinocchio's frames and joint Jacobians (`rows_along` batches).
        """
        values, grads, which = [], [], []
        if self.pairs and not self._apart(q, self.margin + within):
            rot, pos, lb = self._state(q)  # the joint Jacobians at q are in self._data
            for k in np.flatnonzero(lb < self.margin + within):
                d = self._distance(rot, pos, int(k))
                if d.distance >= self.margin + within:
                    continue
                a, b = self.pairs[int(k)]
                values.append(d.distance - self.margin)
                grads.append(d.normal @ (self._point_jacobian(pos, self.geometries[b].joint, d.p2)
                                         - self._point_jacobian(pos, self.geometries[a].joint, d.p1)))
                which.append(int(k))
        return np.array(values), np.array(grads).reshape(-1, self.arm.n), np.array(which, dtype=int)

    def _point_jacobian(self, pos: np.ndarray, joint: int, p: np.ndarray) -> np.ndarray:
        """Velocity Jacobian (3,n) [m/rad] of the world point p fixed to `joint`'s link
        (after `pin.computeJointJacobians`): J_v − [p − o]× J_ω.
        """
        if joint == 0:
            return np.zeros((3, self.arm.n))
        j = pin.getJointJacobian(self.arm.model, self._data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return np.asarray(j[:3] - cross(p - pos[joint], j[3:].T).T)

    def rows_along(self, qs: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`rows` for given pairs at many configurations: rows (R,2) of (configuration, pair)
        of qs (M,n); values (R,) [m] and gradients (R,n) [m/rad] (frames and Jacobians batched).
        """
        values, grads = np.empty(len(rows)), np.zeros((len(rows), self.arm.n))
        if not len(rows):
            return values, grads
        rot, pos = self._kin.joint_placements(qs)
        at, pair = rows[:, 0], rows[:, 1]
        ra, ta = self._placed_rows(rot, pos, at, self._a[pair])
        rb, tb = self._placed_rows(rot, pos, at, self._b[pair])
        shapes, request, found = self._shapes, self._request, []
        for r, (a, b) in enumerate(zip(self._a[pair].tolist(), self._b[pair].tolist())):
            res = coal.DistanceResult()
            d = coal.distance(shapes[a], coal.Transform3s(ra[r], ta[r]), shapes[b], coal.Transform3s(rb[r], tb[r]),
                              request, res)
            found.append((d, res.getNearestPoint1(), res.getNearestPoint2(), res.normal))
        values = np.array([f[0] for f in found]) - self.margin
        p1, p2, normal = (np.array([f[i] for f in found]).reshape(-1, 3) for i in (1, 2, 3))
        ja, jb = self._joint[self._a[pair]], self._joint[self._b[pair]]
        for m, kind, axis, iv in self._joints:
            w = rot[at, m] @ axis  # joint m's axis in the world (R,3)
            for side, p, sign in ((jb, p2, 1.0), (ja, p1, -1.0)):
                moved = self._moves[side, m]  # does joint m move that side's link?
                if not moved.any():
                    continue
                col = np.cross(w[moved], p[moved] - pos[at[moved], m]) if kind == "R" else w[moved]
                grads[moved, iv] += sign * (normal[moved] * col).sum(axis=1)
        return values, grads

    def least_along(self, qs: np.ndarray, exact_below: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
        """The least signed distance [m] at every configuration of qs (M,n) and its pair
        (M,) (−1 without pairs): exact where it is below `exact_below` [m] and where it is
        the least of all (branch and bound over the bounding spheres); elsewhere a lower
        bound of it (≥ exact_below).

        Each exact distance also bounds the same pair at the other configurations, less how
        much closer it can have come (`_relative_reach`; only between configurations within
        the prismatic joints' ranges, where their reach holds). On a densely sampled path (the
        controller's samples) that is far tighter than the spheres' bound.
        """
        dist, pair = np.full(len(qs), np.inf), np.full(len(qs), -1)
        if not self.pairs or not len(qs):
            return dist, pair
        rot, pos = self._kin.joint_placements(qs)
        values = self._spheres.bounds(rot, pos)  # lower bounds (configuration, pair) [m]: exact once computed
        exact = np.zeros(values.shape, dtype=bool)
        least = np.full(len(qs), np.inf)  # each configuration's least exact distance so far
        slide = self._prismatic
        within = np.all((qs[:, slide] >= self.arm.lower[slide]) & (qs[:, slide] <= self.arm.upper[slide]), axis=1)

        def compute(i: int, k: int) -> None:
            d = self._distance_only(rot[i], pos[i], k)
            values[i, k], exact[i, k], least[i] = d, True, min(least[i], d)
            if self._pair_reach is not None and within[i]:  # d bounds the pair elsewhere, less how much closer
                bound = np.where(within, d - np.abs(qs - qs[i]) @ self._pair_reach[k], -np.inf)
                values[:, k] = np.where(exact[:, k], values[:, k], np.maximum(values[:, k], bound))

        # the configuration of least bound first: its least is an upper bound of the least of all
        first = int(np.argmin(values.min(axis=1)))
        for k in np.argsort(values[first]):
            if values[first, k] >= least[first]:
                break
            compute(first, int(k))
        best = least[first]  # the least exact distance so far
        i_all, k_all = np.nonzero(~exact & (values < max(exact_below, best)))
        heap = list(zip(values[i_all, k_all].tolist(), i_all.tolist(), k_all.tolist()))
        heapq.heapify(heap)
        while heap:  # branch and bound: the entry of least bound first
            bound, i, k = heapq.heappop(heap)
            if bound >= exact_below and bound >= best:
                break  # every other entry is at least as far: neither below exact_below nor the least of all
            if exact[i, k] or bound >= least[i]:
                continue  # computed, or not configuration i's least
            if values[i, k] > bound:  # tightened since it was queued
                heapq.heappush(heap, (float(values[i, k]), i, k))
                continue
            compute(i, k)
            best = min(best, least[i])
        return values.min(axis=1), values.argmin(axis=1)

    def _distance_only(self, rot: np.ndarray, pos: np.ndarray, k: int, result: coal.DistanceResult | None = None
                       ) -> float:
        """Pair k's signed distance [m] for joint frames (J,3,3), (J,3); `result` receives coal's points."""
        a, b = self.pairs[k]
        return float(coal.distance(self.geometries[a].shape, self._transform(rot, pos, a), self.geometries[b].shape,
                                   self._transform(rot, pos, b), self._request,
                                   coal.DistanceResult() if result is None else result))

    def clear(self, qs: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Which configurations of qs (M,n) keep every pair at least margin − tol apart
        (M,) bool: the bounding spheres batched, the mounting plane against the hulls'
        vertices, coal only for the other pairs whose spheres come that close.
        """
        return self.clear_known(qs, tol)[0]

    def clear_known(self, qs: np.ndarray, tol: float = 0.0, known: Known | None = None) -> tuple[np.ndarray, Known]:
        """`clear`, for configurations that moved on from others whose pair distances are
        known: a pair is certainly far enough apart where its known bound at the earlier
        configuration less how far its points can have moved since (`Known`) is, so coal runs
        only where neither that nor the bounding spheres say so (the same answer as `clear`).

        Args:
            qs: the configurations (M,n) [rad].
            tol: how far below the margin a pair may come [m].
            known: the pairs' distance bounds at earlier configurations, one a row of qs; None: none.

        Returns:
            (which keep the margin (M,) bool, the pairs' distance bounds at qs: exact where coal
            or the plane's vertices gave them).
        """
        m = len(qs)
        ok = np.ones(m, dtype=bool)
        if not self.pairs or not m:
            return ok, Known(np.array(qs, dtype=float), np.full((m, len(self.pairs)), -np.inf))
        limit = self.margin - tol
        lower = np.full((m, len(self.pairs)), -np.inf)
        reach = self._pair_reach
        if known is not None and reach is not None:  # how much closer each pair can have come
            lower = known.lower - np.abs(qs - known.q) @ reach.T
        # the configurations some pair of which is not certainly clear yet: their frames and spheres
        todo = np.flatnonzero((lower < limit).any(axis=1))
        if not todo.size:
            return ok, Known(np.array(qs, dtype=float), lower)
        rot, pos = self._kin.joint_placements(qs[todo])
        lower[todo] = np.maximum(lower[todo], self._spheres.bounds(rot, pos))
        for k, (a, b) in enumerate(self.pairs):
            ga, gb = self.geometries[a], self.geometries[b]
            close_t = np.flatnonzero(ok[todo] & (lower[todo, k] < limit))  # into todo
            if not close_t.size:
                continue
            close = todo[close_t]
            if gb.normal is not None and ga.points is not None:  # a hull's distance to a plane: its lowest vertex
                up = rot[close_t, ga.joint].transpose(0, 2, 1) @ gb.normal  # the normal in the link's axes (M,3)
                d = (ga.points @ up.T).min(axis=0) + pos[close_t, ga.joint] @ gb.normal - gb.offset
            else:
                d = self._pair_distances(rot[close_t], pos[close_t], a, b)
            lower[close, k] = d
            ok[close] = d >= limit
        return ok, Known(np.array(qs, dtype=float), lower)

    def _pair_distances(self, rot: np.ndarray, pos: np.ndarray, a: int, b: int) -> np.ndarray:
        """Signed distances (M,) [m] of geometries a and b for joint frames (M,J,3,3), (M,J,3):
        b's placement relative to a's computed batched, one coal call a configuration.
        """
        ra, ta = self._placed(rot, pos, a)
        rb, tb = self._placed(rot, pos, b)
        rel_r = ra.transpose(0, 2, 1) @ rb
        rel_t = (ra.transpose(0, 2, 1) @ (tb - ta)[:, :, None])[:, :, 0]
        sa, sb, req, here = self.geometries[a].shape, self.geometries[b].shape, self._request, coal.Transform3s()
        return np.array([coal.distance(sa, here, sb, coal.Transform3s(r, t), req, coal.DistanceResult())
                         for r, t in zip(rel_r, rel_t)])

    def _placed_rows(self, rot: np.ndarray, pos: np.ndarray, at: np.ndarray,
                     geometry: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geometries' rotations (R,3,3) and positions (R,3) in the world, row r being
        geometry[r] at configuration at[r] of the frames (M,J,3,3), (M,J,3).
        """
        j = self._joint[geometry]
        r = rot[at, j]
        local_r, local_t = self._local_r[geometry], self._local_t[geometry]
        return r @ local_r, (r @ local_t[:, :, None])[:, :, 0] + pos[at, j]

    def _placed(self, rot: np.ndarray, pos: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Geometry i's rotations (M,3,3) and positions (M,3) in the world."""
        g = self.geometries[i]
        if g.joint == 0:
            return np.broadcast_to(g.rotation, (len(rot), 3, 3)), np.broadcast_to(g.translation, (len(rot), 3))
        r = rot[:, g.joint]
        return r @ g.rotation, r @ g.translation + pos[:, g.joint]



__all__ = ["Clearance", "Distance", "Known"]
