"""The controller-rate trajectory as ROS 2 messages in an MCAP file (no ROS install needed).

Two topics, read by ROS 2 tools (`ros2 bag play` with the MCAP storage plugin, Foxglove):

- `/joint_trajectory`: one `trajectory_msgs/msg/JointTrajectory` holding every sample as a
  `JointTrajectoryPoint` (positions [rad], velocities [rad/s], accelerations [rad/s²],
  time_from_start [s]); what a ros2_control `joint_trajectory_controller` takes. Its header
  stamp is zero: "start on receipt".
- `/joint_states`: one `sensor_msgs/msg/JointState` per sample (position, velocity), stamped
  and logged at the sample's time from the start.

Times are whole nanoseconds (ROS's resolution); joint values are float64 as in controller.csv.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gcss_cli.errors import OutputError

TRAJECTORY_TOPIC = "/joint_trajectory"
STATES_TOPIC = "/joint_states"

_SEP = "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
JOINT_TRAJECTORY_MSGDEF = (
    "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint[] points\n"
    + _SEP + _HEADER + _SEP + _TIME + _SEP
    + "MSG: trajectory_msgs/JointTrajectoryPoint\nfloat64[] positions\nfloat64[] velocities\n"
      "float64[] accelerations\nfloat64[] effort\nbuiltin_interfaces/Duration time_from_start\n"
    + _SEP + "MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec\n")
JOINT_STATE_MSGDEF = ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                      "float64[] effort\n" + _SEP + _HEADER + _SEP + _TIME)


def _stamp(t_s: float) -> dict[str, int]:
    """[s] → {sec, nanosec}, rounded to the nanosecond."""
    ns = round(float(t_s) * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def write_mcap(path: str | Path, joint_names: list[str], t: np.ndarray, q: np.ndarray, qd: np.ndarray,
               qdd: np.ndarray) -> Path:
    """Write t (M,) [s], q [rad], qd [rad/s], qdd [rad/s²] (each (M, n)) to an .mcap file."""
    from mcap_ros2.writer import Writer

    path = Path(path)
    if path.suffix != ".mcap":
        raise OutputError("the ROS 2 export writes MCAP files: give a FILE.mcap", file=path, field="--ros2")
    names = [str(j) for j in joint_names]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        with open(tmp, "wb") as f:
            w = Writer(f)
            traj_schema = w.register_msgdef("trajectory_msgs/msg/JointTrajectory", JOINT_TRAJECTORY_MSGDEF)
            state_schema = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_MSGDEF)
            points = [{"positions": q[k].tolist(), "velocities": qd[k].tolist(), "accelerations": qdd[k].tolist(),
                       "effort": [], "time_from_start": _stamp(t[k])} for k in range(len(t))]
            w.write_message(TRAJECTORY_TOPIC, traj_schema,
                            {"header": {"stamp": _stamp(0.0), "frame_id": ""}, "joint_names": names,
                             "points": points}, log_time=0, publish_time=0)
            for k in range(len(t)):
                ns = round(float(t[k]) * 1e9)
                w.write_message(STATES_TOPIC, state_schema,
                                {"header": {"stamp": _stamp(t[k]), "frame_id": ""}, "name": names,
                                 "position": q[k].tolist(), "velocity": qd[k].tolist(), "effort": []},
                                log_time=ns, publish_time=ns)
            w.finish()  # type: ignore[no-untyped-call]
        tmp.replace(path)
    except OSError as e:
        raise OutputError(f"cannot write: {e}", file=path) from e
    return path


def read_mcap(path: str | Path) -> dict[str, Any]:
    """An export read back: joint_names, and from /joint_trajectory t [s], q, qd, qdd; from
    /joint_states states_t [s], states_q, states_qd.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    traj, states = None, []
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=True):
                if channel.topic == TRAJECTORY_TOPIC:
                    traj = msg
                elif channel.topic == STATES_TOPIC:
                    states.append(msg)
    except OSError as e:
        raise OutputError(f"cannot read: {e}", file=path) from e
    if traj is None:
        raise OutputError(f"no {TRAJECTORY_TOPIC} message", file=path)

    def secs(d: Any) -> float:
        return float(d.sec + d.nanosec * 1e-9)

    pts = traj.points
    return {"joint_names": list(traj.joint_names),
            "t": np.array([secs(p.time_from_start) for p in pts]),
            "q": np.array([p.positions for p in pts]), "qd": np.array([p.velocities for p in pts]),
            "qdd": np.array([p.accelerations for p in pts]),
            "states_t": np.array([secs(s.header.stamp) for s in states]),
            "states_q": np.array([s.position for s in states]), "states_qd": np.array([s.velocity for s in states])}


class FailingTrajectory(OutputError):
    """The folder's controller checks fail: the trajectory is not exported without --force (exit 1)."""

    exit_code = 1


def failing_controller_checks(folder: Path) -> list[dict[str, Any]]:
    """The controller checks (`controller_*`) that DIR/report.json records as failed; `OutputError`
    when report.json is missing, unreadable or has no checks.
    """
    from gcss_cli.output.files import read_report_json

    rep, why = read_report_json(folder / "report.json")
    checks = rep.get("checks")
    if not isinstance(checks, list):
        raise OutputError(why or "no checks recorded (run `gcss optimize` or `gcss verify` on the folder)",
                          file=folder / "report.json")
    return [c for c in checks if isinstance(c, dict) and str(c.get("name", "")).startswith("controller_")
            and not c.get("passed", False)]


def export_folder(folder: str | Path, target: str | Path, force: bool = False) -> Path:
    """DIR/controller.csv (joint names from DIR/result.npz) → an MCAP file. A folder whose
    controller checks fail (report.json) is refused with `FailingTrajectory` naming them,
    unless `force`.
    """
    from gcss_cli.control.csvfile import read_csv
    from gcss_cli.output.files import load_result

    folder = Path(folder)
    names = [str(j) for j in load_result(folder, ("joint_names",))["joint_names"]]
    data = read_csv(folder / "controller.csv", names)
    failing = failing_controller_checks(folder)
    if failing and not force:
        raise FailingTrajectory(
            "the controller checks fail, so the trajectory is not one the arm should play: "
            + "; ".join(f"{c['name']}: {c.get('detail', '')}" for c in failing)
            + " (fix the task, or export anyway with --force)", file=folder / "report.json")
    n = len(names)
    q, qd, qdd = data[:, 3:3 + n], data[:, 3 + n:3 + 2 * n], data[:, 3 + 2 * n:3 + 3 * n]
    return write_mcap(target, names, data[:, 0], q, qd, qdd)
