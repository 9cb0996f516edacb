"""What `gcss simulate` computes: one result per scenario, the probe's, and the whole run's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class ScenarioResult:
    """One scenario's samples every RECORD_DT (time [s], end effector and reference [m, world],
    forces [N, world], errors in path axes [m]) and its simulation.json summary.
    """

    name: str
    kj: np.ndarray
    time: np.ndarray
    ee: np.ndarray
    reference: np.ndarray
    force: np.ndarray  # interaction force: contact + applied [N, world]
    contact_force: np.ndarray
    error_path: np.ndarray  # (T,3) along, lateral, normal [m]
    stopped_at: float | None
    summary: dict[str, Any]
    force_filtered: np.ndarray | None = None  # what the force limit is checked on [N, world]


@dataclass
class Played:
    """A controller-rate trajectory to play (controller.Samples' arrays): t (M,) [s], q (M,n)
    [rad], the fractional waypoint index (M,) and the phase (M,) (0: approach from q0).
    """

    t: np.ndarray
    q: np.ndarray
    waypoint: np.ndarray
    phase: np.ndarray


@dataclass
class ProbeResult:
    """The static probe per waypoint: force [N], MuJoCo's and the linear deflection [m], the
    relative error and the settling time [s]; and its summary.
    """

    force: np.ndarray  # (N,3)
    deflection_sim: np.ndarray  # (N,3)
    deflection_linear: np.ndarray  # (N,3)
    probed: np.ndarray  # (N,) bool
    rel_error: np.ndarray  # (N,) NaN where not probed
    settle_time: np.ndarray
    summary: dict[str, Any]


@dataclass
class Simulation:
    """A `gcss simulate` run: its scenarios, the probe (None when disabled) and simulation.json."""

    scenarios: list[ScenarioResult]
    probe: ProbeResult | None
    report: dict[str, Any]
