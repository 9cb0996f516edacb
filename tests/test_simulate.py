"""`gcss simulate DIR`: MuJoCo scenarios and the static probe against C·F (issue 6)."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("mujoco")

from typer.testing import CliRunner

from gcss_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[1]
PROBED = 7  # of the fixture's 20 waypoints: the probe settles the arm at each, MuJoCo's costliest part


def _invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args], prog_name="gcss")


def _small_bolt_task(folder: Path, **simulate) -> Path:
    data = yaml.safe_load((ROOT / "tasks" / "bolt_pulling.yaml").read_text())
    data["trajectory"]["samples"] = 20

    data["simulate"] = {**data.get("simulate", {}), "hold": 0.3, **simulate}
    path = folder / "bolt.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """An output folder and `gcss simulate` of it, both run with the umask 022."""
    tmp = tmp_path_factory.mktemp("sim")
    task = _small_bolt_task(tmp, probe={"waypoints": PROBED})
    out = tmp / "out"
    mask = os.umask(0o022)
    try:
        r = _invoke("optimize", task, "-o", out, "-q", "--no-plots", "--no-recording")
        assert r.exit_code == 0, r.output
        r = _invoke("simulate", out)
    finally:
        os.umask(mask)
    return out, r


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_outputs_follow_the_umask(simulated):
    """With the umask 022, the output folder and what simulate writes into it are readable by
    all (755 folders, 644 files), as a plain mkdir and open make them."""
    out, r = simulated
    assert r.exit_code == 0, r.output
    modes = {str(p.relative_to(out.parent)): stat.S_IMODE(p.stat().st_mode) for p in [out, *out.rglob("*")]}
    assert "out/simulation.json" in modes and "out/plots" in modes
    wrong = {p: oct(m) for p, m in modes.items() if m != (0o755 if (out.parent / p).is_dir() else 0o644)}
    assert wrong == {}


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_simulate_runs_and_writes_outputs(simulated):
    out, r = simulated
    assert r.exit_code == 0, r.output + str(r.exception)
    for name in ("simulation.json", "simulation.npz", "simulation.rrd", "plots/simulation_tracking.png",
                 "plots/simulation_path.png", "plots/simulation_probe.png"):
        assert (out / name).is_file(), name
    rep = json.loads((out / "simulation.json").read_text())
    assert set(rep["scenarios"]) == {"gcss", "baseline", "compliant", "stiff"}
    for s in rep["scenarios"].values():
        for key in ("max_along_error_m", "max_across_error_m", "peak_force_N", "force_limit_exceeded", "reached_end"):
            assert key in s
    assert rep["slot"]["angle_deg"] == 7
    for name in ("gcss", "stiff"):
        assert name in r.output
    z = np.load(out / "simulation.npz")
    n_t = len(z["gcss_time"])
    assert z["gcss_ee_position"].shape == (n_t, 3) and z["gcss_force"].shape == (n_t, 3)
    assert z["probe_force"].shape == (20, 3)


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_the_table_gives_its_units(simulated):
    """Each column's unit is in its header (rich reads "[mm]" as markup unless escaped)."""
    _, r = simulated
    text = "".join(r.output.split())
    for unit in ("[mm]", "[N]", "[s]"):
        assert unit in text, r.output


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_probe_matches_independent_linear_prediction(simulated):
    """C·F recomputed from joints.csv with Pinocchio, independent of the code under test."""
    import pinocchio as pin

    from gcss_cli.model.robots import load_arm
    from gcss_cli.output.files import read_joints_csv

    out, _ = simulated
    z = np.load(out / "simulation.npz")
    res = np.load(out / "result.npz")
    arm = load_arm("panda")
    _, q = read_joints_csv(out / "joints.csv", arm.joint_names, len(res["t"]))
    kj = res["kj"]
    model = arm.model
    data = model.createData()
    fid = model.getFrameId("panda_hand_tcp")
    f = z["probe_force"]
    d_sim = z["probe_deflection_sim"]
    probed = np.flatnonzero(np.isfinite(d_sim).all(axis=1))
    assert len(probed) == PROBED and probed[0] == 0 and probed[-1] == len(q) - 1  # evenly spread, ends included
    for k in probed:
        jv = pin.computeFrameJacobian(model, data, arm.to_pin(q[k]), fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        c = jv @ np.diag(1.0 / kj) @ jv.T
        lin = c @ f[k]
        assert np.allclose(z["probe_deflection_linear"][k], lin, rtol=1e-9, atol=1e-12)
        rel = np.linalg.norm(d_sim[k] - lin) / np.linalg.norm(lin)
        assert rel < 0.10, f"waypoint {k}: MuJoCo deflection differs from C·F by {100 * rel:.1f}%"
        # the force is 2 N along + 2 N across the path
        assert np.isclose(np.linalg.norm(f[k]), 2 * np.sqrt(2))


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_stiff_mode_hits_the_force_limit_in_the_rotated_slot(simulated):
    out, _ = simulated
    rep = json.loads((out / "simulation.json").read_text())
    stiff = rep["scenarios"]["stiff"]
    assert stiff["force_limit_exceeded"] and not stiff["reached_end"]


def test_schema_error_in_simulate_section_exits_2_naming_the_field(tmp_path):
    task = _small_bolt_task(tmp_path, force_limt=20)
    r = _invoke("validate", task)
    assert r.exit_code == 2
    assert "simulate" in r.output + r.stderr and "force_limt" in r.stderr
    task = _small_bolt_task(tmp_path, slot={"angle_deg": "steep"})
    r = _invoke("validate", task)
    assert r.exit_code == 2 and "simulate.slot.angle_deg" in r.stderr


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_bad_simulate_section_in_output_folder_exits_2(simulated, tmp_path):
    out, _ = simulated
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    t = yaml.safe_load((bad / "task.yaml").read_text())
    t["simulate"]["disturbances"] = [{"force": [1, 2], "frame": "path"}]
    (bad / "task.yaml").write_text(yaml.safe_dump(t))
    r = _invoke("simulate", bad, "--no-probe")
    assert r.exit_code == 2 and "simulate.disturbances[0].force" in r.stderr


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_cli_disturbance_option_is_validated(simulated):
    out, _ = simulated
    r = _invoke("simulate", out, "--disturbance", "{force: [1, 2, 3], frame: sideways}", "--no-probe")
    assert r.exit_code == 2 and "frame" in r.stderr


def test_not_an_output_folder_exits_2(tmp_path):
    r = _invoke("simulate", tmp_path)
    assert r.exit_code == 2 and "not a gcss output folder" in r.stderr


@pytest.mark.slow  # the `simulated` fixture: gcss optimize + gcss simulate, 8-10 s
def test_missing_mujoco_exits_2_with_install_hint(simulated, monkeypatch):
    import sys

    out, _ = simulated
    monkeypatch.setitem(sys.modules, "mujoco", None)  # `import mujoco` now raises ImportError
    r = _invoke("simulate", out)
    assert r.exit_code == 2 and "pip install gcss[sim]" in r.stderr
