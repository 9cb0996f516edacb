"""The rows of a placement study: one `PlacementResult` per placement, their cells in
placements.csv, reading them back (to resume) and the best of them.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

from gcss_cli.errors import OutputError

COLUMNS = ["index", "setting", "x_m", "y_m", "z_m", "rotation_deg", "reachable", "passed", "axis_error_max_deg",
           "axis_error_mean_deg", "beta_mean", "bound_max_deg", "bound_mean_deg", "failed_checks", "note", "screened",
           "seconds"]
# what a placement got: its baseline IK failed; its bound shows it cannot pass (and some placement
# passes); its bound is above the best placement's max error (and none passes); a full solve
OUTCOMES = ("unreachable", "bound_fails", "dominated", "solved")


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
        """The row's cells in COLUMNS' order; numbers as their shortest exact text, None as ""."""
        def num(v: float | None) -> str:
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

        def num(key: str) -> float | None:
            return None if c[key] == "" else float(c[key])

        def flag(key: str) -> bool:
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


def best_of(rows: list[PlacementResult]) -> PlacementResult | None:
    """The best row solved in full: passing first, then the smallest max and mean axis error,
    then the lowest index (so ties do not depend on the order rows arrived in).
    """
    ok = [r for r in rows if r.reachable and r.screened == "solved"]
    return min(ok, key=lambda r: (not r.passed, r.axis_error_max_deg, r.axis_error_mean_deg, r.index), default=None)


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
