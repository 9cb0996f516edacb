"""Summarise `bench/compare.py --set stress --json ROWS`: the tasks this checkout loses
against the revision, and pass/fail counts, means and times by arm and by held set.

A task is lost when this checkout's run fails (a failed check, a timeout or an error) and
the revision's passes, or when this checkout's mean axis error is more than `--margin`
(0.1°) above the revision's. A loss counts as one only where the revision's trajectory
answers the task: it holds the position (within verify.max_position_error_m's default),
keeps every joint step within its bound, keeps the default scene's clearance (`clear`
in the rows: this checkout's checker on its joints, as a revision without a scene does not
check it) and, on a 3-D task along the motion, a distinct major axis (`distinct`, judged
the same way); the others are listed and counted apart ("lost to a flawed result").

Run: `.venv/bin/python bench/stress_summary.py ROWS [--margin 0.1] [--by held] [--copy-to DIR]`
prints markdown; `--copy-to` writes the YAML files of the lost and unfinished tasks there.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import yaml
from stress import _kind, kind_label  # bench/ is the script's folder


def done(run: dict | None) -> bool:
    """Whether a run finished with a report (not a timeout, not an error)."""
    return run is not None and "mean" in run


def passed(run: dict | None) -> bool:
    """Whether a run finished and passed every check of its own revision."""
    return done(run) and bool(run["passed"])  # type: ignore[index]


POSITION_TOL = 1e-4  # m: verify.max_position_error_m's default (the stress tasks keep it)
STEP_TOL = 1e-6  # relative slack on a joint step's bound for round-off


def flaws(run: dict) -> str:
    """What makes a finished run's trajectory no answer to the task, whatever its axis error:
    the held position missed, a joint step over its bound, the scene's clearance broken, no
    distinct major axis ('' when none)."""
    out = []
    if run["pos"] > POSITION_TOL:
        out.append(f"held position missed by {run['pos']:.2g} m")
    if run["step"] > 1 + STEP_TOL:
        out.append(f"a joint step {run['step']:.3g} × its bound")
    if run.get("clear") is False:
        out.append("not clear of the scene")
    if run.get("distinct") is False:
        out.append("no distinct major axis (λ1/λ2 below verify.min_major_ratio)")
    return ", ".join(out)


def lost(row: dict, margin: float) -> str:
    """Why this checkout loses the task ('' when it does not); a loss against a revision's
    trajectory with `flaws` says them in brackets."""
    new, old = row["new"], row["old"]
    if not done(old):
        return ""
    why = ""
    if passed(old) and not passed(new):
        why = "fails where the revision passes"
    elif done(new) and new["mean"] > old["mean"] + margin:
        why = f"mean {new['mean'] - old['mean']:.2f}° above"
    if why and flaws(old):
        why += f" (the revision's trajectory: {flaws(old)})"
    return why


def fair_loss(row: dict, margin: float) -> bool:
    """A loss against a revision's trajectory that holds the pose, steps and clearance."""
    return bool(lost(row, margin)) and not flaws(row["old"])


def _num(run: dict | None, key: str, fmt: str) -> str:
    if run is None:
        return "–"
    if "timeout" in run:
        return "timeout"
    if "error" in run:
        return "error"
    return format(run[key], fmt)


def losses(rows: list[dict], margin: float) -> str:
    """Markdown list of the lost tasks with both revisions' numbers."""
    out = []
    for r in rows:
        why = lost(r, margin)
        if why:
            n, o = r["new"], r["old"]
            out.append(f"- `{r['task']}.yaml` ({kind_label(r['spec'])}): {why}; mean new {_num(n, 'mean', '.3f')}° / "
                       f"revision {_num(o, 'mean', '.3f')}°, max {_num(n, 'max', '.3g')}° / {_num(o, 'max', '.3g')}°, "
                       f"passed {passed(n)} / {passed(o)}")
    return "\n".join(out) or "- none"


def unfinished(rows: list[dict]) -> str:
    """Markdown list of the tasks this checkout did not finish (timeout or error)."""
    out = [f"- `{r['task']}.yaml` ({kind_label(r['spec'])}): {_num(r['new'], 'mean', '.3f')} after "
           f"{r['new']['wall_s']:.0f} s; the revision: mean {_num(r['old'], 'mean', '.3f')}°, passed {passed(r['old'])}, "
           f"held position error {_num(r['old'], 'pos', '.2g')} m"
           for r in rows if not done(r["new"])]
    return "\n".join(out) or "- none"


def _mean(values: list[float], fmt: str) -> str:
    return format(float(np.mean(values)), fmt) if values else "–"


def _group(rows: list[dict], margin: float, label: str) -> str:
    new_pass = sum(passed(r["new"]) for r in rows)
    old_pass = sum(passed(r["old"]) for r in rows)
    new_out = sum(not done(r["new"]) for r in rows)
    old_out = sum(not done(r["old"]) for r in rows)
    worse = sum(fair_loss(r, margin) for r in rows)
    flawed = sum(bool(lost(r, margin)) for r in rows) - worse
    both = [r for r in rows if done(r["new"]) and done(r["old"])]
    mean = [_mean([r[side]["mean"] for r in both], ".2f") for side in ("new", "old")]
    ms = [_mean([r[side]["opt_ms_wp"] for r in both], ".0f") for side in ("new", "old")]
    return (f"| {label} | {len(rows)} | {new_pass} / {old_pass} | {new_out} / {old_out} | {worse} + {flawed} | "
            f"{mean[0]} / {mean[1]} | {ms[0]} / {ms[1]} |")


def table(rows: list[dict], margin: float, by: tuple[str, ...] = ("arm", "held")) -> str:
    """Markdown table: counts per value of each factor in `by` (keys of a task's kind:
    arm, held, space, mode, timed, shape, kj) and over all tasks."""
    head = ("| tasks | count | passed new / revision | timeout or error new / revision | lost + lost to a flawed result | "
            "mean axis error new / revision [deg] | optimise ms/waypoint new / revision |\n"
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    lines = [head]
    for key in by:
        for value in sorted({_kind(r["spec"])[key] for r in rows}):
            group = [r for r in rows if _kind(r["spec"])[key] == value]
            lines.append(_group(group, margin, f"{key} {value}"))
    lines.append(_group(rows, margin, "**all**"))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rows", type=Path)
    ap.add_argument("--margin", type=float, default=0.1, help="deg: a mean this far above the revision's is lost")
    ap.add_argument("--by", action="append", default=None,
                    help="break the table down by this factor (arm, held, space, mode, timed, shape, kj; repeatable; "
                         "default arm and held)")
    ap.add_argument("--copy-to", type=Path, default=None, help="write the lost and unfinished tasks' YAML files here")
    a = ap.parse_args()
    rows = [r for r in json.loads(a.rows.read_text()) if r["old"] is not None]
    print(table(rows, a.margin, tuple(a.by or ("arm", "held"))))
    print(f"\nThe tasks lost ({len(rows)} compared):\n")
    print(losses(rows, a.margin))
    print("\nThis checkout did not finish (timeout or error):\n")
    print(unfinished(rows))
    if a.copy_to:
        a.copy_to.mkdir(parents=True, exist_ok=True)
        for r in rows:
            if lost(r, a.margin) or not done(r["new"]):
                text = f"# {kind_label(r['spec'])}\n" + yaml.safe_dump(r["spec"], sort_keys=False)
                (a.copy_to / f"{r['task']}.yaml").write_text(text)


if __name__ == "__main__":
    main()
