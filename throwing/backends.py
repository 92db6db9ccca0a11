"""Simulator backends by name. Each one simulates N motions at once.

A backend is a function ``simulate(theta_init (N, 3), weights (N, 3, J), spec,
trajectories=False) -> dict`` returning at least the fields of
:data:`throwing.analytic.RESULT_FIELDS` (batch first).
"""

from __future__ import annotations

from .errors import UserError

BACKENDS = ("analytic", "mujoco")


def get_backend(name: str):
    """The simulate function of backend `name` ('analytic' or 'mujoco')."""
    if name == "analytic":
        from .analytic import simulate

        return simulate
    if name == "mujoco":
        from .mujoco_backend import simulate

        return simulate
    raise UserError(f"unknown backend '{name}' (choose from {', '.join(BACKENDS)})")
