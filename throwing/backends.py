"""Simulator backends by name. Each one simulates N motions at once.

A backend is a function ``simulate(theta_init (N, 3), weights (N, 3, J), spec,
trajectories=False) -> dict`` returning at least the fields of
:data:`throwing.analytic.RESULT_FIELDS` (batch first).
"""

from __future__ import annotations

from .errors import UserError

BACKENDS = ("analytic", "mujoco")
#: Bytes a simulation needs per motion, rounded up from the analytic backend's measured peak
#: (tracemalloc, 2,000 motions: 2.5 KB without trajectories, 38.8 KB with them).
BYTES_PER_MOTION = 4 * 1024
BYTES_PER_TRAJECTORY = 48 * 1024


def check_batch(n: int, trajectories: bool = False, what: str = "simulating"):
    """UserError (before allocating) when simulating n motions would not fit in memory."""
    from .fileio import check_memory

    per = BYTES_PER_TRAJECTORY if trajectories else BYTES_PER_MOTION
    check_memory(int(n) * per, f"{what} {n:,} motions" + (" with their trajectories" if trajectories else ""))


def get_backend(name: str):
    """The simulate function of backend `name` ('analytic' or 'mujoco')."""
    if name == "analytic":
        from .analytic import simulate

        return simulate
    if name == "mujoco":
        from .mujoco_backend import simulate

        return simulate
    raise UserError(f"unknown backend '{name}' (choose from {', '.join(BACKENDS)})")
