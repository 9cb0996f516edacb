"""DIR/recording.rrd (issue 3): written from the result arrays, readable by Rerun, and
holding per waypoint the same robot poses, ellipsoids and axis errors as result.npz."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import write_task

RERUN_EXE = Path(sys.executable).with_name("rerun")


def small_task(folder: Path, samples: int = 20) -> Path:
    return write_task(folder, "bolt_pulling", "bolt_small", **{"trajectory.samples": samples, "output": None})


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    import rerun as rr

    from gcss_cli.cli import app

    rr.set_strict_mode(True)
    tmp = tmp_path_factory.mktemp("rec")
    out = tmp / "out"
    res = CliRunner().invoke(app, ["optimize", str(small_task(tmp)), "-o", str(out), "-q", "--no-plots"],
                             prog_name="gcss")
    assert res.exit_code in (0, 1), res.output + str(res.exception)
    assert (out / "recording.rrd").is_file()
    return out


@pytest.fixture(scope="module")
def arrays(run_dir) -> dict:
    with np.load(run_dir / "result.npz") as d:
        return {k: d[k] for k in d.files}


@pytest.fixture(scope="module")
def chunks(run_dir):
    from rerun.chunk import RrdReader

    return RrdReader(run_dir / "recording.rrd").stream().to_chunks()


def by_entity(chunks) -> dict[str, dict[str, list]]:
    """entity → {'static': [record batches], 'temporal': [record batches]}."""
    out: dict = defaultdict(lambda: {"static": [], "temporal": []})
    for c in chunks:
        out[str(c.entity_path)]["static" if c.is_static else "temporal"].append(c.to_record_batch())
    return out


def column(entities, entity: str, component: str) -> np.ndarray:
    """Temporal values of `component` on `entity`, ordered by waypoint, one instance per row."""
    rows = []
    for b in entities[entity]["temporal"]:
        if component not in b.schema.names:
            continue
        wp = b.column("waypoint").to_pylist()
        vals = b.column(component).to_pylist()
        rows += [(w, v[0]) for w, v in zip(wp, vals, strict=True)]
    assert rows, f"{entity} has no temporal {component}"
    rows.sort(key=lambda r: r[0])
    assert [r[0] for r in rows] == list(range(len(rows)))
    return np.array([r[1] for r in rows], dtype=object if isinstance(rows[0][1], str) else float)


def test_rerun_verifies_the_file(run_dir):
    assert RERUN_EXE.is_file()
    res = subprocess.run([str(RERUN_EXE), "rrd", "verify", str(run_dir / "recording.rrd")], capture_output=True,
                         text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr[-2000:]


def test_blueprint_and_timelines(run_dir, chunks, arrays):
    from rerun.chunk import RrdReader

    assert RrdReader(run_dir / "recording.rrd").blueprints, "no default blueprint in the recording"
    ents = by_entity(chunks)
    b = ents["/series/axis_error/optimized"]["temporal"][0]
    assert {"waypoint", "time"} <= set(b.schema.names)
    t = np.array(b.column("time").cast("int64").to_pylist()) * 1e-9
    np.testing.assert_allclose(np.sort(t), arrays["t"], atol=1e-6)


def test_axis_error_series_equal_result_npz(chunks, arrays):
    ents = by_entity(chunks)
    for entity, key in [("/series/axis_error/optimized", "axis_error_deg"),
                        ("/series/axis_error/baseline", "baseline_axis_error_deg"),
                        ("/series/beta/optimized", "beta"), ("/series/lambda/max/optimized", "lambda_max"),
                        ("/series/lambda/min/baseline", "baseline_lambda_min")]:
        np.testing.assert_allclose(column(ents, entity, "Scalars:scalars"), arrays[key], rtol=1e-9, atol=1e-12)
    for k, name in enumerate(arrays["joint_names"]):
        np.testing.assert_allclose(column(ents, f"/series/joints/optimized/{name}", "Scalars:scalars"),
                                   arrays["q"][:, k], atol=1e-12)


def test_ellipsoids_equal_result_npz(chunks, arrays):
    from scipy.spatial.transform import Rotation

    from gcss_cli.recording import ELLIPSE_MAJOR_M, ELLIPSE_MIN_M

    ents = by_entity(chunks)
    for prefix, centers, axes_key, lam_key in [
        ("optimized", arrays["ee_position"], "ellipse_axes", "ellipse_stiffness"),
        ("baseline", arrays["position"], "baseline_ellipse_axes", "baseline_ellipse_stiffness"),
    ]:
        e = f"/{prefix}/stiffness/ellipse"
        np.testing.assert_allclose(column(ents, e, "Ellipsoids3D:centers"), centers, atol=1e-6)
        half = column(ents, e, "Ellipsoids3D:half_sizes")
        lam = arrays[lam_key]
        np.testing.assert_allclose(half[:, 0], ELLIPSE_MAJOR_M, rtol=1e-6)
        expected = np.maximum(ELLIPSE_MAJOR_M * lam[:, 1] / lam[:, 0], ELLIPSE_MIN_M)
        np.testing.assert_allclose(half[:, 1], expected, rtol=1e-5)
        np.testing.assert_allclose(half[:, 2], ELLIPSE_MIN_M, rtol=1e-6)  # 2-D space: a flat ellipsoid
        rot = Rotation.from_quat(column(ents, e, "Ellipsoids3D:quaternions")).as_matrix()
        for k in range(arrays[axes_key].shape[2]):  # local axis k maps to ± the k-th ellipse axis
            dots = np.abs(np.einsum("ni,ni->n", rot[:, :, k], arrays[axes_key][:, :, k]))
            np.testing.assert_allclose(dots, 1.0, atol=1e-5)
        assert f"/{prefix}/stiffness/major_axis" in ents
    assert "/world/desired" in ents and "/world/path" in ents and "/world/target" in ents


def _quat_mat(q):
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q).as_matrix()


def test_robot_transforms_follow_the_joints(chunks, arrays, run_dir):
    """Per waypoint and joint, the logged transform is the URDF joint at q; chaining the static
    and animated transforms from the root to the end effector lands on ee_position."""
    from rerun.urdf import UrdfTree

    ents = by_entity(chunks)
    urdf = str(arrays["urdf"])
    tree = UrdfTree.from_file_path(urdf)
    names = [str(j) for j in arrays["joint_names"]]
    ee = str(arrays["end_effector"])
    for prefix, key in (("optimized", "q"), ("baseline", "baseline_q")):
        q = arrays[key]
        # static joint transforms (all joints at 0) keyed by child frame
        static = {}
        for b in ents[f"/{prefix}/tf_static"]["static"]:
            for c, p, qu, tr in zip(*(b.column(f"Transform3D:{k}").to_pylist()
                                      for k in ("child_frame", "parent_frame", "quaternion", "translation")),
                                    strict=True):
                static[c[0]] = (p[0], np.array(qu[0]), np.array(tr[0]))
        world = ents[f"/{prefix}/tf_world"]["static"][0]
        assert world.column("Transform3D:parent_frame").to_pylist()[0] == ["tf#/"]
        animated = {}
        for j, name in enumerate(names):
            ent = f"/{prefix}/joint_transforms/{name}"
            quat = column(ents, ent, "Transform3D:quaternion")
            trans = column(ents, ent, "Transform3D:translation")
            joint = tree.get_joint_by_name(name)
            for i in (0, len(q) // 2, len(q) - 1):
                ref = joint.compute_transform(float(q[i, j]), clamp=False)
                rq = np.array(ref.quaternion.as_arrow_array().to_pylist()[0])
                rt = np.array(ref.translation.as_arrow_array().to_pylist()[0])
                assert min(np.abs(rq - quat[i]).max(), np.abs(rq + quat[i]).max()) < 1e-6
                np.testing.assert_allclose(trans[i], rt, atol=1e-7)
            animated[f"{prefix}/{joint.child_link}"] = (f"{prefix}/{joint.parent_link}", quat, trans)
        root = f"{prefix}/{tree.root_link().name}"
        for i in range(len(q)):
            frame, pose_r, pose_t = f"{prefix}/{ee}", np.eye(3), np.zeros(3)
            while frame != root:
                if frame in animated:
                    parent, qu, tr = animated[frame]
                    qu, tr = qu[i], tr[i]
                else:
                    parent, qu, tr = static[frame]
                r = _quat_mat(qu)
                pose_t = r @ pose_t + tr
                pose_r = r @ pose_r
                frame = parent
            target = arrays["ee_position"][i] if prefix == "optimized" else arrays["position"][i]
            np.testing.assert_allclose(pose_t, target, atol=2e-5)


def synthetic(arrays: dict, n: int) -> dict:
    """The small run's arrays stretched to n waypoints (per-waypoint arrays repeated)."""
    n0 = len(arrays["q"])
    out = {}
    for k, v in arrays.items():
        out[k] = np.resize(v, (n, *v.shape[1:])) if v.ndim >= 1 and v.shape[0] == n0 and k != "joint_names" else v
    out["t"] = np.linspace(0.0, 20.0, n)
    return out


def test_1000_waypoints_log_in_bulk(arrays, tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    from gcss_cli.recording import write_recording

    rr.set_strict_mode(True)
    n = 1000
    path = write_recording(synthetic(arrays, n), tmp_path / "big.rrd")
    cs = RrdReader(path).stream().to_chunks()
    temporal = [c for c in cs if not c.is_static]
    per_entity = defaultdict(int)
    for c in temporal:
        per_entity[str(c.entity_path)] += 1
    assert max(per_entity.values()) <= 4, per_entity  # columns, not one chunk per waypoint
    assert len(temporal) < 0.1 * n
    ents = by_entity(cs)
    assert len(column(ents, "/optimized/stiffness/ellipse", "Ellipsoids3D:half_sizes")) == n
    assert len(column(ents, "/series/axis_error/optimized", "Scalars:scalars")) == n


def test_view_without_display_prints_how_to_open(run_dir, monkeypatch):
    from gcss_cli.cli import app

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    res = CliRunner().invoke(app, ["view", str(run_dir)], prog_name="gcss")
    assert res.exit_code == 0, res.output
    assert f"rerun {run_dir / 'recording.rrd'}" in " ".join(res.output.split())


def test_view_missing_recording_exits_2(tmp_path):
    from gcss_cli.cli import app

    res = CliRunner().invoke(app, ["view", str(tmp_path)], prog_name="gcss")
    assert res.exit_code == 2
    assert "recording.rrd" in res.stderr
