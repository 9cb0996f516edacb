"""`gcss simulate`'s files: simulation.npz, simulation.json, plots/simulation_*.png and
simulation.rrd, each written atomically.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gcss_cli import host
from gcss_cli.sim.results import Simulation


def _atomic(path: Path, write: Callable[[Path], object]) -> None:
    """Write `path` through `write(tmp)` into a sibling temporary file renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        host.follow_umask(Path(tmp), folder=False)  # mkstemp's 0600 would make the file private once renamed
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def simulation_arrays(s: Simulation) -> dict[str, np.ndarray]:
    """simulation.npz's arrays: `<scenario>_<quantity>` per scenario and `probe_<quantity>`."""
    out: dict[str, np.ndarray] = {"scenarios": np.array([r.name for r in s.scenarios])}
    for r in s.scenarios:
        p = r.name
        out.update({f"{p}_time": r.time, f"{p}_ee_position": r.ee, f"{p}_reference": r.reference,
                    f"{p}_force": r.force, f"{p}_contact_force": r.contact_force, f"{p}_error_path": r.error_path,
                    f"{p}_kj": r.kj})
        if r.force_filtered is not None:
            out[f"{p}_force_filtered"] = r.force_filtered
    if s.probe is not None:
        out.update({"probe_force": s.probe.force, "probe_deflection_sim": s.probe.deflection_sim,
                    "probe_deflection_linear": s.probe.deflection_linear, "probe_probed": s.probe.probed,
                    "probe_relative_error": s.probe.rel_error, "probe_settle_time": s.probe.settle_time})
    return out


def write_outputs(s: Simulation, folder: Path, plots: bool = True, recording: bool = True) -> list[Path]:
    """Write simulation.npz, the plots, simulation.rrd and simulation.json (last) into folder."""
    folder = Path(folder)
    written: list[Path] = []
    arrays = simulation_arrays(s)
    _atomic(folder / "simulation.npz", lambda p: np.savez(p, **arrays))  # type: ignore[arg-type]
    written.append(folder / "simulation.npz")
    if plots:
        written += write_plots(s, folder / "plots")
    if recording:
        written.append(write_recording(s, folder / "simulation.rrd"))
    _atomic(folder / "simulation.json",
            lambda p: p.write_text(json.dumps(s.report, indent=2) + "\n", encoding="utf-8"))
    written.append(folder / "simulation.json")
    return written


def write_plots(s: Simulation, plot_dir: Path) -> list[Path]:
    """plots/simulation_tracking.png, simulation_path.png and (with the probe) simulation_probe.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out: list[Path] = []
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for r in s.scenarios:
        ax[0].plot(r.time, 1e3 * r.error_path[:, 0], label=r.name)
        ax[1].plot(r.time, 1e3 * r.error_path[:, 1], label=r.name)
        line, = ax[2].plot(r.time, np.linalg.norm(r.force_filtered if r.force_filtered is not None else r.force,
                                                  axis=1), label=r.name)
        ax[2].plot(r.time, np.linalg.norm(r.force, axis=1), color=line.get_color(), lw=0.5, alpha=0.35)
    lim = s.report["settings"].get("force_limit")
    if lim:
        ax[2].axhline(lim, color="k", ls="--", lw=0.8, label="force limit (on the low-passed force)")
    ax[0].set_ylabel("along-path error [mm]")
    ax[1].set_ylabel("lateral error [mm]")
    filt = s.report["settings"].get("force_filter", 0)
    ax[2].set_ylabel(f"|interaction force| [N]\n{1e3 * filt:g} ms low-pass (thin: raw)" if filt else
                     "|interaction force| [N]")
    ax[2].set_xlabel("time [s]")
    ax[0].legend(fontsize=8)
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    _atomic(plot_dir / "simulation_tracking.png", lambda p: fig.savefig(p, format="png", dpi=110))
    plt.close(fig)
    out.append(plot_dir / "simulation_tracking.png")

    fig, ax = plt.subplots(figsize=(6, 6))
    r0 = s.scenarios[0]
    ax.plot(r0.reference[:, 0], r0.reference[:, 1], "k--", lw=1, label="reference")
    for r in s.scenarios:
        ax.plot(r.ee[:, 0], r.ee[:, 1], label=r.name)
    slot = s.report.get("slot")
    if slot:
        st, dr, la = (np.array(slot[k]) for k in ("start", "direction", "lateral"))
        for sign in (1, -1):
            a0 = st - 0.02 * dr + sign * (slot["free_width_m"] / 2) * la
            a1 = st + slot["length_m"] * dr + sign * (slot["free_width_m"] / 2) * la
            ax.plot([a0[0], a1[0]], [a0[1], a1[1]], color="0.4", lw=3, alpha=0.6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax.set_title("end-effector path (top view)")
    fig.tight_layout()
    _atomic(plot_dir / "simulation_path.png", lambda p: fig.savefig(p, format="png", dpi=110))
    plt.close(fig)
    out.append(plot_dir / "simulation_path.png")

    if s.probe is not None:
        pr = s.probe
        k = np.arange(len(pr.force))
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        ax[0].plot(k, 1e3 * np.linalg.norm(pr.deflection_linear, axis=1), label="linear C·F")
        ax[0].plot(k[pr.probed], 1e3 * np.linalg.norm(pr.deflection_sim[pr.probed], axis=1), "o", ms=3,
                   label="MuJoCo")
        ax[0].set_ylabel("|deflection| [mm]")
        ax[0].legend(fontsize=8)
        ax[1].plot(k[pr.probed], 100 * pr.rel_error[pr.probed], "o-", ms=3)
        ax[1].axhline(100 * pr.summary["tolerance"], color="r", ls="--", lw=0.8)
        ax[1].set_ylabel("|d_sim − C·F| / |C·F| [%]")
        ax[1].set_xlabel("waypoint")
        fig.tight_layout()
        _atomic(plot_dir / "simulation_probe.png", lambda p: fig.savefig(p, format="png", dpi=110))
        plt.close(fig)
        out.append(plot_dir / "simulation_probe.png")
    return out


def write_recording(s: Simulation, path: Path) -> Path:
    """A separate Rerun file (appending to recording.rrd is not supported by rerun's writer):
    timeline `sim_time`; open both files in one viewer to see them together.
    """
    import rerun as rr

    def write(tmp: Path) -> None:
        rec = rr.RecordingStream("gcss")
        rec.save(str(tmp))
        try:
            for r in s.scenarios:
                idx = [rr.TimeColumn("sim_time", duration=r.time)]
                rec.send_columns(f"sim/{r.name}/force_N", indexes=idx,
                                 columns=rr.Scalars.columns(scalars=np.linalg.norm(r.force, axis=1)))
                for c, nm in enumerate(("along", "lateral")):
                    rec.send_columns(f"sim/{r.name}/error_mm/{nm}", indexes=idx,
                                     columns=rr.Scalars.columns(scalars=1e3 * r.error_path[:, c]))
                rec.log(f"sim/{r.name}/ee_path", rr.LineStrips3D([r.ee]), static=True)
                step = max(1, len(r.time) // 200)
                for i in range(0, len(r.time), step):
                    rec.set_time("sim_time", duration=float(r.time[i]))
                    rec.log(f"sim/{r.name}/ee", rr.Points3D([r.ee[i]], radii=0.004))
            s0 = s.scenarios[0]
            rec.log("sim/reference", rr.LineStrips3D([s0.reference]), static=True)
        finally:
            rec.disconnect()

    _atomic(path, write)
    return path
