"""How long and how large a run will be, said before any stage computes.

The cost grows with the number of waypoints: each is optimised, verified and written.
The per-waypoint figures are those of `tasks/bolt_pulling.yaml` (7-joint Panda) with
`trajectory.samples: 200000` on a 2-core machine: 173 s, 960 MB peak memory, 461 MB of
outputs. They are a floor: where the sweep misses, the global search and the whole-path
problem cost more.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcss_cli.core.setting import Resolved
from gcss_cli.errors import GcssError
from gcss_cli.task.path import path_keys
from gcss_cli.task.schema import Trajectory

SECONDS_PER_WAYPOINT = 173.0 / 200_000  # s, the sweep, verify and the outputs together
MEMORY_BASE_BYTES = 236e6  # the imported libraries and the arm, whatever the path
MEMORY_PER_WAYPOINT_BYTES = 3.6e3
OUTPUT_PER_WAYPOINT_BYTES = 2.3e3  # CSV, NPZ, recording and plots
# a run estimated above either needs the user's go-ahead (`--yes` or `solver.time_limit_s`)
LARGE_SECONDS = 60.0
LARGE_BYTES = 1e9


@dataclass(frozen=True)
class SizeEstimate:
    """What a run of `waypoints` is expected to cost, at least."""

    waypoints: int
    seconds: float  # [s]
    memory_bytes: float  # peak [B]
    output_bytes: float  # the output folder [B]

    @property
    def large(self) -> bool:
        """Minutes of computing or gigabytes of memory or outputs."""
        return (self.seconds > LARGE_SECONDS or self.memory_bytes > LARGE_BYTES
                or self.output_bytes > LARGE_BYTES)

    def text(self) -> str:
        """'200000 waypoints: at least ~2.9 min, ~0.96 GB of memory and ~0.46 GB of outputs'."""
        t = self.seconds
        when = f"{t / 3600:.2g} h" if t >= 3600 else f"{t / 60:.2g} min" if t >= 60 else f"{t:.2g} s"
        return (f"{self.waypoints} waypoints: at least ~{when} of computing, ~{self.memory_bytes / 1e9:.2g} GB "
                f"of memory and ~{self.output_bytes / 1e9:.2g} GB of outputs")


def size_estimate(res: Resolved) -> SizeEstimate:
    """The floor of a resolved task's cost (module docstring), from its number of waypoints."""
    n = res.path.n
    return SizeEstimate(n, n * SECONDS_PER_WAYPOINT, MEMORY_BASE_BYTES + n * MEMORY_PER_WAYPOINT_BYTES,
                        n * OUTPUT_PER_WAYPOINT_BYTES)


def check_size(res: Resolved, trajectory: Trajectory, go_ahead: bool) -> SizeEstimate:
    """The estimate; `GcssError` (exit 2, nothing computed) when the run is large and neither
    `go_ahead` (`--yes`) nor `solver.time_limit_s` says to proceed. `trajectory` is the task's
    section, for the key that sets the waypoint count.
    """
    est = size_estimate(res)
    if est.large and not go_ahead and res.solver.time_limit_s is None:
        raise GcssError(f"{est.text()} (estimated from {SECONDS_PER_WAYPOINT * 1e3:.2g} ms, "
                        f"{MEMORY_PER_WAYPOINT_BYTES / 1e3:.2g} kB of memory and "
                        f"{OUTPUT_PER_WAYPOINT_BYTES / 1e3:.2g} kB of outputs per waypoint); run again with --yes to "
                        f"go ahead, set solver.time_limit_s to bound the search, or give "
                        f"{path_keys(trajectory).fewer_samples}",
                        field="trajectory.file" if trajectory.type == "csv" else "trajectory.samples",
                        file=res.task_file)
    return est
