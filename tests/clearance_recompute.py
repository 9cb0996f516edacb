"""An independent recomputation of a trajectory's clearance, for the tests: Pinocchio's
GeometryModel of the URDF's collision meshes as they are (coal's mesh distances, no
hulls, no broad phase), the SRDF's pairs, and the plane's distance from the mesh vertices."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from gcss_cli.model.meshes import default_package_dirs
from gcss_cli.model.robots import Arm


def mesh_clearance(arm: Arm, q: np.ndarray, srdf, plane_first_joint: int = 2,
                   within: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """(least distance to the plane z = 0 of the meshes on joints ≥ plane_first_joint,
    least distance between the SRDF's pairs on joints neither equal nor adjacent, where
    below `within`; +inf where no pair comes that close) at each configuration of q (M,n) [m]."""
    full = pin.buildModelFromUrdf(str(arm.urdf_path))
    geom = pin.buildGeomFromUrdf(full, str(arm.urdf_path), pin.COLLISION,
                                 package_dirs=[str(d) for d in default_package_dirs()])
    model = full
    if arm.locked_joints:
        ref = arm.reference if arm.reference is not None else pin.neutral(full)
        model, geom = pin.buildReducedModel(full, geom, [full.getJointId(j) for j in arm.locked_joints], ref)
    geom.addAllCollisionPairs()
    if srdf is not None:
        pin.removeCollisionPairs(model, geom, str(srdf))
    objs = geom.geometryObjects
    parents = list(model.parents)
    keep = []
    for k, cp in enumerate(geom.collisionPairs):
        a, b = objs[cp.first].parentJoint, objs[cp.second].parentJoint
        if a != b and parents[a] != b and parents[b] != a:
            keep.append(k)
    data, gdata = model.createData(), geom.createData()
    # a sphere around each mesh (centre of its vertices): pairs whose spheres are farther
    # apart than `within` need no mesh distance
    verts = [np.asarray(o.geometry.vertices()) if hasattr(o.geometry, "vertices") else np.zeros((1, 3)) for o in objs]
    centres = [v.mean(axis=0) for v in verts]
    radii = [np.linalg.norm(v - c, axis=1).max() + (0.1 if not hasattr(o.geometry, "vertices") else 0.0)
             for v, c, o in zip(verts, centres, objs)]
    plane = np.full(len(q), np.inf)
    pairs = np.full(len(q), np.inf)
    for i, qi in enumerate(q):
        pin.forwardKinematics(model, data, arm.to_pin(qi))
        pin.updateGeometryPlacements(model, data, geom, gdata)
        for g, o in enumerate(objs):
            if o.parentJoint >= plane_first_joint and hasattr(o.geometry, "vertices"):
                m = gdata.oMg[g]
                v = np.asarray(o.geometry.vertices()) @ np.asarray(m.rotation).T + np.asarray(m.translation)
                plane[i] = min(plane[i], v[:, 2].min())
        for k in keep if srdf is not None else []:
            cp = geom.collisionPairs[k]
            ca, cb = (np.asarray(gdata.oMg[j].rotation) @ centres[j] + np.asarray(gdata.oMg[j].translation)
                      for j in (cp.first, cp.second))
            if np.linalg.norm(ca - cb) - radii[cp.first] - radii[cp.second] > within:
                continue
            ta, tb = (coal.Transform3s(np.asarray(gdata.oMg[j].rotation), np.asarray(gdata.oMg[j].translation))
                      for j in (cp.first, cp.second))
            d = coal.distance(objs[cp.first].geometry, ta, objs[cp.second].geometry, tb, coal.DistanceRequest(),
                              coal.DistanceResult())
            pairs[i] = min(pairs[i], d)
    return plane, pairs
