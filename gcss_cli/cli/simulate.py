"""`gcss simulate`: the result in MuJoCo against the baseline and uniform stiffness, with the table,
the verdicts and the probe's agreement with C·F.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from gcss_cli.cli.common import handles_errors

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from gcss_cli.task.simulate import Simulate


def simulate_settings(base: Simulate, disturbance: list[str] | None, slot_angle: float | None, no_slot: bool,
                      force_limit: float | None, scenario: list[str] | None, probe_force: float | None,
                      probe_waypoints: int | None, no_probe: bool) -> Simulate:
    """The task's `simulate:` section with the command-line overrides, validated by the same schema."""
    import yaml
    from pydantic import ValidationError

    from gcss_cli.errors import TaskError
    from gcss_cli.task.schema import read_yaml
    from gcss_cli.task.simulate import Simulate

    d = base.model_dump(mode="python")
    if disturbance:
        items = []
        for k, text in enumerate(disturbance):
            try:
                v = read_yaml(text)  # as a task file is read: 1e1 is a number
            except yaml.YAMLError as e:
                raise TaskError(f"not a YAML mapping: {e}", field=f"--disturbance[{k}]") from None
            if not isinstance(v, dict):
                raise TaskError("expected a mapping such as '{force: [-10, 0, 0], frame: path, start: 1}'",
                                field=f"--disturbance[{k}]")
            items.append(v)
        d["disturbances"] = items
    if no_slot:
        d["slot"] = None
    elif slot_angle is not None:
        d["slot"] = {**(d["slot"] or {}), "angle_deg": slot_angle}
    if force_limit is not None:
        d["force_limit"] = force_limit
    if scenario:
        d["scenarios"] = list(scenario)
    if probe_force is not None:
        d["probe"]["force"] = probe_force
    if probe_waypoints is not None:
        d["probe"]["waypoints"] = probe_waypoints
    if no_probe:
        d["probe"]["enabled"] = False
    try:
        return Simulate.model_validate(d)
    except ValidationError as e:
        msgs = []
        for err in e.errors(include_url=False):
            loc = ".".join(str(p) for p in err["loc"])
            msgs.append(f"simulate.{loc} (from the command line): {err['msg'].removeprefix('Value error, ')}")
        raise TaskError("; ".join(msgs)) from None


@handles_errors
def simulate(
    folder: Annotated[Path, typer.Argument(metavar="DIR", help="output folder of `gcss optimize`")],
    disturbance: Annotated[list[str] | None, typer.Option("-d", "--disturbance", help="EE force as a YAML mapping, e.g. '{force: [-10, 0, 0], frame: path, start: 1.0, end: 3.0}' (path axes: along, lateral, normal); repeatable; replaces the task's simulate.disturbances")] = None,
    slot_angle: Annotated[float | None, typer.Option("--slot-angle", help="add/rotate the rigid slot along the path by this angle \\[deg] about its start")] = None,
    no_slot: Annotated[bool, typer.Option("--no-slot", help="drop the task's slot")] = False,
    force_limit: Annotated[float | None, typer.Option("--force-limit", help="interaction force [N] above which the robot stops")] = None,
    scenario: Annotated[list[str] | None, typer.Option("-s", "--scenario", help="gcss, baseline, compliant or stiff; repeatable (default all)")] = None,
    probe_force: Annotated[float | None, typer.Option("--probe-force", help="static probe force per axis [N] (default 2)")] = None,
    probe_waypoints: Annotated[int | None, typer.Option("--probe-waypoints", help="probe this many waypoints evenly spread (default all)")] = None,
    no_probe: Annotated[bool, typer.Option("--no-probe", help="skip the static deflection probe")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip DIR/plots/simulation_*.png")] = False,
    no_recording: Annotated[bool, typer.Option("--no-recording", help="skip DIR/simulation.rrd")] = False,
) -> None:
    """Run the result in MuJoCo: GCSS vs baseline IK vs uniform compliant/stiff joints, under the task's
    `simulate:` disturbances (EE forces, a rotated rigid slot with a force limit), plus a static probe of
    the EE deflection against the linear prediction C·F = J Kj⁻¹ Jᵀ F.

    Writes DIR/simulation.json, DIR/simulation.npz, DIR/plots/simulation_*.png and DIR/simulation.rrd.
    Exit 0 when done, 1 when the probe disagrees with C·F beyond its tolerance, 2 on bad input or
    when MuJoCo is missing (pip install gcss[sim]).
    """
    from gcss_cli.cli.terminal import console
    from gcss_cli.sim import simulate as sim_mod

    inp = sim_mod.load_inputs(folder)
    sim_mod.require_mujoco()
    inp.sim = simulate_settings(inp.sim, disturbance, slot_angle, no_slot, force_limit, scenario, probe_force,
                                probe_waypoints, no_probe)
    result = sim_mod.simulate(inp)
    files = sim_mod.write_outputs(result, folder, plots=not no_plots, recording=not no_recording)
    out = console()
    rep = result.report
    out.print(_scenario_table(folder, rep, inp.sim))
    for line in sim_mod.verdicts(rep["scenarios"]):
        out.print(line)
    pr = rep["probe"]
    ok = True
    if pr is not None:
        ok = pr["passed"]
        _print_probe(out, pr, inp.sim)
    out.print("wrote " + ", ".join(str(f) for f in files))
    raise typer.Exit(0 if ok else 1)


def _scenario_table(folder: Path, rep: dict[str, Any], sim: Simulate) -> Table:
    """One row per scenario: errors in path axes, the peak force, the force limit, the end."""
    from rich.markup import escape
    from rich.table import Table

    slot = rep.get("slot")
    title = (f"simulate {folder}: {rep['trajectory_duration_s']:g} s trajectory"
             + (f", slot rotated {slot['angle_deg']:g}°" if slot else "")
             + (f", {len(sim.disturbances)} force disturbance(s)" if sim.disturbances else "")
             + (f", force limit {sim.force_limit:g} N" if sim.force_limit else ""))
    filt = sim.force_filter
    peak_col = f"peak force, {1e3 * filt:g} ms low-pass [N]" if filt > 0 else "peak force [N]"
    tab = Table(title=title, caption=f"errors in path axes against the reference at the same instant, while on "
                f"the path ({rep.get('reference', 'the waypoints')}); the force limit is checked on the "
                f"{'low-passed' if filt > 0 else 'raw'} force; end distance: end effector to the path's last point "
                f"after the {sim.hold:g} s hold; end reached: within {1e3 * sim.end_tolerance:g} mm "
                "and not stopped", caption_justify="left")
    for col in ("scenario", "along max [mm]", "along rms [mm]", "across max [mm]", "lateral max [mm]",
                peak_col, "force limit hit at [s]", "end reached", "end distance [mm]"):
        tab.add_column(escape(col), justify="left" if col == "scenario" else "right")  # "[mm]" is not markup
    for name, s in rep["scenarios"].items():
        exceeded = f"[red]{s['stopped_at_s']:.2f}[/]" if s["force_limit_exceeded"] else "no"
        tab.add_row(name, f"{1e3 * s['max_along_error_m']:.2f}", f"{1e3 * s['rms_along_error_m']:.2f}",
                    f"{1e3 * s['max_across_error_m']:.2f}", f"{1e3 * s['max_lateral_error_m']:.2f}",
                    f"{s['peak_force_N']:.2f}", exceeded,
                    "[green]yes[/]" if s["reached_end"] else "[red]no[/]", f"{1e3 * s['final_distance_to_end_m']:.2f}")
    return tab


def _print_probe(out: Console, pr: dict[str, Any], sim: Simulate) -> None:
    """The probe's verdict line, what it set aside, and the waypoints that never settled."""
    import numpy as np

    ok = pr["passed"]
    verdict = "[green]agrees[/]" if ok else "[red]DISAGREES[/]"
    out.print(f"static probe ({pr['force_per_axis_N']:g} N along + {pr['force_per_axis_N']:g} N across, "
              f"{pr['waypoints_probed']}/{pr['waypoints']} waypoints): MuJoCo deflection vs C·F {verdict}, "
              f"max relative error {100 * pr['max_relative_error']:.2f}% (waypoint {pr['worst_waypoint']}, "
              f"tolerance {100 * pr['tolerance']:g}%), mean {100 * pr['mean_relative_error']:.2f}%")
    fr = max(pr.get("urdf_joint_friction_set_aside_Nm", [0.0]), default=0.0)
    dm = max(pr.get("urdf_joint_damping_set_aside_Nms_per_rad", [0.0]), default=0.0)
    aside = ([f"friction (up to {fr:g} N·m)"] if fr > 0 else []) + ([f"damping (up to {dm:g} N·m·s/rad)"]
                                                                    if dm > 0 else [])
    if aside:
        out.print(f"the probe sets the URDF's joint {' and '.join(aside)} aside: C·F has neither; the "
                  "scenarios keep them")
    unsettled = pr.get("unsettled_waypoint_indices", [])
    if unsettled:
        from gcss_cli.cli.summary import _spans

        out.print(f"[red]{len(unsettled)} of {pr['waypoints_probed']} probed waypoints never settled[/] within "
                  f"simulate.probe.max_settle = {sim.probe.max_settle:g} s (waypoints "
                  f"{_spans(np.array(unsettled))}): their deflection is not static, so C·F does not apply there")
