"""The service's typed requests (``POST /plan``, ``POST /simulate``) and its rules for a situation.

:class:`PlanRequest` is ``throwing search``'s request (:class:`search.requests.SearchRequest`)
with the service's limits; :class:`MotionRequest` is ``throwing simulate``'s request
(:class:`throwing.backends.SimulateRequest`) for one motion in the body. Both check
themselves (``validated()``) and raise :class:`throwing.contract.FieldError` naming the field.
No HTTP in here: the worker processes take these requests as they are."""

from dataclasses import dataclass

from search.requests import SearchRequest
from throwing.backends import SimulateRequest, check_robot_applies
from throwing.contract import FieldError, param
from throwing.errors import UserError

from .echo import short

#: Largest budget (simulated motions) of one /plan; the time limit bounds it too.
MAX_PLAN_EVALUATIONS = 200_000
#: Largest population of one /plan, and most restarts.
MAX_PLAN_POPSIZE = 4096
MAX_PLAN_RESTARTS = 4
#: Largest population of a /plan on the MuJoCo backend: the time limit is checked between CMA-ES
#: updates, and one MuJoCo throw among solids takes 4-18 ms on the 2-core machine (quiet - loaded), so an
#: update of 4,096 took 16-70 s; of 128, 0.5-2.3 s.
MAX_MUJOCO_POPSIZE = 128
#: Longest situation description [characters] the service takes (and so echoes in an answer).
MAX_DESCRIPTION = 2000


def _utf8(text: str) -> bool:
    """Whether `text` can be written as UTF-8 (no lone surrogate, as JSON's "\\ud800" gives)."""
    try:
        text.encode("utf-8")
        return True
    except UnicodeEncodeError:
        return False


@dataclass(frozen=True)
class PlanRequest(SearchRequest):
    """``POST /plan``: a search, with the service's limits. ``situation`` is a dict of the TOML keys
    (boxes as a list under ``box``) or the name of a built-in; never a path. ``checkpoint`` is a
    shipped name."""

    verify: bool = param(False, "also draw the throw as MuJoCo simulates it (trajectory_mujoco); MuJoCo's verdict "
                                "(clean_on_mujoco, mujoco) is in every answer", "bool")
    trajectories: bool = param(True, "include the arm's and the ball's trajectories for drawing", "bool",
                               cli=False)

    def check(self):
        super().check()
        check_situation_value(self.situation)
        if self.checkpoint is not None:
            from training.generators import shipped_names

            if self.checkpoint not in shipped_names():
                self.fail("checkpoint", f"'{self.checkpoint[:60]}' is not a shipped generator "
                                        f"({', '.join(shipped_names())})")
        if self.popsize > MAX_PLAN_POPSIZE:
            self.fail("popsize", f"must be <= {MAX_PLAN_POPSIZE} here, got {self.popsize}")
        if self.backend == "mujoco" and self.popsize > MAX_MUJOCO_POPSIZE:
            self.fail("popsize", f"must be <= {MAX_MUJOCO_POPSIZE} on the mujoco backend here (one update of "
                                 f"{self.popsize} MuJoCo throws would overrun the time limit), got {self.popsize}")
        if self.restarts > MAX_PLAN_RESTARTS:
            self.fail("restarts", f"must be <= {MAX_PLAN_RESTARTS} here, got {self.restarts}")
        budget = self.budget if self.budget is not None else self.max_updates * self.popsize
        if budget > MAX_PLAN_EVALUATIONS:
            self.fail("budget" if self.budget is not None else "max_updates",
                      f"gives {budget:,} evaluations, more than this service's {MAX_PLAN_EVALUATIONS:,}")
        check_robot_applies(self.backend, self.robot)  # as `throwing simulate --robot servo`: refused


@dataclass(frozen=True)
class MotionRequest(SimulateRequest):
    """``POST /simulate``: one motion on one backend."""

    trajectories: bool = param(True, "include the trajectories for drawing", "bool")
    theta_init: object = param(None, "initial joint angles [rad], 3 numbers", "any")
    weights: object = param(None, "primitive weights [rad], 3 lists of n_primitives numbers", "any")
    situation: object = param(None, "optional: a situation (object or built-in name) whose objective to report; "
                                    "on MuJoCo its solids are in the scene", "any", optional=True)
    target: float | None = param(None, "optional: the target of the situation's objective [m]", "float",
                                 optional=True)

    def check(self):
        from throwing.errors import check_motion_array
        from throwing.spec import DEFAULT_SPEC

        # the simulators' own rule for a motion's numbers (real and finite), and JSON's: true/false is no number
        for name, shape in (("theta_init", (DEFAULT_SPEC.n_joints,)),
                            ("weights", (DEFAULT_SPEC.n_joints, DEFAULT_SPEC.n_primitives))):
            try:
                check_motion_array(getattr(self, name), "it", shape)
            except UserError as e:
                self.fail(name, str(e).removeprefix("it "))
            if _holds_bool(getattr(self, name)):
                self.fail(name, "must hold numbers, got true or false")
        super().check()  # the robot rule of `throwing simulate`
        if self.situation is not None:
            check_situation_value(self.situation)
            if self.target is None and situation_of(self.situation).default_target is None:
                self.fail("target", "is required with a situation (except one with a basket)")


def _holds_bool(value) -> bool:
    """Whether a (nested) list holds true or false (numpy would read them as 1 and 0)."""
    todo = [value]
    while todo:
        v = todo.pop()
        if isinstance(v, bool):
            return True
        if isinstance(v, (list, tuple)):
            todo.extend(v)
    return False


def check_situation_value(value):
    """The service's rule for a ``situation``: a built-in or battery name (never a path: names
    are checked against the list, nothing is opened), an object of situation keys (whose
    description is at most :data:`MAX_DESCRIPTION` characters of valid Unicode), or a Situation
    already parsed from one; FieldError otherwise."""
    from throwing.situation import Situation, named

    if isinstance(value, str):
        if value not in named():
            raise FieldError("situation", f"'{value[:60]}' is not a built-in situation (see GET /situations); "
                                          "send the situation's keys as an object")
    elif isinstance(value, dict):
        check_description(value.get("description"))
    elif not isinstance(value, Situation):
        raise FieldError("situation", "must be an object of situation keys or a built-in name")


def check_description(text, field="situation"):
    """A situation's description, as the service takes it: at most :data:`MAX_DESCRIPTION` characters,
    writable as UTF-8 (its TOML file, the plans' archive)."""
    if not isinstance(text, str):
        return  # not a string: the situation's own check names it
    if len(text) > MAX_DESCRIPTION:
        raise FieldError(field, f"description is {len(text):,} characters; this service takes at most "
                                f"{MAX_DESCRIPTION:,}")
    if not _utf8(text):
        raise FieldError(field, "description holds a lone surrogate (U+D800-U+DFFF), which no UTF-8 text can hold")


def situation_of(value):
    """The Situation of a value that passed :func:`check_situation_value`."""
    from search.requests import situation_of as parse

    check_situation_value(value)
    return parse(value)


def situation_from_toml(text: str):
    """The Situation of a TOML file's text (``POST /import/situation``); FieldError naming ``toml``."""
    from throwing.situation import from_dict, parse_toml

    try:
        d = parse_toml(text, "the TOML")
    except UserError as e:
        raise FieldError("toml", short(e)) from None
    d.setdefault("name", "custom")
    try:
        s = from_dict(d, where="situation")
    except UserError as e:
        raise FieldError("toml", str(e)) from None
    check_description(s.description, "toml")
    return s
