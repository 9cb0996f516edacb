"""DIR/recording.rrd (issues 3, 18): written from the result arrays, readable by Rerun,
holding per waypoint the same robot poses, ellipsoids and axis errors as result.npz, with
the meshes stored once, the camera on the path, the task's name and log-scaled errors."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from tests.conftest import write_task

RERUN_EXE = Path(sys.executable).with_name("rerun")


def small_task(folder: Path, samples: int = 20) -> Path:
    return write_task(folder, "bolt_pulling", "bolt_small",
                      **{"trajectory.samples": samples, "output": None, "solver.strategy": "greedy"})


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    import rerun as rr

    from gcss_cli.cli.app import app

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

    from gcss_cli.output.recording import FLAT_M, MIN_RATIO

    ents = by_entity(chunks)
    major = 0.25 * np.linalg.norm(np.ptp(arrays["position"], axis=0))  # the documented scale, inside its clip
    assert 0.07 < major < 0.12
    for prefix, centers, axes_key, lam_key in [
        ("optimized", arrays["ee_position"], "ellipse_axes", "ellipse_stiffness"),
        ("baseline", arrays["position"], "baseline_ellipse_axes", "baseline_ellipse_stiffness"),
    ]:
        e = f"/{prefix}/stiffness/ellipse"
        np.testing.assert_allclose(column(ents, e, "Ellipsoids3D:centers"), centers, atol=1e-6)
        half = column(ents, e, "Ellipsoids3D:half_sizes")
        lam = arrays[lam_key]
        np.testing.assert_allclose(half[:, 0], major, rtol=1e-6)
        expected = major * np.maximum(lam[:, 1] / lam[:, 0], MIN_RATIO)
        np.testing.assert_allclose(half[:, 1], expected, rtol=1e-5)
        np.testing.assert_allclose(half[:, 2], FLAT_M, rtol=1e-6)  # 2-D space: a flat ellipsoid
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
    and animated transforms from the root to the end effector lands on ee_position (the
    optimised robot; the baseline is a ghost, checked below)."""
    from rerun.urdf import UrdfTree

    ents = by_entity(chunks)
    urdf = str(arrays["urdf"])
    tree = UrdfTree.from_file_path(urdf)
    names = [str(j) for j in arrays["joint_names"]]
    ee = str(arrays["end_effector"])
    for prefix, key in (("optimized", "q"),):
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

    from gcss_cli.output.recording import write_recording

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


def test_view_without_display_prints_a_command_that_exists(run_dir, monkeypatch):
    from gcss_cli.cli.app import app

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    res = CliRunner().invoke(app, ["view", str(run_dir)], prog_name="gcss")
    assert res.exit_code == 0, res.output
    rrd = str(run_dir / "recording.rrd")
    line = next(ln.strip() for ln in res.output.splitlines() if ln.strip().endswith(rrd))
    exe = line[: -len(rrd)].split()[0]
    assert Path(exe).is_file(), line  # the venv's viewer, not a bare `rerun` that PATH may lack


def test_meshes_are_logged_once(chunks, arrays):
    """Every visual mesh of the URDF once (the baseline is a ghost of capsules, no collision
    meshes), and the ghost's last capsule ends on the baseline's end effector."""
    import xml.etree.ElementTree as ET

    from scipy.spatial.transform import Rotation

    from gcss_cli.model.meshes import find_meshes

    blobs = defaultdict(list)  # sha256 → entities
    for c in chunks:
        b = c.to_record_batch()
        if "Asset3D:blob" in b.schema.names:
            for row in b.column("Asset3D:blob").to_pylist():
                blobs[hashlib.sha256(bytes(row[0])).hexdigest()].append(str(c.entity_path))
    urdf = Path(str(arrays["urdf"]))
    visuals = [m.get("filename") for m in ET.parse(urdf).getroot().iterfind(".//link/visual/geometry/mesh")]
    lookup = find_meshes(urdf)
    assert lookup.found == len(set(visuals)) == 10 and not lookup.missing  # the Panda's visual mesh files
    assert len(blobs) == lookup.found
    entities = [e for paths in blobs.values() for e in paths]
    # one blob per <visual> of one robot (both fingers use finger.dae), none for the baseline
    assert len(entities) == len(visuals) == len(set(entities)), blobs
    assert all(e.startswith("/optimized/") and "collision" not in e for e in entities), entities
    ents = by_entity(chunks)
    n = len(arrays["q"])
    for name in ("translations", "quaternions", "lengths"):
        assert sum(len(b) for b in ents["/baseline/ghost"]["temporal"] if f"Capsules3D:{name}" in b.schema.names) == n
    rows = []
    for b in ents["/baseline/ghost"]["temporal"]:
        cols = [b.column(f"Capsules3D:{k}").to_pylist() for k in ("translations", "quaternions", "lengths")]
        rows += [(w, *r) for w, *r in zip(b.column("waypoint").to_pylist(), *cols, strict=True)]
    rows.sort(key=lambda r: r[0])
    for w, trans, quats, lengths in rows:
        end = np.array(trans[-1]) + Rotation.from_quat(quats[-1]).apply([0.0, 0.0, lengths[-1]])
        np.testing.assert_allclose(end, arrays["position"][w], atol=1e-4)  # the baseline holds the path


def _blueprint_columns(rrd: Path, component: str) -> list:
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    out = []
    for c in reader.stream(store=reader.blueprints()[0]).to_chunks():
        b = c.to_record_batch()
        if component in b.schema.names:
            out += [v[0] for v in b.column(component).to_pylist()]
    return out


def test_camera_looks_at_the_path(run_dir, arrays):
    """Both 3-D views' eye controls: the look target within the path's bounding box (grown by
    1 cm) and the eye at most 3 m from it, so the ellipse on the robot fills the view."""
    targets = np.array(_blueprint_columns(run_dir / "recording.rrd", "EyeControls3D:look_target"), dtype=float)
    eyes = np.array(_blueprint_columns(run_dir / "recording.rrd", "EyeControls3D:position"), dtype=float)
    assert len(targets) == 2 and len(eyes) == 2
    p = arrays["position"]
    assert np.all(targets >= p.min(axis=0) - 0.01) and np.all(targets <= p.max(axis=0) + 0.01), targets
    d = np.linalg.norm(eyes - targets, axis=1)
    assert np.all((0.5 < d) & (d < 3.0)), d
    # from below the xy plane of the task, where the hand does not hide the ellipse
    assert np.all(eyes[:, 2] < targets[:, 2])


def test_series_ranges_leave_room_for_the_legend(run_dir, arrays):
    """The log-error plot's y range covers every log₁₀ error with headroom above the data."""
    ranges = _blueprint_columns(run_dir / "recording.rrd", "ScalarAxis:range")
    logs = np.log10(np.maximum(np.concatenate([arrays["axis_error_deg"], arrays["baseline_axis_error_deg"]]), 1e-6))
    lo, hi = logs.min(), logs.max()
    covering = [r for r in ranges if r[0] <= lo and r[1] >= hi + 0.3 * (hi - lo)]
    assert covering, ranges


def recording_name(rrd: Path) -> str:
    from rerun.chunk import RrdReader

    for c in RrdReader(rrd).stream().to_chunks():
        b = c.to_record_batch()
        if str(c.entity_path) == "/__properties" and "RecordingInfo:name" in b.schema.names:
            return b.column("RecordingInfo:name").to_pylist()[0][0]
    raise AssertionError("no recording name")


def test_recording_is_named_after_the_task(run_dir, tmp_path):
    """The task's `name`, else its file stem: two open recordings can be told apart."""
    assert recording_name(run_dir / "recording.rrd") == "bolt-pulling"
    from gcss_cli.cli.app import app

    task = write_task(tmp_path, "bolt_pulling", "my_bolt_run",
                      **{"trajectory.samples": 4, "output": None, "solver.strategy": "greedy"})
    data = yaml.safe_load(task.read_text())
    del data["name"]
    task.write_text(yaml.safe_dump(data, sort_keys=False))
    res = CliRunner().invoke(app, ["optimize", str(task), "-o", str(tmp_path / "out"), "-q", "--no-plots"],
                             prog_name="gcss")
    assert res.exit_code in (0, 1), res.output + str(res.exception)
    assert recording_name(tmp_path / "out" / "recording.rrd") == "my_bolt_run"


def test_axis_error_is_logged_on_a_log_scale(chunks, arrays):
    from gcss_cli.output.recording import LOG_FLOOR_DEG

    ents = by_entity(chunks)
    for name, key in (("optimized", "axis_error_deg"), ("baseline", "baseline_axis_error_deg")):
        logged = column(ents, f"/series/axis_error_log10/{name}", "Scalars:scalars")
        np.testing.assert_allclose(10 ** logged, np.maximum(arrays[key], LOG_FLOOR_DEG), rtol=1e-9)
    threshold = column(ents, "/series/axis_error_log10/threshold", "Scalars:scalars")
    np.testing.assert_allclose(10 ** threshold, float(arrays["max_axis_error_deg"]), rtol=1e-9)
    assert arrays["baseline_axis_error_deg"].max() > 1.0 and arrays["axis_error_deg"].max() < 1e-3  # decades apart


def test_panels_state_the_numbers(chunks, arrays):
    """The legend names the colours and both runs' max error; the waypoint panel per waypoint."""
    ents = by_entity(chunks)
    legend = ents["/info/legend"]["static"][0].column("TextDocument:text").to_pylist()[0][0]
    assert "green" in legend and "threshold 0.1°" in legend
    assert f"{arrays['baseline_axis_error_deg'].max():.3g}°" in legend
    texts = column(ents, "/info/waypoint", "TextDocument:text")
    assert len(texts) == len(arrays["q"])
    k = len(texts) // 2
    assert f"waypoint {k} / {len(texts) - 1}" in texts[k]
    assert f"{arrays['baseline_axis_error_deg'][k]:.3g}" in texts[k]


def test_view_missing_recording_exits_2(tmp_path):
    from gcss_cli.cli.app import app

    res = CliRunner().invoke(app, ["view", str(tmp_path)], prog_name="gcss")
    assert res.exit_code == 2
    assert "recording.rrd" in res.stderr


@pytest.fixture(scope="module")
def own_package(tmp_path_factory) -> Path:
    """A user's workspace: ws/my_pkg/{urdf/panda.urdf, meshes} with `package://my_pkg/…` meshes,
    and a copy of the URDF in elsewhere/, away from its package."""
    import sysconfig

    share = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share"
    src = share / "example-robot-data" / "robots" / "panda_description"
    root = tmp_path_factory.mktemp("meshes")
    (root / "ws" / "my_pkg" / "urdf").mkdir(parents=True)
    (root / "elsewhere").mkdir()
    text = (src / "urdf" / "panda.urdf").read_text().replace(
        "package://example-robot-data/robots/panda_description/", "package://my_pkg/")
    for folder in (root / "ws" / "my_pkg" / "urdf", root / "elsewhere"):
        (folder / "panda.urdf").write_text(text)
    (root / "ws" / "my_pkg" / "meshes").symlink_to(src / "meshes")
    return root


def test_package_meshes_are_found_from_the_urdf_dirs_or_ros_package_path(own_package, monkeypatch):
    from gcss_cli.model.meshes import find_meshes

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    inside = find_meshes(own_package / "ws" / "my_pkg" / "urdf" / "panda.urdf")
    assert inside.found == 10 and inside.missing == [] and inside.package_path == [str(own_package / "ws")]
    away = own_package / "elsewhere" / "panda.urdf"
    lost = find_meshes(away)
    assert lost.found == 0 and len(lost.missing) == 10 and lost.missing[0].startswith("package://my_pkg/")
    assert find_meshes(away, [own_package / "ws"]).missing == []
    assert find_meshes(away, [own_package / "ws" / "my_pkg"]).missing == []  # the package folder itself
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(own_package / "ws"))
    assert find_meshes(away).missing == []


def own_robot_task(folder: Path, urdf: str, **robot) -> Path:
    task = write_task(folder, "bolt_pulling", "own_robot",
                      **{"trajectory.samples": 4, "output": None, "solver.strategy": "greedy"})
    data = yaml.safe_load(task.read_text())
    data["robot"] = {"urdf": urdf, "end_effector": "panda_hand_tcp", "q0": data["robot"]["q0"],
                     "locked_joints": ["panda_finger_joint1", "panda_finger_joint2"], **robot}
    task.write_text(yaml.safe_dump(data, sort_keys=False))
    return task


def asset_count(rrd: Path) -> int:
    from rerun.chunk import RrdReader

    return sum(1 for c in RrdReader(rrd).stream().to_chunks() if "Asset3D:blob" in c.to_record_batch().schema.names)


def test_missing_meshes_warn_and_are_reported_and_q_silences_rerun(own_package, tmp_path):
    """A URDF away from its package: our warning (also with -q) names the meshes and the
    way out, report.json lists them, Rerun's own warnings are not printed with -q."""
    import json
    import os

    task = own_robot_task(own_package, "elsewhere/panda.urdf")
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_PACKAGE_PATH", "RUST_LOG")}
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "gcss_cli.cli.app", "optimize", str(task), "-o", str(out), "-q",
                          "--no-plots"], check=False, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode in (0, 1), res.stderr
    err = " ".join(res.stderr.split())
    assert "10 of the robot's 10 visual meshes were not found" in err and "robot.package_dirs" in err, err
    assert "package://my_pkg/meshes/visual/link0.dae" in err
    assert "WARN" not in res.stderr and "Could not resolve" not in res.stderr, res.stderr
    report = json.loads((out / "report.json").read_text())
    assert len(report["recording"]["meshes_missing"]) == 10 and report["recording"]["meshes_found"] == 0
    assert asset_count(out / "recording.rrd") == 0


def test_package_dirs_resolve_the_meshes(own_package, tmp_path):
    import json

    from gcss_cli.cli.app import app

    task = own_robot_task(own_package, "elsewhere/panda.urdf", package_dirs=["ws"])  # relative to the task file
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["optimize", str(task), "-o", str(out), "-q", "--no-plots"], prog_name="gcss")
    assert res.exit_code in (0, 1), res.output + str(res.exception)
    assert "not found" not in res.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["recording"] == {"meshes_found": 10, "meshes_missing": []}
    assert asset_count(out / "recording.rrd") == 11  # one per <visual>: both fingers share finger.dae
    assert yaml.safe_load((out / "task.yaml").read_text())["robot"]["package_dirs"] == [str(own_package / "ws")]
