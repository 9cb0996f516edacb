"""Screen, then solve: the order in which a study's placements are computed on Dask.

Every placement is screened first (`study.screen`: reachability, then a lower bound on
every trajectory's max axis error). Then

* a placement that could pass (its bound does not show a miss) is solved in full, the
  lowest cheap estimate first, so the best placement is found early;
* a placement that cannot pass waits: once any placement passes, it cannot be the best
  either (`bound_fails`); while none passes, it is solved in full after every placement
  that could pass, the lowest bound first, unless its bound is above the max axis error of
  a placement solved in full (`dominated`: its trajectories are all worse).

Which tasks run first is Dask's scheduling by priority (screens, then the full solves in
that order); this module only decides what to submit and what each row says. A row is
streamed once it is final: a `bound_fails` row once a placement passes, a waiting
placement's in bound order. The outcome of every row depends only on the placements'
tasks, not on the number of workers or the order results arrive in: a waiting placement is
`dominated` exactly when its bound is above the final best placement's max axis error
(`outcome`), whether or not it was solved meanwhile.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gcss_cli.study.grid import Placement
from gcss_cli.study.place import solve_placement
from gcss_cli.study.rows import PlacementResult, best_of
from gcss_cli.study.screen import Screen, screen_placement

SCREEN_PRIORITY = 1_000_000  # Dask priorities: higher runs first; screens before every full solve
WAITING_PRIORITY = -1_000_000  # the placements that cannot pass, after every one that could


def outcome(screen: Screen, threshold_deg: float, best: PlacementResult | None) -> str:
    """What a screened placement gets (one of `rows.OUTCOMES`), given the best row solved
    in full (`rows.best_of`) once every placement that could pass has been: a row of its own
    ('solved') unless it is unreachable, or its bound exceeds `threshold_deg` [deg] and some
    placement passes ('bound_fails'), or its bound exceeds the best's max axis error
    ('dominated').
    """
    if not screen.reachable:
        return "unreachable"
    if screen.could_pass(threshold_deg) or best is None:
        return "solved"
    assert screen.bound_deg is not None and best.axis_error_max_deg is not None
    if best.passed:
        return "bound_fails"
    return "dominated" if screen.bound_deg > best.axis_error_max_deg else "solved"


def screened_row(p: Placement, s: Screen, got: str, threshold_deg: float) -> PlacementResult:
    """The row of a placement that got no full solve (`got`: unreachable, bound_fails or
    dominated).
    """
    row = PlacementResult(index=p.index, setting=p.setting_name, offset=p.offset, rotation_deg=p.rotation_deg,
                          reachable=s.reachable, passed=False, screened=got, seconds=s.seconds)
    if not s.reachable:
        row.note = s.note
        return row
    assert s.bound_deg is not None
    row.bound_max_deg = s.bound_deg
    row.note = (f"waypoint {s.waypoint} alone reaches no better than {s.bound_deg:.4g}° (threshold "
                f"{threshold_deg:g}°" + (", and more than the best placement's max error)" if got == "dominated" else ")"))
    return row


@dataclass
class Dispatch:
    """The state of one study's screens and full solves on a Dask client (see the module's
    docstring). `emit(row)` receives every final row; `kept` are rows of an earlier run.
    """

    client: Any
    placements: list[Placement]
    tasks: list[dict[str, Any]]
    base_dir: str
    key: str  # prefix of the Dask keys
    threshold_deg: float
    emit: Callable[[PlacementResult], None]
    kept: list[PlacementResult] = field(default_factory=list)
    screen: bool = True  # False: every placement solved in full (the screen's reference)
    _screens: dict[int, Screen] = field(default_factory=dict)
    _solved: list[PlacementResult] = field(default_factory=list)  # rows solved in full, kept ones too
    _waiting: list[Screen] = field(default_factory=list)  # cannot pass, no placement passes yet
    _waiting_rows: dict[int, PlacementResult] = field(default_factory=dict)  # their full solves
    _futures: dict[str, tuple[str, int, Any]] = field(default_factory=dict)  # key → (kind, index, future)
    _outstanding: int = 0  # screens and full solves of placements that could pass, not yet back
    _pool_started: bool = False
    _done: Any = None  # the Dask `as_completed` of every future submitted

    def run(self, todo: list[int]) -> None:
        """Compute the placements `todo` (indices) and emit their rows."""
        from dask.distributed import as_completed

        self._solved = [r for r in self.kept if r.screened == "solved"]
        self._done = as_completed()  # type: ignore[no-untyped-call]
        for i in todo:
            if self.screen:
                self._submit("screen", i, screen_placement, (i, self.tasks[i], self.base_dir), SCREEN_PRIORITY)
            else:
                self._submit("solve", i, solve_placement, (self.placements[i], self.tasks[i], self.base_dir), 0)
        for fut in self._done:
            kind, i, _ = self._futures.pop(fut.key)
            if fut.status == "cancelled":
                continue
            if kind == "screen":
                self._outstanding -= 1
                self._screened(fut.result())
            elif kind == "solve":
                self._outstanding -= 1
                self._full(i, fut.result())
            else:
                self._waiting_rows[i] = self._as_solved(i, fut.result())
                self._settle()
            if not self._outstanding and self._waiting and not self._pool_started:
                self._start_waiting()
        self._settle()

    def _submit(self, kind: str, i: int, fn: Callable[..., Any], args: tuple[Any, ...], priority: float) -> None:
        fut = self.client.submit(fn, *args, key=f"gcss-{kind}-{self.key}-{i}", pure=False, priority=priority)
        self._futures[fut.key] = (kind, i, fut)
        self._outstanding += int(kind != "waiting")
        self._done.add(fut)

    def _best(self) -> PlacementResult | None:
        return best_of(self._solved)

    def _screened(self, s: Screen) -> None:
        self._screens[s.index] = s
        p = self.placements[s.index]
        if not s.reachable:
            self.emit(screened_row(p, s, "unreachable", self.threshold_deg))
        elif s.could_pass(self.threshold_deg):  # the lowest estimate first: the best is found early
            self._submit("solve", s.index, solve_placement, (p, self.tasks[s.index], self.base_dir),
                         -min(s.estimate_deg, 180.0))
        elif any(r.passed for r in self._solved):
            self.emit(screened_row(p, s, "bound_fails", self.threshold_deg))
        else:
            self._waiting.append(s)

    def _as_solved(self, i: int, row: PlacementResult) -> PlacementResult:
        s = self._screens.get(i)
        if s is not None:
            row.seconds += s.seconds
        if row.reachable:
            row.screened = "solved"
        return row

    def _full(self, i: int, row: PlacementResult) -> None:
        row = self._as_solved(i, row)
        self._solved.append(row)
        self.emit(row)
        if row.passed and self._waiting:  # none of them can be the best now
            for s in sorted(self._waiting, key=lambda s: s.index):
                self.emit(screened_row(self.placements[s.index], s, "bound_fails", self.threshold_deg))
            self._waiting = []

    def _start_waiting(self) -> None:
        """Every placement that could pass is solved and none passes: the others in full, the
        lowest bound first (each's bound is below its every trajectory's error, so the one
        with the lowest is the likeliest best).
        """
        self._pool_started = True
        self._waiting.sort(key=lambda s: (s.bound_deg, s.index))
        for s in self._waiting:
            p = self.placements[s.index]
            assert s.bound_deg is not None
            self._submit("waiting", s.index, solve_placement, (p, self.tasks[s.index], self.base_dir),
                         WAITING_PRIORITY - s.bound_deg)
        self._settle()

    def _settle(self) -> None:
        """Emit the waiting placements whose outcome is final, in bound order: a later one's
        trajectories are all above its bound, so they cannot dominate an earlier one. Cancel
        the full solves of those dominated already (the best's max axis error only falls).
        """
        if not self._pool_started:
            return
        best = self._best()
        while self._waiting:
            s = self._waiting[0]
            got = outcome(s, self.threshold_deg, best)
            if got == "solved" and s.index not in self._waiting_rows:
                break
            self._waiting.pop(0)
            if got == "solved":
                row = self._waiting_rows.pop(s.index)
                self._solved.append(row)
                self.emit(row)
                best = self._best()
            else:
                self.emit(screened_row(self.placements[s.index], s, got, self.threshold_deg))
        dominated = [f for kind, i, f in self._futures.values() if kind == "waiting"
                     and outcome(self._screens[i], self.threshold_deg, best) != "solved"]
        if dominated:
            self.client.cancel(dominated)
