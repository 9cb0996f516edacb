"""Clearance: signed distances between the arm's collision geometry, the scene around it
and the arm's own links, with their derivatives in the joint angles.

The arm's collision geometry is its URDF's (Pinocchio's `GeometryModel`), each mesh taken
as its convex hull, so coal's GJK/EPA returns a signed distance (negative inside) and the
hull is never smaller than the mesh; the obstacles are coal shapes fixed in the world; the
mounting plane is a half-space. The pairs checked:

- every obstacle with every geometry that moves;
- the mounting plane with the geometries moved by the second joint on (the base and the
  first link stand on it whatever the joints do);
- the arm's own geometries on different joints, less the pairs its SRDF disables.

Cost: a bounding sphere per geometry is the broad phase; coal computes a pair's distance
only where the spheres come within the distance asked for. A pair's signed distance d,
with witness points p1, p2 and the normal n from the first to the second, has the
derivative ∂d/∂q = nᵀ(J(p2) − J(p1)), J(p) = J_v − [p − o]× J_ω the velocity Jacobian of
the point p fixed to its link (o the link's joint origin, world-aligned axes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from gcss_cli.model.batch import BatchKinematics, joint_axis
from gcss_cli.model.kinematics import cross
from gcss_cli.model.robots import Arm, default_package_dirs

MOUNTING_PLANE = "mounting plane"
# Joints below this index do not move a geometry relative to the mounting plane (0: the
# base; 1: the first joint turns the first link about the base's own axis).
PLANE_FIRST_JOINT = 2
# GJK's and EPA's tolerance [m]: coal's default 1e-6 makes the distance noisy at that level,
# which a finite-difference check of its derivative sees; the cost is a few iterations more
DISTANCE_TOL = 1e-9
MAX_SPHERES = 6  # spheres of the broad phase a mesh's hull is held in, at most


@dataclass(frozen=True)
class Obstacle:
    """A fixed shape of the scene, in the world.

    Attributes:
        name: how reports name it.
        shape: plane | box | cylinder | sphere | mesh.
        size: box: full edge lengths (x, y, z) [m]; cylinder: (radius, length) [m], its axis
            the local z; sphere: (radius,) [m]; plane: ().
        position: its centre [m] (a plane: a point on it).
        rotation: (3,3) its axes in the world (a plane: the third column is its normal,
            pointing to the side the arm is on).
        mesh: a mesh file (shape mesh; its convex hull is used), scaled by `size` when given.
    """

    name: str
    shape: str
    size: tuple[float, ...] = ()
    position: tuple[float, ...] = (0.0, 0.0, 0.0)
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    mesh: Path | None = None


@dataclass(frozen=True)
class Geometry:
    """A convex collision shape on a joint (0: fixed in the world)."""

    name: str
    joint: int
    rotation: np.ndarray  # (3,3) in its joint's frame
    translation: np.ndarray  # (3,) [m]
    shape: coal.CollisionGeometry
    spheres: np.ndarray  # (S,4) spheres that together hold the shape: centre in its joint's frame, radius [m]
    points: np.ndarray | None = None  # hull vertices in its joint's frame (M,3) [m], when a mesh
    normal: np.ndarray | None = None  # the plane's unit normal (world)
    offset: float = 0.0  # the plane: n·x = offset [m]


@dataclass(frozen=True)
class Distance:
    """One pair's signed distance [m], witness points p1, p2 (world) and normal (1 → 2)."""

    pair: int
    distance: float
    p1: np.ndarray
    p2: np.ndarray
    normal: np.ndarray


def _convex(shape: coal.CollisionGeometry) -> tuple[coal.CollisionGeometry, np.ndarray | None]:
    """A mesh's convex hull (and its vertices); a primitive as it is."""
    if isinstance(shape, coal.BVHModelBase):
        shape.buildConvexRepresentation(False)
        hull = shape.convex
        return hull, np.array(hull.points(), dtype=float).reshape(-1, 3)
    return shape, None


def _spheres(shape: coal.CollisionGeometry, rotation: np.ndarray, translation: np.ndarray,
             points: np.ndarray | None) -> np.ndarray:
    """Spheres (S,4) (centre in the joint's frame, radius [m]) whose union holds the shape.
    A hull lies in the cylinder around its vertices' principal axis that holds them all
    (a cylinder is convex); that cylinder is cut into S pieces of about its diameter's
    length, each inside one sphere. A primitive: the sphere around its bounding box.
    """
    if points is None:
        shape.computeLocalAABB()
        box = shape.aabb_local
        lo, hi = np.array(box.min_), np.array(box.max_)
        return np.array([[*(rotation @ (0.5 * (lo + hi)) + translation), 0.5 * np.linalg.norm(hi - lo)]])
    world = points @ rotation.T + translation
    mean = world.mean(axis=0)
    axis = np.linalg.svd(world - mean, full_matrices=False)[2][0]
    t = (world - mean) @ axis
    radius = float(np.linalg.norm(world - mean - np.outer(t, axis), axis=1).max())
    count = int(np.clip(np.ceil((t.max() - t.min()) / max(2.0 * radius, 1e-9)), 1, MAX_SPHERES))
    half = 0.5 * (t.max() - t.min()) / count
    mids = t.min() + half * (2 * np.arange(count) + 1)
    return np.column_stack([mean + np.outer(mids, axis), np.full(count, np.hypot(radius, half))])


def _obstacle_shape(o: Obstacle) -> coal.CollisionGeometry:
    if o.shape == "box":
        return coal.Box(*o.size)
    if o.shape == "cylinder":
        return coal.Cylinder(o.size[0], o.size[1])
    if o.shape == "sphere":
        return coal.Sphere(o.size[0])
    if o.shape == "mesh":
        loader = coal.MeshLoader()
        scale = np.array(o.size if o.size else (1.0, 1.0, 1.0), dtype=float)
        return loader.load(str(o.mesh), scale)
    raise ValueError(f"unknown obstacle shape '{o.shape}'")


def _obstacle(o: Obstacle) -> Geometry:
    rot = np.asarray(o.rotation, dtype=float)
    pos = np.asarray(o.position, dtype=float)
    if o.shape == "plane":
        normal = rot[:, 2] / np.linalg.norm(rot[:, 2])
        offset = float(normal @ pos)
        # coal's half-space n·x ≤ offset is the solid: the side away from the arm
        return Geometry(o.name, 0, np.eye(3), np.zeros(3), coal.Halfspace(normal, offset), np.zeros((0, 4)),
                        normal=normal, offset=offset)
    shape, points = _convex(_obstacle_shape(o))
    return Geometry(o.name, 0, rot, pos, shape, _spheres(shape, rot, pos, points), points=points)


# The arms' collision shapes by (URDF path, its modification time, locked joints, reference
# configuration, package folders): loading the meshes and their hulls costs 60-80 ms an arm.
_GEOMETRIES: dict[tuple[object, ...], list[Geometry]] = {}


def _arm_geometries(arm: Arm, package_dirs: Sequence[Path | str]) -> list[Geometry]:
    """The arm's collision shapes from its URDF, on the joints of `arm.model` (the locked
    joints' shapes ride on their parents, at the arm's reference configuration); shared
    between calls for the same URDF (the shapes are never changed).
    """
    path = Path(arm.urdf_path)
    key = (str(path), path.stat().st_mtime_ns if path.is_file() else None, tuple(arm.locked_joints),
           None if arm.reference is None else arm.reference.tobytes(), tuple(str(d) for d in package_dirs))
    if key not in _GEOMETRIES:
        _GEOMETRIES[key] = _load_geometries(arm, package_dirs)
    return _GEOMETRIES[key]


def _load_geometries(arm: Arm, package_dirs: Sequence[Path | str]) -> list[Geometry]:
    full = pin.buildModelFromUrdf(str(arm.urdf_path))
    dirs = [str(d) for d in package_dirs] + [str(d) for d in default_package_dirs()]
    geom = pin.buildGeomFromUrdf(full, str(arm.urdf_path), pin.COLLISION, package_dirs=dirs)
    if arm.locked_joints:
        ref = arm.reference if arm.reference is not None else pin.neutral(full)
        _, geom = pin.buildReducedModel(full, geom, [full.getJointId(j) for j in arm.locked_joints], ref)
    out = []
    for g in geom.geometryObjects:
        shape, points = _convex(g.geometry)
        if points is not None and len(points) == 0:
            continue
        rot, trans = np.array(g.placement.rotation), np.array(g.placement.translation)
        link = arm.model.frames[g.parentFrame].name if g.parentFrame < len(arm.model.frames) else g.name
        out.append(Geometry(link, int(g.parentJoint), rot, trans, shape, _spheres(shape, rot, trans, points),
                            points=None if points is None else points @ rot.T + trans))
    return out


def disabled_pairs(srdf: Path) -> set[frozenset[str]]:
    """The link pairs an SRDF's `disable_collisions` elements name."""
    import xml.etree.ElementTree as ET

    root = ET.parse(srdf).getroot()
    return {frozenset((e.get("link1", ""), e.get("link2", ""))) for e in root.iter("disable_collisions")}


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
        self.links = list(_arm_geometries(arm, package_dirs))
        self.obstacles = [_obstacle(o) for o in obstacles]
        self.geometries = self.links + self.obstacles
        pairs: list[tuple[int, int]] = []
        off = set() if srdf is None else disabled_pairs(srdf)
        parents = list(arm.model.parents)
        if srdf is not None:
            for a in range(len(self.links)):
                for b in range(a + 1, len(self.links)):
                    la, lb = self.links[a], self.links[b]
                    adjacent = la.joint == lb.joint or parents[la.joint] == lb.joint or parents[lb.joint] == la.joint
                    if not adjacent and frozenset((la.name, lb.name)) not in off:
                        pairs.append((a, b))
        for k, o in enumerate(self.obstacles):
            first = PLANE_FIRST_JOINT if o.name in plane_names else 1
            pairs += [(a, len(self.links) + k) for a, g in enumerate(self.links) if g.joint >= first]
        self.pairs = pairs
        self.names = [f"{self.geometries[a].name}–{self.geometries[b].name}" for a, b in pairs]
        self._a = np.array([a for a, _ in pairs], dtype=int)
        self._b = np.array([b for _, b in pairs], dtype=int)
        self._plane = np.array([self.geometries[b].normal is not None for _, b in pairs], dtype=bool)
        self._broad_phase(pairs)
        model = arm.model
        self._chains: dict[int, list[tuple[int, str, np.ndarray, int]]] = {0: []}
        for i in range(1, model.njoints):  # the joints that move joint i's link, with their axes
            kind, axis = joint_axis(model.joints[i])
            self._chains[i] = self._chains[model.parents[i]] + [(i, kind, axis, int(model.idx_vs[i]))]
        self._joints = [c[-1] for i, c in self._chains.items() if i > 0]
        self._moves = np.zeros((model.njoints, model.njoints), dtype=bool)  # [link's joint, moving joint]
        for i, chain in self._chains.items():
            self._moves[i, [c[0] for c in chain]] = True
        self._joint = np.array([g.joint for g in self.geometries], dtype=int)
        self._data = arm.model.createData()
        # (key, q, (frames, origins, sphere bounds)) of the last q whose state was computed (`_state`)
        self._state_of: tuple[bytes, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._reach, self._point_reach = self._reaches()
        # the same per geometry (G, n): the largest over its spheres (0 for a fixed one)
        self._geometry_reach = self._geometry_point_reach = None
        if self._reach is not None and self._point_reach is not None:
            self._geometry_reach = np.zeros((len(self.geometries), arm.n))
            self._geometry_point_reach = np.zeros((len(self.geometries), arm.n))
            np.maximum.at(self._geometry_reach, self._sph_owner, self._reach)
            np.maximum.at(self._geometry_point_reach, self._sph_owner, self._point_reach)
        self._kin = BatchKinematics(arm)
        self._request = coal.DistanceRequest()
        self._request.gjk_tolerance = self._request.epa_tolerance = DISTANCE_TOL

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
            self._state_of = (key, q.copy(), (rot, pos, self._bounds(rot[None], pos[None])[0]))
        return self._state_of[2]

    def _reaches(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(S, n) ρ such that a sphere centre moves by at most Σ_i ρ[s, i]·|Δq_i| [m] between any
        two configurations — turning revolute joint i moves it by at most its distance to the
        joint's origin, which the link lengths along the chain bound whatever the joints do; a
        prismatic joint moves it by its own change — and the same for any point within each
        sphere (its radius added to the revolute joints' ρ). (None, None) when a prismatic
        joint's range is unbounded (no such bound).
        """
        model, arm = self.arm.model, self.arm
        rho = np.zeros((len(self._sph_joint), arm.n))
        point = np.zeros_like(rho)
        for s, (j, c) in enumerate(zip(self._sph_joint, self._sph_centre)):
            reach = float(np.linalg.norm(c))  # from the origin of its joint
            for i, kind, _, iv in reversed(self._chains[int(j)]):
                rho[s, iv] = reach if kind == "R" else 1.0
                point[s, iv] = reach + self._sph_radius[s] if kind == "R" else 1.0
                extension = 0.0 if kind == "R" else max(abs(arm.lower[iv]), abs(arm.upper[iv]))
                if not np.isfinite(extension):
                    return None, None
                reach += float(np.linalg.norm(model.jointPlacements[i].translation)) + extension
        return rho, point

    def _advanced_bounds(self, q: np.ndarray, dq: np.ndarray | None = None) -> np.ndarray | None:
        """(pairs,) lower bounds [m] of the pairs' distances at q (n,) without kinematics there:
        the kept configuration's sphere bounds less how far each side's spheres can have moved
        since (`_reaches`, the largest over a geometry's spheres) and, with dq, less how far
        the points of both sides move under dq at first order; None without a kept state or a
        bound.
        """
        if self._state_of is None or self._geometry_reach is None or self._geometry_point_reach is None:
            return None
        _, q_ref, (_, _, lb) = self._state_of
        motion = self._geometry_reach @ np.abs(np.asarray(q, dtype=float) - q_ref)
        if dq is not None:
            motion = motion + self._geometry_point_reach @ np.abs(dq)
        return np.asarray(lb - motion[self._a] - motion[self._b])

    def step_free(self, q: np.ndarray, dq: np.ndarray) -> bool:
        """Whether every pair is certainly farther than the margin at q (n,) and its linearised
        distance d + ∂d/∂q·dq stays so for the step dq [rad]: the kept sphere bounds less how
        much closer the pair can have come and how far its points move under dq at first order
        (|J(p)·dq| ≤ Σ_i (ρ_i + radius)·|dq_i|, `_reaches`) are above the margin. Needs no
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

    def _broad_phase(self, pairs: list[tuple[int, int]]) -> None:
        """The sphere pairs of every pair (a sphere against the plane: its row alone)."""
        sph = [(i, row) for i, g in enumerate(self.geometries) for row in g.spheres]
        self._sph_joint = np.array([self.geometries[i].joint for i, _ in sph], dtype=int)
        self._sph_centre = np.array([row[:3] for _, row in sph]).reshape(-1, 3)
        self._sph_radius = np.array([row[3] for _, row in sph])
        owner = self._sph_owner = np.array([i for i, _ in sph], dtype=int)
        sa: list[int] = []
        sb: list[int] = []
        seg: list[int] = []
        for a, b in pairs:
            seg.append(len(sa))
            ia = np.flatnonzero(owner == a)
            ib = np.flatnonzero(owner == b) if self.geometries[b].normal is None else np.array([-1])
            sa += np.repeat(ia, len(ib)).tolist()
            sb += np.tile(ib, len(ia)).tolist()
        self._sa, self._sb, self._seg = np.array(sa, dtype=int), np.array(sb, dtype=int), np.array(seg, dtype=int)
        plane_of = np.array([b for a, b in pairs], dtype=int)[np.searchsorted(self._seg, np.arange(len(sa)),
                                                                             side="right") - 1]
        self._sph_plane = self._sb < 0
        self._sph_normal = np.array([self.geometries[b].normal if self.geometries[b].normal is not None
                                     else np.zeros(3) for b in plane_of]).reshape(-1, 3)
        self._sph_offset = np.array([self.geometries[b].offset for b in plane_of])
        # `_bounds`' operands as matrices over the sphere centres (S,3): the differences of the
        # sphere pairs (+1, −1 rows) with their radius sums, and the plane rows' normals (over the
        # S·3 coordinates) with offset + radius
        far, plane = ~self._sph_plane, self._sph_plane
        sa_far, sb_far, sa_plane = self._sa[far], self._sb[far], self._sa[plane]
        n_sph = len(self._sph_radius)
        pick = np.zeros((len(sa_far), n_sph))
        pick[np.arange(len(sa_far)), sa_far] = 1.0
        pick[np.arange(len(sa_far)), sb_far] -= 1.0
        along = np.zeros((len(sa_plane), n_sph, 3))
        along[np.arange(len(sa_plane)), sa_plane] = self._sph_normal[plane]
        self._sphere_pairs = (pick, self._sph_radius[sa_far] + self._sph_radius[sb_far])
        self._plane_pairs = (along.reshape(len(sa_plane), 3 * n_sph).T, self._sph_offset[plane] + self._sph_radius[sa_plane])

    def _bounds(self, rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Sphere lower bounds (M, pairs) [m] of the pairs' distances for joint frames
        (M,J,3,3), (M,J,3) (joint 0: the world, the identity).
        """
        if not self.pairs:
            return np.zeros((len(rot), 0))
        j = self._sph_joint
        centres = (rot[:, j] @ self._sph_centre[:, :, None])[..., 0] + pos[:, j]  # (M, S, 3)
        (pick, radii), (along, offset) = self._sphere_pairs, self._plane_pairs
        gaps = np.empty((len(rot), len(self._sa)))
        diff = pick @ centres  # (M, F, 3)
        gaps[:, ~self._sph_plane] = np.sqrt(np.einsum("msk,msk->ms", diff, diff)) - radii
        gaps[:, self._sph_plane] = centres.reshape(len(rot), -1) @ along - offset
        return np.minimum.reduceat(gaps, self._seg, axis=1)

    def _transform(self, rot: np.ndarray, pos: np.ndarray, i: int) -> coal.Transform3s:
        g = self.geometries[i]
        if g.joint == 0:
            return coal.Transform3s(g.rotation, g.translation)
        r = rot[g.joint]
        return coal.Transform3s(r @ g.rotation, r @ g.translation + pos[g.joint])

    def _distance(self, rot: np.ndarray, pos: np.ndarray, k: int) -> Distance:
        """Pair k's signed distance for joint frames (J,3,3), (J,3)."""
        a, b = self.pairs[k]
        r = coal.DistanceResult()
        coal.distance(self.geometries[a].shape, self._transform(rot, pos, a), self.geometries[b].shape,
                      self._transform(rot, pos, b), self._request, r)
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
        p1, p2, normal = np.empty((len(rows), 3)), np.empty((len(rows), 3)), np.empty((len(rows), 3))
        ra, ta = self._placed_rows(rot, pos, at, self._a[pair])
        rb, tb = self._placed_rows(rot, pos, at, self._b[pair])
        for r, k in enumerate(pair):
            a, b = self.pairs[int(k)]
            res = coal.DistanceResult()
            d = coal.distance(self.geometries[a].shape, coal.Transform3s(ra[r], ta[r]), self.geometries[b].shape,
                              coal.Transform3s(rb[r], tb[r]), self._request, res)
            values[r] = d - self.margin
            p1[r], p2[r], normal[r] = res.getNearestPoint1(), res.getNearestPoint2(), res.normal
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
        """
        dist, pair = np.full(len(qs), np.inf), np.full(len(qs), -1)
        if not self.pairs or not len(qs):
            return dist, pair
        rot, pos = self._kin.joint_placements(qs)
        values = self._bounds(rot, pos)  # a lower bound of each (configuration, pair), made exact below
        flat = values.ravel().copy()
        least = np.full(len(qs), np.inf)  # each configuration's least exact distance so far
        for e in np.argsort(flat):  # entries in order of their bound: those that could be a least
            if flat[e] >= exact_below and flat[e] >= least.min():
                break
            i, k = divmod(int(e), len(self.pairs))
            if flat[e] >= least[i]:
                continue  # configuration i's least is exact already
            values[i, k] = self._distance(rot[i], pos[i], k).distance
            least[i] = min(least[i], values[i, k])
        return values.min(axis=1), values.argmin(axis=1)

    def clear(self, qs: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Which configurations of qs (M,n) keep every pair at least margin − tol apart
        (M,) bool: the bounding spheres batched, the mounting plane against the hulls'
        vertices, coal only for the other pairs whose spheres come that close.
        """
        m = len(qs)
        ok = np.ones(m, dtype=bool)
        if not self.pairs or not m:
            return ok
        rot, pos = self._kin.joint_placements(qs)
        limit = self.margin - tol
        bounds = self._bounds(rot, pos)
        for k, (a, b) in enumerate(self.pairs):
            ga, gb = self.geometries[a], self.geometries[b]
            lb = bounds[:, k]
            close = np.flatnonzero(ok & (lb < limit))
            if not close.size:
                continue
            if gb.normal is not None and ga.points is not None:  # a hull's distance to a plane: its lowest vertex
                up = rot[close, ga.joint].transpose(0, 2, 1) @ gb.normal  # the normal in the link's axes (M,3)
                low = (ga.points @ up.T).min(axis=0) + pos[close, ga.joint] @ gb.normal - gb.offset
                ok[close] = low >= limit
                continue
            ok[close] = self._pair_distances(rot[close], pos[close], a, b) >= limit
        return ok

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
        local_r = np.array([self.geometries[g].rotation for g in geometry])
        local_t = np.array([self.geometries[g].translation for g in geometry])
        return r @ local_r, (r @ local_t[:, :, None])[:, :, 0] + pos[at, j]

    def _placed(self, rot: np.ndarray, pos: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Geometry i's rotations (M,3,3) and positions (M,3) in the world."""
        g = self.geometries[i]
        if g.joint == 0:
            return np.broadcast_to(g.rotation, (len(rot), 3, 3)), np.broadcast_to(g.translation, (len(rot), 3))
        r = rot[:, g.joint]
        return r @ g.rotation, r @ g.translation + pos[:, g.joint]


__all__ = ["MOUNTING_PLANE", "Clearance", "Distance", "Obstacle", "disabled_pairs"]
