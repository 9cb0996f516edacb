"""Human-readable summaries (rich tables) of a run or a verification."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from rich.markup import escape
from rich.table import Table

from gcss_cli.core.evaluate import Evaluation, joint_steps
from gcss_cli.core.verify import Check


def _fmt(v: float, unit: str = "") -> str:
    if not np.isfinite(v):
        return str(v)
    a = abs(v)
    s = f"{v:.3e}" if (a != 0 and (a < 1e-3 or a >= 1e5)) else f"{v:.4g}"
    return s + unit


def comparison_table(title: str, base: Evaluation | None, base_q: np.ndarray | None, opt: Evaluation,
                     opt_q: np.ndarray, kj: np.ndarray) -> Table:
    """Baseline IK against the optimised trajectory: axis error, β, pose errors, joint steps; Kj below."""
    tab = Table(title=title, title_justify="left")
    tab.add_column("metric")
    if base is not None:
        tab.add_column("baseline IK", justify="right")
    tab.add_column("optimised", justify="right")
    rows: list[tuple[str, Callable[[Evaluation, np.ndarray], Any]]] = [
        ("axis error max [deg]", lambda e, q: e.axis_error_deg.max()),
        ("axis error mean [deg]", lambda e, q: e.axis_error_deg.mean()),
        ("axis error p95 [deg]", lambda e, q: np.percentile(e.axis_error_deg, 95)),
        ("β min (Eq. 11)", lambda e, q: e.beta.min()),
        ("β mean", lambda e, q: e.beta.mean()),
        ("position error max [m]", lambda e, q: e.held_position_error_m.max()),
        ("orientation error max [rad]", lambda e, q: e.held_rotation_error_rad.max()),
        ("largest joint step [rad]", lambda e, q: joint_steps(q).max() if len(q) > 1 else 0.0),
    ]
    for name, fn in rows:
        cells = [_fmt(float(fn(base, base_q)))] if base is not None and base_q is not None else []
        tab.add_row(escape(name), *cells, _fmt(float(fn(opt, opt_q))))
    kj = np.asarray(kj, dtype=float)
    if kj.ndim == 2 and np.ptp(kj, axis=0).max() > 0:  # a schedule: each joint's range along the path
        tab.caption = escape("Kj [N·m/rad] scheduled, per joint: ") + ", ".join(
            f"{lo:.4g}–{hi:.4g}" for lo, hi in zip(kj.min(axis=0), kj.max(axis=0)))
    else:
        kj = kj if kj.ndim == 1 else kj[0]
        tab.caption = escape("Kj [N·m/rad] = diag(") + ", ".join(f"{k:.4g}" for k in kj) + ")"
    return tab


def checks_table(checks: list[Check]) -> Table:
    """One row per check of verify: result, value, limit and detail."""
    tab = Table(title="checks (verify)", title_justify="left")
    for col in ("check", "result", "value", "limit", "detail"):
        tab.add_column(col, justify="right" if col in ("value", "limit") else "left")
    for c in checks:
        tab.add_row(c.name, "[green]pass[/]" if c.passed else "[red]FAIL[/]", _fmt(c.value), _fmt(c.limit),
                    escape(c.detail))
    return tab


def _spans(idx: np.ndarray) -> str:
    """Waypoint indices as ranges: '3–7, 12'."""
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    shown = ", ".join(f"{r[0]}–{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs[:6])
    return shown + (" …" if len(runs) > 6 else "")


def pose_shortfall(ev: Evaluation, max_position_m: float, max_orientation_rad: float) -> str:
    """Where the held pose is lost ('' when it is held everywhere)."""
    lost = np.flatnonzero((ev.held_position_error_m > max_position_m)
                          | (ev.held_rotation_error_rad > max_orientation_rad))
    if lost.size == 0:
        return ""
    return (f"the pose is not held at {lost.size} waypoints ({_spans(lost)}): worst position error "
            f"{ev.held_position_error_m.max():.3g} m, orientation {ev.held_rotation_error_rad.max():.3g} rad "
            f"(the solver found no configuration there within the joint limits and the step bound)")


def shortfall(ev: Evaluation, limit_deg: float) -> str:
    """Where and by how much the axis-error threshold is missed ('' when it is met)."""
    bad = np.flatnonzero(ev.axis_error_deg > limit_deg)
    if bad.size == 0:
        return ""
    worst = int(np.argmax(ev.axis_error_deg))
    spans = _spans(bad)
    return (f"axis error above {limit_deg:g}° at {bad.size} of {len(ev.axis_error_deg)} waypoints ({spans}); "
            f"worst {ev.axis_error_deg[worst]:.3g}° at waypoint {worst}, {ev.axis_error_deg[worst] - limit_deg:.3g}° over; "
            f"mean {ev.axis_error_deg.mean():.3g}°")


def timings_line(timings: dict[str, float]) -> str:
    """The seconds each stage took, on one line."""
    return escape("time [s]: ") + ", ".join(f"{k} {v:.3f}" for k, v in timings.items())




def active_line(summary: dict[str, Any]) -> str:
    """One line on the active stiffness (report.json's `active`): the effort along the
    optimised trajectory and the baseline IK, and what the null-space shaping saves.
    """
    o, b, saving = summary["optimized"], summary["baseline"], summary["mean_effort_saving"]
    saved = "" if saving is None else f"; the null-space shaping saves {100 * saving:.1f} % of it"
    return (f"active stiffness (largest eigenvalue) along the optimised trajectory: mean "
            f"{o['effort_mean_N_per_m']:.4g} N/m, max {o['effort_max_N_per_m']:.4g} N/m, zero at "
            f"{o['zero_waypoints']} waypoints; along the baseline IK: mean {b['effort_mean_N_per_m']:.4g} N/m{saved}")


def certificate_line(summary: dict[str, Any]) -> str:
    """One line on the certificate (report.json's `reachable.certificate`): the lower bound on
    any executable trajectory's mean axis error, the result's gap to it, or why there is none.
    """
    if not summary["computed"]:
        return f"certificate: not computed ({summary['reason']})"
    closed = "" if summary["walks_closed"] else "; a walk along a self-motion curve did not close: an estimate only"
    if summary["lower_bound_deg"] is None:
        return ("certificate: no path through the samples keeps its steps within the widened step bounds: no "
                f"trajectory within the step bounds reaches every waypoint (assumptions in report.json){closed}")
    return (f"certificate: no executable trajectory has a mean axis error below {summary['lower_bound_deg']:.3f}° "
            f"(covering radius {summary['covering_radius_step_bounds']:.3g} step bounds, "
            f"{summary['samples_per_waypoint']:.0f} samples a waypoint, {summary['time_s']:.0f} s; assumptions in "
            f"report.json); the result's mean {summary['trajectory_mean_deg']:.3f}° is {summary['gap_deg']:.3f}° "
            f"above it{closed}")
