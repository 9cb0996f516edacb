"""The recording's layout and text: its name, the default blueprint, the legend panel and the
waypoint panel, from the result arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gcss_cli.output.recording_geometry import (
    LOG_FLOOR_DEG,
    MIN_RATIO,
    RED_AT_DEG,
    camera,
    ellipse_scale,
    scalar,
)


def kj_schedule(arrays: dict[str, Any]) -> np.ndarray | None:
    """(N,n) Kj per waypoint [N·m/rad] when it changes along the path (a schedule), else None."""
    if "kj_path" not in arrays:
        return None
    kj = np.asarray(arrays["kj_path"], dtype=float)
    return kj if kj.ndim == 2 and len(kj) and float(np.ptp(kj, axis=0).max()) > 0 else None


def recording_name(arrays: dict[str, Any]) -> str:
    """The task's `name` (or its file stem), so several open recordings can be told apart."""
    name = str(scalar(arrays, "name", "") or "")
    return name or f"gcss {scalar(arrays, 'robot', '')} {scalar(arrays, 'mode', '')}".strip()


def blueprint(arrays: dict[str, Any], eye: dict[str, np.ndarray] | None = None) -> Any:
    """Default layout: the two robots in large 3-D views side by side, framed on the path,
    the legend and the current waypoint's numbers on the right, time series below.
    """
    import rerun.blueprint as rrb

    threshold = float(scalar(arrays, "max_axis_error_deg", 0.0))
    if eye is None:
        eye = camera(np.asarray(arrays["position"]), str(scalar(arrays, "space", "xy")))

    def view3d(name: str, hide: str) -> Any:
        return rrb.Spatial3DView(
            name=name, origin="/", contents=["+ /**", f"- /{hide}/**"],
            eye_controls=rrb.EyeControls3D(position=eye["position"], look_target=eye["look_target"],
                                           eye_up=eye["eye_up"]))

    def series(name: str, origin: str, keys: list[str], legend: bool = True, floor: float | None = None) -> Any:
        """A plot whose y range leaves room above the data for its legend (one row a series)."""
        vals = [np.asarray(arrays[k], dtype=float) for k in keys if k in arrays]
        axis = None
        if vals:
            v = np.concatenate([x.ravel() for x in vals])
            v = np.log10(np.maximum(v, floor)) if floor else v
            v = v[np.isfinite(v)]
            if v.size:
                lo, hi = float(v.min()), float(v.max())
                span = max(hi - lo, 0.05 * max(abs(hi), 1.0))
                top = hi + (0.17 * len(vals) + 0.05) * span if legend else hi + 0.05 * span
                axis = rrb.ScalarAxis(range=(lo - 0.05 * span, top))
        return rrb.TimeSeriesView(name=name, origin=origin, axis_y=axis,
                                  plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.LeftTop, visible=legend))

    top = rrb.Horizontal(
        view3d("optimised", "baseline"), view3d("baseline IK (grey ghost)", "optimized"),
        rrb.Vertical(rrb.TextDocumentView(name="legend", origin="/info/legend"),
                     rrb.TextDocumentView(name="current waypoint", origin="/info/waypoint"), row_shares=[7, 3]),
        column_shares=[4, 4, 2])
    schedule = [series("Kj schedule [N·m/rad]", "/series/kj", ["kj_path"])] if kj_schedule(arrays) is not None else []
    bottom = rrb.Horizontal(
        series(f"axis error: log₁₀(deg); −1 = 0.1°, threshold {threshold:g}°", "/series/axis_error_log10",
               ["axis_error_deg", "baseline_axis_error_deg", "max_axis_error_deg"], floor=LOG_FLOOR_DEG),
        *schedule,
        series("β (Eq. 11)", "/series/beta", ["beta", "baseline_beta"]),
        series("λmax, λmin [N/m]", "/series/lambda",
               ["lambda_max", "baseline_lambda_max", "lambda_min", "baseline_lambda_min"]),
        series("joint angles [rad]: bright optimised, pale baseline", "/series/joints", ["q", "baseline_q"],
               legend=False),
    )
    timed = bool(scalar(arrays, "timed", False))
    return rrb.Blueprint(rrb.Vertical(top, bottom, row_shares=[3, 1.3]),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="time" if timed else "waypoint"))


def _stats(arrays: dict[str, Any], key: str, threshold: float) -> str:
    """The legend's table cells of one run's axis error: mean, max and waypoints above the threshold."""
    e = np.asarray(arrays[key], dtype=float)
    return f"{np.nanmean(e):.3g}° | {np.nanmax(e):.3g}° | {int(np.sum(e <= threshold))}/{len(e)}"


def legend_text(arrays: dict[str, Any], checks: list[dict[str, Any]] | None = None) -> str:
    """Markdown of the legend panel: colours and shapes, the metrics of both runs, the checks."""
    threshold = float(scalar(arrays, "max_axis_error_deg", 0.0))
    red_at = max(RED_AT_DEG, 10.0 * threshold)
    perpendicular = str(scalar(arrays, "mode", "")) == "perpendicular"
    scale = ellipse_scale(arrays["position"])
    lines = [
        f"## {recording_name(arrays)}",
        (f"{scalar(arrays, 'robot', '')}, mode {scalar(arrays, 'mode', '')}, space {scalar(arrays, 'space', '')}, "
         f"α = {float(scalar(arrays, 'alpha', float('nan'))):g}, {len(np.asarray(arrays['q']))} waypoints"),
        "",
        f"**Ellipse colour** = axis error: green ≤ threshold {threshold:g}°, yellow just above, red at ≥ {red_at:g}°.",
        "**Blue thin line**: " + ("the motion direction (major axis wanted across it)." if perpendicular
                                  else "the desired axis."),
        "**White line**: the ellipse's major axis.",
        (f"**Ellipse size** is normalised: major half-axis {scale * 100:.3g} cm, the others ∝ λᵢ/λmax "
         f"(at least {MIN_RATIO:g} × it); magnitudes in the λ plot."),
        "**Grey ghost**: the baseline IK robot.",
        "",
        "| axis error | mean | max | ≤ threshold |", "|---|---|---|---|",
    ]
    if "baseline_axis_error_deg" in arrays:
        lines.append(f"| baseline IK | {_stats(arrays, 'baseline_axis_error_deg', threshold)} |")
    lines.append(f"| optimised | {_stats(arrays, 'axis_error_deg', threshold)} |")
    if checks:
        lines += ["", "| check | value | limit | |", "|---|---|---|---|"]
        for c in checks:
            lines.append(f"| {c.get('name')} | {float(c.get('value', float('nan'))):.3g} | "
                         f"{float(c.get('limit', float('nan'))):.3g} | {'pass' if c.get('passed') else '**FAIL**'} |")
    return "\n".join(lines)


def waypoint_texts(arrays: dict[str, Any]) -> list[str]:
    """Markdown of the current-waypoint panel, one per waypoint."""
    n = len(np.asarray(arrays["q"]))
    timed = bool(scalar(arrays, "timed", False))
    t = np.asarray(arrays["t"], dtype=float) if "t" in arrays else np.zeros(n)
    cols = [("axis error [°]", "axis_error_deg", "baseline_axis_error_deg", "{:.3g}"),
            ("β", "beta", "baseline_beta", "{:.3g}"),
            ("λmax [N/m]", "lambda_max", "baseline_lambda_max", "{:.4g}"),
            ("λmin [N/m]", "lambda_min", "baseline_lambda_min", "{:.4g}")]
    have = [(label, np.asarray(arrays[a], dtype=float),
             np.asarray(arrays[b], dtype=float) if b in arrays else None, fmt)
            for label, a, b, fmt in cols if a in arrays]
    out = []
    for i in range(n):
        head = f"**waypoint {i} / {n - 1}**" + (f", t = {t[i]:.3f} s" if timed else "")
        rows = [head, "", "| | optimised | baseline |", "|---|---|---|"]
        for label, a, b, fmt in have:
            rows.append(f"| {label} | {fmt.format(a[i])} | {fmt.format(b[i]) if b is not None else ''} |")
        out.append("\n".join(rows))
    return out
