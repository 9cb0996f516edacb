"""The timed Panda rows of `make bench`'s hard tasks played by a controller (`controller: {}`).

For each row: the mean axis error without a controller section (the trajectory method knows
only the step bounds) and with one (it also knows the controller's velocity, acceleration
and jerk at the waypoints), the largest |q̇|, |q̈|, |q⃛| over the limits on the path and
whether the controller checks pass; where a limit check fails, the task is run again once at
the duration its hint names. Run with `python bench/controller_rows.py` (several minutes).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml
from method_runs import hard_rows  # bench/ is the script's folder

LIMITS = ("controller_velocity", "controller_acceleration", "controller_jerk")


def run(task: dict, folder: Path, name: str) -> dict:
    """report.json of `gcss optimize` on `task` (written to folder/name.yaml)."""
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(task))
    out = folder / name
    subprocess.run([sys.executable, "-m", "gcss_cli.cli", "optimize", str(path), "-o", str(out), "-q", "--no-plots",
                    "--no-recording"], capture_output=True, check=False)
    return json.loads((out / "report.json").read_text())


def played_ratios(task: dict, folder: Path, name: str) -> str:
    """The largest |q̇|, |q̈|, |q⃛| over the limits when the run `name` (made without a
    controller section) is played by the controller stage: did that trajectory meet them?"""
    import numpy as np

    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.control.limits import settings_for
    from gcss_cli.control.planning import plan as plan_controller

    path = folder / f"{name}_played.yaml"
    path.write_text(yaml.safe_dump({**task, "controller": {}}))
    t, _, res = load_and_resolve(path)
    data = np.loadtxt(folder / name / "joints.csv", delimiter=",", skiprows=1)
    st = settings_for(res, t)
    s = plan_controller(data[:, 0], data[:, 1:], True, res.arm.q0, st)
    on = s.phase != 0
    return " ".join(f"{float((np.abs(x[on]) / lim).max()):.3f}" for x, lim in
                    ((s.qd, st.v_max), (s.qdd, st.a_max), (s.qddd, st.j_max)))


def summary(rep: dict) -> str:
    """Mean axis error and the controller's limit ratios and verdict of a report."""
    mean = rep["metrics"]["optimized"]["axis_error_deg"]["mean"]
    checks = {c["name"]: c for c in rep["checks"]}
    if "controller_velocity" not in checks:
        return f"{mean:.3f}°"
    ratios = " ".join(f"{checks[n]['value']:.3f}" for n in LIMITS)
    failing = [n for n, c in checks.items() if n.startswith("controller_") and not c["passed"]]
    return f"{mean:.3f}°, v/a/j {ratios}, {'pass' if not failing else 'FAIL ' + ','.join(failing)}"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for k, (label, path) in enumerate(hard_rows(folder)):
            task = yaml.safe_load(Path(path).read_text())
            if "Panda" not in label and "bolt" not in label or task["trajectory"].get("duration") is None \
                    and task["trajectory"]["type"] != "csv":
                continue
            task.pop("simulate", None)
            plain = run(task, folder, f"row{k}")
            played = run({**task, "controller": {}}, folder, f"row{k}c")
            line = (f"{label}: without controller {summary(plain)} (played: v/a/j "
                    f"{played_ratios(task, folder, f'row{k}')}); with {summary(played)}")
            hint = next((re.search(r"of ([0-9.]+) s fits", c["detail"]) for c in played["checks"]
                         if c["name"] in LIMITS and not c["passed"]), None)
            if hint:
                again = {**task, "controller": {}, "trajectory": {**task["trajectory"],
                                                                   "duration": float(hint.group(1))}}
                line += f"; at the hinted {hint.group(1)} s: {summary(run(again, folder, f'row{k}h'))}"
            print(line, flush=True)


if __name__ == "__main__":
    main()
