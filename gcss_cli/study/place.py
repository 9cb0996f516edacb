"""`gcss place`: where to put the workpiece so the task can be met — a placement study.

The task's path is moved rigidly over the grid of its `placement:` section (offsets in
the world frame, rotations about the vertical axis through a pivot), optionally for each of
several stiffness settings. Each placement is one task solved by the public API
(`gcss_cli.optimize_task`, the same stages and checks as `gcss optimize`), on Dask: a
`LocalCluster` of single-threaded worker processes, or the workers of an existing scheduler.
A placement whose path the arm cannot follow (the baseline IK raises `PathError`) is a row
marked unreachable, not an error.

Results stream to `placements.csv` as they arrive; `resume=True` keeps the rows already
there and solves the rest. Each row depends only on its placement's task, so the rows do
not depend on the number of workers or the order they finish in; the file is sorted by
placement index at the end. The best placement is solved once more in this process and
written as a full output folder `best/`, whose `task.yaml` is the moved task.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from gcss_cli.errors import GcssError, OutputError, PathError, Problem, TaskError
from gcss_cli.study.screen import unreachable_note

COLUMNS = ["index", "setting", "x_m", "y_m", "z_m", "rotation_deg", "reachable", "passed", "axis_error_max_deg",
           "axis_error_mean_deg", "beta_mean", "bound_max_deg", "bound_mean_deg", "failed_checks", "note", "screened",
           "seconds"]
# what a placement got: its baseline IK failed; its bound shows it cannot pass (and some placement
# passes); its bound is above the best placement's max error (and none passes); a full solve
OUTCOMES = ("unreachable", "bound_fails", "dominated", "solved")
CSV_NAME, STUDY_NAME, HEATMAP_NAME, BEST_NAME = "placements.csv", "study.json", "placements.png", "best"


@dataclass(frozen=True)
class Placement:
    """One point of the grid: the path rotated by `rotation_deg` [deg] about the vertical
    through the pivot, then shifted by `offset` [m, world]; with one stiffness setting.
    """

    index: int
    offset: tuple[float, float, float]
    rotation_deg: float
    setting: int | None  # index into placement.settings, None when the task gives none
    setting_name: str

    @property
    def is_original(self) -> bool:
        """The task's own placement (no shift, no rotation)."""
        return self.offset == (0.0, 0.0, 0.0) and self.rotation_deg == 0.0


@dataclass
class PlacementResult:
    """One row of placements.csv. Axis errors [deg] and β are of the optimised trajectory,
    recomputed by verify; the bound is what each waypoint alone can reach (computed when the
    axis check fails); all None when the placement is unreachable. A row screened out
    (`screened` bound_fails or dominated) has no trajectory: its `bound_max_deg` is the
    screen's lower bound on every trajectory's max axis error (`study.screen`).
    """

    index: int
    setting: str
    offset: tuple[float, float, float]
    rotation_deg: float
    reachable: bool
    passed: bool
    axis_error_max_deg: float | None = None
    axis_error_mean_deg: float | None = None
    beta_mean: float | None = None
    bound_max_deg: float | None = None
    bound_mean_deg: float | None = None
    failed_checks: str = ""
    note: str = ""
    screened: str = "solved"  # one of OUTCOMES
    seconds: float = 0.0

    def cells(self) -> list[str]:
        def num(v):
            return "" if v is None else repr(float(v))  # repr: the shortest exact round trip

        return [str(self.index), self.setting, *(num(v) for v in self.offset), num(self.rotation_deg),
                str(self.reachable).lower(), str(self.passed).lower(), num(self.axis_error_max_deg),
                num(self.axis_error_mean_deg), num(self.beta_mean), num(self.bound_max_deg), num(self.bound_mean_deg),
                self.failed_checks, self.note, self.screened, f"{self.seconds:.3f}"]

    @classmethod
    def from_cells(cls, cells: list[str]) -> PlacementResult:
        """Parse a row written by `cells`; ValueError when it is not one (a line cut short)."""
        if len(cells) != len(COLUMNS):
            raise ValueError(f"{len(cells)} cells, expected {len(COLUMNS)}")
        c = dict(zip(COLUMNS, cells))

        def num(key):
            return None if c[key] == "" else float(c[key])

        def flag(key):
            if c[key] not in ("true", "false"):
                raise ValueError(f"{key}: {c[key]!r}")
            return c[key] == "true"

        if c["screened"] not in OUTCOMES:
            raise ValueError(f"screened: {c['screened']!r}")

        return cls(index=int(c["index"]), setting=c["setting"],
                   offset=(float(c["x_m"]), float(c["y_m"]), float(c["z_m"])), rotation_deg=float(c["rotation_deg"]),
                   reachable=flag("reachable"), passed=flag("passed"), axis_error_max_deg=num("axis_error_max_deg"),
                   axis_error_mean_deg=num("axis_error_mean_deg"), beta_mean=num("beta_mean"),
                   bound_max_deg=num("bound_max_deg"), bound_mean_deg=num("bound_mean_deg"),
                   failed_checks=c["failed_checks"], note=c["note"], screened=c["screened"],
                   seconds=float(c["seconds"]))


def grid(placement) -> list[Placement]:
    """Every placement of a task's `placement:` section, in index order: settings outermost,
    then rotations, z, y and x (x varies fastest).
    """
    settings = placement.settings or [None]
    out = []
    for s, setting in enumerate(settings):
        name = "" if setting is None else (setting.name or f"setting {s}")
        for rot in placement.rotation_deg.grid():
            for z in placement.z.grid():
                for y in placement.y.grid():
                    for x in placement.x.grid():
                        out.append(Placement(len(out), (x, y, z), rot, None if setting is None else s, name))
    return out


def grid_size(placement) -> str:
    """'36 placements (x 3 × y 3 × rotation_deg 2 × settings 2)': how many the grid gives and
    from which axes (those with one value left out), for a message before the study starts.
    """
    axes = [(k, len(getattr(placement, k).grid())) for k in ("x", "y", "z", "rotation_deg")]
    axes.append(("settings", len(placement.settings or [None])))
    count = math.prod(n for _, n in axes)
    shown = " × ".join(f"{k} {n}" for k, n in axes if n > 1)
    return f"{count} placement{'' if count == 1 else 's'}" + (f" ({shown})" if shown else "")


def beyond_reach_placements(task, resolved) -> list[int]:
    """Indices of the placements whose moved path leaves the arm's reach (`robots.beyond_reach`,
    no IK): the check `gcss validate` makes of a `placement:` section.
    """
    from pydantic import TypeAdapter

    from gcss_cli.api.resolve import reach_problems
    from gcss_cli.task.schema import Trajectory

    if task.trajectory.type == "csv":
        return []  # refused by `moved_task` (exit 2) before any placement is solved
    adapter = TypeAdapter(Trajectory)
    out = []
    for p in grid(task.placement):
        moved = adapter.validate_python(moved_task(task, resolved, p)["trajectory"])
        if reach_problems(resolved.arm, moved, task.constraints.pose, resolved.task_file.parent):
            out.append(p.index)
    return out


def _rz(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def moved_task(task, resolved, placement: Placement) -> dict:
    """The task of one placement, as a mapping for `optimize_task`: the path's points shifted
    (and rotated about the vertical through the pivot), its orientation turned with it, the
    setting's stiffness keys applied. Defaults the move changes (a line's start, the path's
    orientation, both taken from the arm's q0 when omitted) are written out; the URDF path
    is made absolute, so the mapping means the same in any folder. The original placement
    keeps every number of the task as it was. `task` is the loaded task, `resolved` the
    same task resolved against the robot (`api.pipeline.load_and_resolve`).
    """
    t = task.model_dump(mode="json", exclude_none=True)
    pl = t.pop("placement")
    t.pop("output", None)
    t["name"] = f"{task.name or resolved.task_file.stem}-placement-{placement.index}"
    if "urdf" in t["robot"]:
        t["robot"]["urdf"] = str((resolved.task_file.parent / t["robot"]["urdf"]).resolve())
    traj = t["trajectory"]
    if traj["type"] == "csv":
        raise TaskError("a placement study moves line, polyline and circle paths; this task's path is a CSV file "
                        "(move its points in the file instead)", field="placement", file=resolved.task_file)
    offset = np.array(placement.offset)
    if placement.rotation_deg == 0.0:
        def move(p):  # no pivot arithmetic: the original placement keeps its numbers exactly
            return [float(v) for v in np.asarray(p, float) + offset]
    else:
        rz = _rz(placement.rotation_deg)
        pivot = np.array(pl["pivot"]) if "pivot" in pl else resolved.path.position.mean(axis=0)

        def move(p):
            return [float(v) for v in pivot + rz @ (np.asarray(p, float) - pivot) + offset]

        world_R_tool = Rotation.from_matrix(rz @ resolved.path.rotation[0])  # the held orientation turns too
        traj["orientation"] = {"quat_xyzw": [float(v) for v in world_R_tool.as_quat()]}
    if traj["type"] == "line":
        traj.setdefault("start", [float(v) for v in resolved.path.position[0]])
        traj["start"] = move(traj["start"])
        if "end" in traj:
            traj["end"] = move(traj["end"])
        elif placement.rotation_deg != 0.0:
            traj["offset"] = [float(v) for v in _rz(placement.rotation_deg) @ np.array(traj["offset"])]
    elif traj["type"] == "polyline":
        traj["points"] = [move(p) for p in traj["points"]]
    else:  # circle: centre moved, normal turned; angle 0 follows the turned basis (path._circle_basis)
        traj["center"] = move(traj["center"])
        if placement.rotation_deg != 0.0:
            from gcss_cli.task.path import _circle_basis

            rz = _rz(placement.rotation_deg)
            e1, _ = _circle_basis(np.array(traj["normal"], float))
            normal = rz @ np.array(traj["normal"], float)
            f1, f2 = _circle_basis(normal)
            turned = rz @ e1
            traj["normal"] = [float(v) for v in normal]
            traj["start_angle_deg"] = float(traj["start_angle_deg"]
                                            + math.degrees(math.atan2(turned @ f2, turned @ f1)))
    if placement.setting is not None:
        setting = task.placement.settings[placement.setting].model_dump(mode="json", exclude_none=True)
        setting.pop("name", None)
        st = t["stiffness"]
        if "joint" in setting and "joint_bounds" not in setting:
            st.pop("joint_bounds", None)
        if "joint_bounds" in setting and "joint" not in setting:
            st.pop("joint", None)
        st.update(setting)
    return t


def solve_placement(placement: Placement, task: dict, base_dir: str) -> PlacementResult:
    """Solve one placement's task (what a Dask worker runs). The arm is loaded once per
    process (`robots.cache_arms`); `PathError` (the arm cannot follow the moved path) gives
    an unreachable row.
    """
    from gcss_cli import optimize_task
    from gcss_cli.model.robots import cache_arms

    cache_arms()
    row = PlacementResult(index=placement.index, setting=placement.setting_name, offset=placement.offset,
                          rotation_deg=placement.rotation_deg, reachable=False, passed=False, screened="unreachable")
    t0 = time.perf_counter()
    try:
        run = optimize_task(task, base_dir=base_dir)
    except PathError as e:
        row.note = unreachable_note(e)
        row.seconds = time.perf_counter() - t0
        return row
    row.seconds = time.perf_counter() - t0
    err = run.axis_error_deg
    row.reachable, row.passed, row.screened = True, bool(run.passed), "solved"
    row.axis_error_max_deg, row.axis_error_mean_deg = float(err.max()), float(err.mean())
    row.beta_mean = float(run.beta.mean())
    if run.diagnosis is not None:  # the per-waypoint bound, computed where a placement misses the axis
        bound = run.diagnosis.bound_deg
        row.bound_max_deg, row.bound_mean_deg = float(np.max(bound)), float(np.mean(bound))
    row.failed_checks = " ".join(c.name for c in run.verification.checks if not c.passed)
    return row


@dataclass
class Study:
    """A finished study: its rows sorted by index and where its files are."""

    folder: Path
    placements: list[Placement]
    rows: list[PlacementResult]
    best: PlacementResult | None
    best_folder: Path | None
    best_reproduced: bool | None  # the best placement solved again gave the same axis errors
    resumed: int  # rows kept from an earlier run
    seconds: float
    threshold_deg: float
    files: list[Path] = field(default_factory=list)

    @property
    def passed(self) -> list[PlacementResult]:
        """The rows that meet every check."""
        return [r for r in self.rows if r.passed]

    @property
    def reachable(self) -> list[PlacementResult]:
        """The rows whose baseline IK follows the path."""
        return [r for r in self.rows if r.reachable]

    def count(self, outcome: str) -> int:
        """How many rows got `outcome` (one of OUTCOMES)."""
        return sum(r.screened == outcome for r in self.rows)


def best_of(rows: list[PlacementResult]) -> PlacementResult | None:
    """The best row solved in full: passing first, then the smallest max and mean axis error,
    then the lowest index (so ties do not depend on the order rows arrived in).
    """
    ok = [r for r in rows if r.reachable and r.screened == "solved"]
    return min(ok, key=lambda r: (not r.passed, r.axis_error_max_deg, r.axis_error_mean_deg, r.index), default=None)


def study_tasks(task_file: Path) -> tuple[Any, Any, list[Placement], list[dict]]:
    """Load and check the task, and build every placement's task: (the task, it resolved,
    the placements, their tasks). Bad input raises `GcssError` here, before any worker starts.
    """
    from gcss_cli.api.pipeline import load_and_resolve

    task, _, resolved = load_and_resolve(task_file)
    if task.placement is None:
        raise TaskError("the task has no placement: section; add one with the grid to study "
                        "(x, y, z offsets [m], rotation_deg, settings; see docs/placement.md)", field="placement",
                        file=task_file)
    placements = grid(task.placement)
    tasks = [moved_task(task, resolved, p) for p in placements]
    # each setting at the original placement, resolved here: a bad Kj names its setting (exit 2)
    for s in range(len(task.placement.settings or [])):
        first = next(i for i, p in enumerate(placements) if p.setting == s)
        try:
            load_and_resolve(tasks[first], base_dir=task_file.parent)
        except PathError:
            pass  # an unreachable placement is a result, not bad input
        except GcssError as e:
            raise TaskError([Problem(f"{p.field}: {p.reason}" if p.field else p.reason,
                                     field=f"placement.settings[{s}]", file=str(task_file)) for p in e.problems]) from None
    return task, resolved, placements, tasks


def study_hash(tasks: list[dict]) -> str:
    """A fingerprint of every placement's task (for `--resume`)."""
    import hashlib

    return hashlib.sha256(json.dumps(tasks, sort_keys=True).encode()).hexdigest()


def read_rows(path: Path, count: int) -> list[PlacementResult]:
    """Rows of an earlier run's placements.csv; a line cut short by a kill is dropped."""
    try:
        lines = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise OutputError(f"cannot read {path} to resume: {e}", file=path) from e
    rows: dict[int, PlacementResult] = {}
    for cells in lines[1:]:
        try:
            r = PlacementResult.from_cells(cells)
        except ValueError:
            continue
        if 0 <= r.index < count:
            rows[r.index] = r
    return [rows[i] for i in sorted(rows)]


def write_csv(path: Path, rows: list[PlacementResult]) -> None:
    """placements.csv with `rows`, replaced whole."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow(r.cells())
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    os.replace(tmp, path)


def prepare_folder(folder: Path, digest: str, resume: bool) -> bool:
    """Check the study folder; True when its rows belong to this study and are resumed."""
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"output path exists and is not a folder: {folder}", field="output")
    study = folder / STUDY_NAME
    if folder.is_dir() and any(folder.iterdir()) and not (study.exists() or (folder / CSV_NAME).exists()):
        raise OutputError(f"refusing to write into {folder}: it exists, is not empty and holds no placement study "
                          f"({STUDY_NAME}, {CSV_NAME}); give another folder with -o or remove it", field="output")
    if not resume or not (folder / CSV_NAME).exists():
        return False
    try:
        earlier = json.loads(study.read_text(encoding="utf-8")).get("study_sha256")
    except (OSError, ValueError, AttributeError):
        earlier = None
    if earlier != digest:
        raise OutputError(f"cannot resume: {folder / CSV_NAME} belongs to another study (the task or its placement "
                          f"section changed, or {STUDY_NAME} is missing); run without --resume to start over",
                          file=folder / CSV_NAME)
    return True


def _spacing(values: list[float]) -> float:
    """Mean step [m] between sorted grid offsets; 0.1 m for a single one."""
    return float(np.diff(sorted(values)).mean()) if len(values) > 1 else 0.1


def heatmap_part(path: Path) -> Path:
    """Where the heat map is drawn before it is renamed to `path`."""
    return path.with_name(path.stem + ".part.png")  # written first, then renamed: whole or absent


def _edges(values: list[float], single: float = 0.1) -> np.ndarray:
    """Cell edges [m] around sorted grid offsets (a single offset gets a cell `single` wide)."""
    v = np.array(sorted(values), float)
    if len(v) == 1:
        return np.array([v[0] - single / 2, v[0] + single / 2])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def write_heatmap(study: Study, path: Path) -> Path:
    """One panel per (setting, z, rotation): the x–y offsets coloured by the max axis error
    [deg], unreachable cells grey and crossed, passing cells circled, the best starred and
    the original placement framed.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize

    by_index = {r.index: r for r in study.rows}
    xs = sorted({p.offset[0] for p in study.placements})
    ys = sorted({p.offset[1] for p in study.placements})
    panels: dict[tuple, list[Placement]] = {}
    for p in study.placements:
        panels.setdefault((p.setting_name, p.offset[2], p.rotation_deg), []).append(p)
    keys = list(panels)
    rots = sorted({k[2] for k in keys})
    rows_of = list(dict.fromkeys(k[:2] for k in keys))  # (setting, z) in grid order
    errors = [r.axis_error_max_deg if r.screened == "solved" else r.bound_max_deg for r in study.rows if r.reachable]
    errors = [e for e in errors if e is not None]
    norm = Normalize(vmin=0.0, vmax=max(errors) if errors else 1.0)
    cmap = matplotlib.colormaps["viridis"]
    ncol, nrow = len(rots), len(rows_of)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol + 1.2, 3.0 * nrow + 0.8), squeeze=False,
                             constrained_layout=True)
    # an axis with a single offset gets cells as wide as the other axis' (the panels keep x and y to scale)
    xe, ye = _edges(xs, _spacing(ys)), _edges(ys, _spacing(xs))
    for (name, z, rot), members in panels.items():
        ax = axes[rows_of.index((name, z)), rots.index(rot)]
        grid_err = np.full((len(ys), len(xs)), np.nan)
        for p in members:
            r = by_index.get(p.index)
            i, j = ys.index(p.offset[1]), xs.index(p.offset[0])
            if r is not None and r.reachable:  # a screened row: its bound, below any trajectory's error
                grid_err[i, j] = r.axis_error_max_deg if r.screened == "solved" else r.bound_max_deg
        ax.set_facecolor("#d0d0d0")
        ax.pcolormesh(xe, ye, np.ma.masked_invalid(grid_err), cmap=cmap, norm=norm)
        for p in members:
            r = by_index.get(p.index)
            x, y = p.offset[0], p.offset[1]
            if r is None:
                ax.text(x, y, "?", ha="center", va="center", color="k")
            elif not r.reachable:
                ax.plot(x, y, "x", color="#707070", ms=8)
            elif r.passed:
                ax.plot(x, y, "o", mfc="none", mec="white", ms=11, mew=2)
            elif r.screened != "solved":
                ax.plot(x, y, "v", mfc="none", mec="white", ms=7, mew=1)
            if study.best is not None and p.index == study.best.index:
                ax.plot(x, y, "*", color="red", ms=14, mec="k")
            if p.is_original:
                i, j = ys.index(y), xs.index(x)
                ax.add_patch(plt.Rectangle((xe[j], ye[i]), xe[j + 1] - xe[j], ye[i + 1] - ye[i], fill=False,
                                           ec="red", lw=2))
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
        ax.set_aspect("equal")
        ax.set_xlabel("x offset [m]")
        ax.set_ylabel("y offset [m]")
        ax.set_title(", ".join(s for s in (name, f"z {z:+g} m" if len({k[1] for k in keys}) > 1 else "",
                                           f"rotated {rot:g}°") if s), fontsize=10)
    fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="max axis error [deg] (▽: its bound)",
                 shrink=0.8)
    passed, reach = len(study.passed), len(study.reachable)
    fig.suptitle(f"{len(study.rows)} placements: {reach} reachable, {passed} meet max axis error ≤ "
                 f"{study.threshold_deg:g}°\n○ meets, ▽ screened out (coloured by its bound), × unreachable, ★ best, "
                 "red frame: the task's own placement",
                 fontsize=10)
    part = heatmap_part(path)  # the writer may be stopped mid-way
    fig.savefig(part, dpi=110)
    plt.close(fig)
    os.replace(part, path)
    return path
