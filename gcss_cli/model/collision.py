"""The collision geometry of a scene: the arm's links as convex shapes on its joints, the
obstacles fixed in the world, each held in a few bounding spheres, and the pairs checked.

The arm's collision geometry is its URDF's (Pinocchio's `GeometryModel`), each mesh taken
as its convex hull, so coal's GJK/EPA returns a signed distance (negative inside) and the
hull is never smaller than the mesh; the obstacles are coal shapes fixed in the world; the
mounting plane is a half-space. The pairs checked (`checked_pairs`):

- every obstacle with every geometry that moves;
- the mounting plane with the geometries moved by the second joint on (the base and the
  first link stand on it whatever the joints do);
- the arm's own geometries on different joints, less the pairs its SRDF disables.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from gcss_cli.model.meshes import default_package_dirs
from gcss_cli.model.robots import Arm

MOUNTING_PLANE = "mounting plane"
# Joints below this index do not move a geometry relative to the mounting plane (0: the
# base; 1: the first joint turns the first link about the base's own axis).
PLANE_FIRST_JOINT = 2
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
    """A convex collision shape on a joint (0: fixed in the world).

    Attributes:
        name: its link's name (an obstacle's name), as reports name a pair.
        joint: the joint of `arm.model` it rides on; 0: fixed in the world.
        rotation: (3, 3) its placement's rotation in its joint's frame.
        translation: (3,) its placement's translation in its joint's frame [m].
        shape: the convex coal shape (a mesh's hull).
        spheres: (S, 4) spheres that together hold it: centre in its joint's frame, radius [m].
        points: (V, 3) a hull's vertices [m] (a link's in its joint's frame); None for a primitive.
        normal: a plane's unit normal (world), pointing to the arm's side; None for a solid.
        offset: a plane's n·x = offset [m].
    """

    name: str
    joint: int
    rotation: np.ndarray  # (3,3) in its joint's frame
    translation: np.ndarray  # (3,) [m]
    shape: coal.CollisionGeometry
    spheres: np.ndarray  # (S,4) spheres that together hold the shape: centre in its joint's frame, radius [m]
    points: np.ndarray | None = None  # hull vertices in its joint's frame (M,3) [m], when a mesh
    normal: np.ndarray | None = None  # the plane's unit normal (world)
    offset: float = 0.0  # the plane: n·x = offset [m]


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
    """The coal shape of a box, cylinder, sphere or mesh obstacle, in its own frame."""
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


def obstacle_geometry(o: Obstacle) -> Geometry:
    """An obstacle as a convex `Geometry` fixed in the world (joint 0): a plane as coal's
    half-space on the side away from the arm, a mesh as its convex hull, a primitive as it is.
    """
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


def arm_geometries(arm: Arm, package_dirs: Sequence[Path | str]) -> list[Geometry]:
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
    """The arm's collision shapes read from its URDF (`arm_geometries`, uncached); meshes
    without vertices left out.
    """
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


def checked_pairs(arm: Arm, links: list[Geometry], obstacles: list[Geometry], srdf: Path | None,
                  plane_names: tuple[str, ...]) -> list[tuple[int, int]]:
    """The pairs of geometries whose distance is checked (the module's docstring).

    Args:
        arm: the arm (its joints' parents: adjacent links are not paired).
        links: the arm's geometries (indices 0 … L−1 of the pairs).
        obstacles: the scene's geometries (indices L … L+K−1).
        srdf: an SRDF whose `disable_collisions` pairs are left out; None: no self-collision pairs.
        plane_names: obstacles that are mounting surfaces (paired from PLANE_FIRST_JOINT on).

    Returns:
        (a, b) index pairs into links + obstacles, a < b: the self-collision pairs first.
    """
    pairs: list[tuple[int, int]] = []
    off = set() if srdf is None else disabled_pairs(srdf)
    parents = list(arm.model.parents)
    if srdf is not None:
        for a in range(len(links)):
            for b in range(a + 1, len(links)):
                la, lb = links[a], links[b]
                adjacent = la.joint == lb.joint or parents[la.joint] == lb.joint or parents[lb.joint] == la.joint
                if not adjacent and frozenset((la.name, lb.name)) not in off:
                    pairs.append((a, b))
    for k, o in enumerate(obstacles):
        first = PLANE_FIRST_JOINT if o.name in plane_names else 1
        pairs += [(a, len(links) + k) for a, g in enumerate(links) if g.joint >= first]
    return pairs
