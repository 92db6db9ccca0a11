"""Simulator backends by name. Each one simulates N motions at once.

A backend is a function ``simulate(theta_init (N, 3), weights (N, 3, J), spec,
trajectories=False) -> dict`` returning at least the fields of
:data:`throwing.analytic.RESULT_FIELDS` (batch first).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from .errors import UserError
from .contract import FieldError, Request, backend_param, param, robot_param

BACKENDS = ("analytic", "mujoco")
#: The MuJoCo robot variants (:mod:`throwing.model` builds each; declared here, where nothing imports MuJoCo).
ROBOTS = ("ideal", "servo")
#: Bytes a simulation needs per motion, rounded up from the analytic backend's measured peak
#: (tracemalloc, 2,000 motions: 2.5 KB without trajectories, 38.8 KB with them).
BYTES_PER_MOTION = 4 * 1024
BYTES_PER_TRAJECTORY = 48 * 1024


def check_batch(n: int, trajectories: bool = False, what: str = "simulating"):
    """UserError (before allocating) when simulating n motions would not fit in memory."""
    from .fileio import check_memory

    per = BYTES_PER_TRAJECTORY if trajectories else BYTES_PER_MOTION
    check_memory(int(n) * per, f"{what} {n:,} motions" + (" with their trajectories" if trajectories else ""))


def get_backend(name: str, robot: str = "ideal", situation=None):
    """The simulate function of backend `name` ('analytic' or 'mujoco'); `robot` picks the
    MuJoCo robot ('ideal' or 'servo', see :mod:`throwing.servo`; the analytic backend has none).

    situation: where it has clutter (boxes, a ceiling, a basket), the MuJoCo backend simulates its
    solids as geoms (the ball collides with them, the arm's contacts with them are counted:
    ``arm_obstacle_contacts``, ``ball_obstacle_contact``); the analytic backend needs no scene
    (the clutter terms measure its throws, :mod:`throwing.objective`)."""
    if robot not in ROBOTS:
        raise UserError(f"unknown robot '{robot}' (choose from {', '.join(ROBOTS)})")
    if name == "analytic":
        from .analytic import simulate

        return simulate
    if name == "mujoco":
        from .mujoco_backend import simulate

        kw = {}
        if robot != "ideal":
            kw["robot"] = robot
        if situation is not None and getattr(situation, "has_clutter", False):
            kw["situation"] = situation
        return functools.partial(simulate, **kw) if kw else simulate
    raise UserError(f"unknown backend '{name}' (choose from {', '.join(BACKENDS)})")


def check_robot_applies(backend, robot):
    """A robot other than the ideal one only changes a MuJoCo simulation: refuse it where nothing
    would use it (the analytic backend alone), instead of ignoring it."""
    if robot not in (None, "ideal") and backend == "analytic":
        raise FieldError("robot", f"{robot} applies to the mujoco backend; the analytic one has no robot "
                                  "(use `backend` mujoco)")


@dataclass(frozen=True)
class SimulateRequest(Request):
    """A simulation of motions: where, on which robot, with or without the trajectories. Both ways in
    are one of these: ``throwing simulate`` (motions from a file, ``app.commands.simulate``) and the
    service's ``POST /simulate`` (one motion in the body, ``app.requests.MotionRequest``)."""

    backend: str = backend_param(doc="where the throws are simulated")
    robot: str = robot_param()
    trajectories: bool = param(False, "also return the full trajectories", "bool")

    def check(self):
        check_robot_applies(self.backend, self.robot)  # refused, not ignored
