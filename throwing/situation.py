"""Situations: the constraints of a new scene, read from TOML files. One type, read by the
objective (:mod:`throwing.objective`), the MuJoCo model (solids become geoms), the renderer, the
environments, the batteries and the service.

Flat keys (all optional) bind the arm only, as in the paper: name, description,
joint_angle_weight (default 10), velocity_max [3] (rad/s, symmetric), floor_min_height (m),
behind_x_min (m), front_x_max (m), landing_tolerance (m), targets [m] (the batteries' targets;
search ignores it). The paper's l2 "obstacle" (front_x_max) limits the arm's range; it is no solid.

Clutter (solids that bind the arm *and* the ball; geometry in :mod:`throwing.geometry`):

- ``[[box]]`` with ``x = [x0, x1]`` and ``z = [z0, z1]`` [m]: a solid box in the arm's plane. Neither
  the arm (its links as capsules of ``link_radius``, and the bowl) nor the ball (a disc of
  ``ball_radius``, in the bowl and along its flight until it lands) may touch it.
- ``ceiling_z`` [m]: nothing of the arm or the ball goes above it.
- ``[basket]`` with ``x = [x0, x1]`` (the walls' centre lines) and ``height`` [m]: two thin walls
  (``basket_wall`` thick); the ball must pass above the near wall and land between the walls without
  touching either. It replaces ``landing_tolerance``; the generator's condition is the basket's
  centre unless a target is given.
Unknown keys and wrong types are errors naming the key, and so are values that are nonsense
(a negative weight or tolerance, a non-positive speed limit) or a situation impossible on its face
for the task spec (:func:`impossibility`: walls crossing, a wall or a floor the elbow cannot
clear, speed limits that freeze the arm); such a situation is refused before any search.
Built-in situations live in ``throwing/situations/*.toml``; the coverage battery's extra ones in
``throwing/situations/battery/*.toml`` (loaded as ``battery/NAME``); the clutter battery's in
``throwing/situations/clutter/*.toml`` (loaded as ``clutter/NAME``). The battery's cells
(``throwing.cells.battery_cells``) are (situation, target) for every situation file, built-in
or battery, with a ``targets`` key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC

#: Most boxes one situation may hold (bounds the work of every term; the envs observe 4).
MAX_BOXES = 16
#: Most ``targets`` of a situation (a battery cell's targets; the batteries use 1-4).
MAX_TARGETS = 100
#: Characters a situation's name may use: it becomes a part of file paths (suite runs, reports).
NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.+")

BUILTIN_DIR = Path(__file__).parent / "situations"
#: The coverage battery's situations (beside the built-ins), loaded by the name ``battery/NAME``.
BATTERY_DIR = BUILTIN_DIR / "battery"
#: The clutter battery's situations (solids, ceilings, baskets), loaded by the name ``clutter/NAME``.
CLUTTER_DIR = BUILTIN_DIR / "clutter"


#: Every coordinate of a room (boxes, basket, ceiling) lies within this distance of the origin [m]
#: (the shoulder is at (0, 0.9) m, the targets at most 1.4 m away): both simulators model every
#: accepted room (MuJoCo's geoms, the renderer's picture, the flight's time window).
WORKSPACE = 10.0
#: The thinnest a box (or a basket's inside) may be in x and in z [m].
MIN_SOLID_SIZE = 0.001
#: Slack of the size rules [m]: 1.501 - 1.5 is 0.000999999... in floating point, yet 1 mm as written.
_SIZE_SLACK = 1e-9


def _shown(value) -> str:
    """`value` for a one-line message: short, and an integer too long to print (Python refuses more
    than 4,300 digits) by its size."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value).bit_length() > 64:
        return f"an integer of about {int(abs(value).bit_length() * math.log10(2)) + 1} digits"
    text = repr(value) if isinstance(value, str) else str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _finite(name, value) -> float:
    """`value` as a float: a real number (not a bool), finite (an integer beyond the floats is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{name} must be a number, got {type(value).__name__}")
    try:
        v = float(value)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v):
        raise UserError(f"{name} must be finite, got {_shown(value)}")
    return v


def _in_workspace(name, value) -> float:
    v = _finite(name, value)
    if abs(v) > WORKSPACE:
        raise UserError(f"{name} = {v:g} m is outside the workspace (within {WORKSPACE:g} m of the origin)")
    return v


@dataclass(frozen=True)
class Box:
    """A solid axis-aligned box in the arm's x-z plane [m]: x0 < x1, z0 < z1, each side at least
    :data:`MIN_SOLID_SIZE`, inside :data:`WORKSPACE` (checked on construction: UserError)."""

    x0: float
    x1: float
    z0: float
    z1: float

    def __post_init__(self):
        for k in ("x0", "x1", "z0", "z1"):
            object.__setattr__(self, k, _in_workspace(f"box.{k}", getattr(self, k)))
        if self.x1 - self.x0 < MIN_SOLID_SIZE - _SIZE_SLACK or self.z1 - self.z0 < MIN_SOLID_SIZE - _SIZE_SLACK:
            raise UserError(f"a box must be at least {MIN_SOLID_SIZE * 1000:g} mm in x and z, got x = [{self.x0}, "
                            f"{self.x1}], z = [{self.z0}, {self.z1}]")

    def to_dict(self) -> dict:
        return {"x": [self.x0, self.x1], "z": [self.z0, self.z1]}

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x0, self.x1, self.z0, self.z1)


@dataclass(frozen=True)
class Basket:
    """Two thin walls centred at x0 and x1 [m], ``height`` tall, standing on the floor (x0 < x1,
    height > 0, inside :data:`WORKSPACE`; checked on construction)."""

    x0: float
    x1: float
    height: float

    def __post_init__(self):
        for k in ("x0", "x1", "height"):
            object.__setattr__(self, k, _in_workspace(f"basket.{k}", getattr(self, k)))
        if self.height < MIN_SOLID_SIZE - _SIZE_SLACK:
            raise UserError(f"a basket's walls must be at least {MIN_SOLID_SIZE * 1000:g} mm tall, "
                            f"got height {self.height}")
        if self.x1 - self.x0 < MIN_SOLID_SIZE - _SIZE_SLACK:  # two numbers compared: a rule beyond the OpenAPI schema
            raise UserError(f"a basket's walls (x = [{self.x0}, {self.x1}]) leave no room for the ball: x0 must lie "
                            f"at least {MIN_SOLID_SIZE * 1000:g} mm below x1")

    @property
    def centre(self) -> float:
        return (self.x0 + self.x1) / 2

    def to_dict(self) -> dict:
        return {"x": [self.x0, self.x1], "height": self.height}


@dataclass(frozen=True)
class Situation:
    """Objective terms of a situation; None disables a term."""

    name: str = "custom"
    """Short identifier."""
    description: str = ""
    """One line for humans."""
    joint_angle_weight: float = 10.0
    """Weight of l_x, the hinge penalty on joint angles outside Table I."""
    velocity_max: tuple[float, float, float] | None = None
    """l_xdot: hinge penalty on joint speeds above these [rad/s]."""
    floor_min_height: float | None = None
    """l_flr: penalty on elbow, wrist or tip below this height [m]."""
    behind_x_min: float | None = None
    """l_lim1: penalty on elbow, wrist or tip with x below this [m] (a wall behind)."""
    front_x_max: float | None = None
    """l_lim2: penalty on elbow, wrist or tip with x above this [m] (an obstacle in front)."""
    landing_tolerance: float | None = None
    """The landing window's half-width [m]: adds max(|landing - target| - tolerance, 0) once per motion.
    Unset, the window is :data:`DEFAULT_LANDING_TOLERANCE` (3 cm) wide on each side, unless
    ``target_role`` is ``"condition"``."""
    target_role: str = "window"
    """What the target is: ``"window"`` (the default: the landing must lie within ``landing_tolerance``
    of the target, or inside the basket) or ``"condition"`` (the paper's literal objective: no landing
    term, the target only conditions the generator; the paper's l1 and l2 say so)."""
    targets: tuple[float, ...] | None = None
    """The targets [m] the coverage battery tries this situation at; search ignores it."""
    box: tuple[Box, ...] = ()
    """Solid boxes ``[[box]]`` that neither the arm nor the ball may touch."""
    ceiling_z: float | None = None
    """Height [m] that nothing of the arm or the ball may go above."""
    basket: Basket | None = None
    """``[basket]``: the ball must land between its walls without touching them (replaces
    ``landing_tolerance``)."""

    def __post_init__(self):
        _check(self)

    def to_dict(self) -> dict:
        """Every field, TOML / JSON shaped (None where unset; ``box`` a list of tables): what
        :func:`from_dict` reads back once the Nones are dropped (:meth:`to_toml_dict`)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "box":
                v = [b.to_dict() for b in v]
            elif f.name == "basket":
                v = None if v is None else v.to_dict()
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out

    def to_toml_dict(self) -> dict:
        """:meth:`to_dict` without the unset keys: a TOML file's (or a service body's) contents."""
        return {k: v for k, v in self.to_dict().items()
                if v is not None and v != [] and not (k == "target_role" and v == "window")}

    def to_toml(self) -> str:
        """The situation as a TOML file that :func:`load` reads back to an equal Situation."""
        return to_toml(self.to_toml_dict())

    @property
    def has_clutter(self) -> bool:
        """Whether it has solids or a ceiling (terms on the ball's flight, MuJoCo geoms)."""
        return bool(self.box) or self.ceiling_z is not None or self.basket is not None

    @property
    def tolerance(self) -> float | None:
        """The half-width [m] of the landing term, or None where there is none (a basket's window is
        its inside; ``target_role = "condition"`` has no window)."""
        if self.target_role == "condition" or self.basket is not None:
            return None
        return DEFAULT_LANDING_TOLERANCE if self.landing_tolerance is None else float(self.landing_tolerance)

    def window(self, target, spec=DEFAULT_SPEC) -> tuple[float, float] | None:
        """The landing window [m] asked for at `target`: (lo, hi), or None for the paper's literal
        objective (``target_role = "condition"``). A basket's window is its inside."""
        if self.basket is not None:
            from .geometry import basket_inside

            return basket_inside(self.basket, spec)
        tol = self.tolerance
        return None if tol is None else (float(target) - tol, float(target) + tol)

    def window_dict(self, target, spec=DEFAULT_SPEC) -> dict:
        """The window as JSON for answers and reports: {role, kind, tolerance, lo, hi}; kind is
        ``tolerance``, ``basket`` or ``none``."""
        w = self.window(target, spec)
        kind = "basket" if self.basket is not None else "none" if w is None else "tolerance"
        return {"role": self.target_role, "kind": kind, "tolerance": self.tolerance,
                "lo": None if w is None else round(w[0], 9), "hi": None if w is None else round(w[1], 9)}

    def without_landing(self) -> "Situation":
        """The same situation without its landing term (what stored throws are ranked by before their
        landing is looked at); a basket keeps its walls and its window."""
        return dataclasses.replace(self, landing_tolerance=None, target_role="condition") if self.basket is None \
            else self

    @property
    def default_target(self) -> float | None:
        """The generator's condition when none is given: the basket's centre (else None)."""
        return None if self.basket is None else self.basket.centre

    @classmethod
    def of(cls, s) -> "Situation | None":
        """Coerce None, a Situation, a flat dict (checked by :func:`from_dict`) or a built-in name /
        TOML path (:func:`load`) to a Situation (None stays None)."""
        if s is None or isinstance(s, cls):
            return s
        if isinstance(s, dict):
            return from_dict(s)
        if isinstance(s, (str, Path)):
            return load(s)
        raise UserError(f"a situation must be a name, a TOML path, a dict or a Situation, "
                        f"got {type(s).__name__}")

    def has_geometry(self) -> bool:
        """Whether it has a wall, a floor limit, a solid or a ceiling to draw."""
        return bool(self.constraint_lines()) or self.has_clutter

    def constraint_lines(self) -> dict:
        """The geometric limits for drawing: {behind_x_min, front_x_max, floor_min_height}."""
        return {k: getattr(self, k) for k in ("behind_x_min", "front_x_max", "floor_min_height")
                if getattr(self, k) is not None}


def _number(key, value) -> float:
    return _finite(f"key '{key}'", value)


def _numbers(key, value, n=None, what="numbers") -> tuple[float, ...]:
    """A list (or tuple) of `n` numbers (any length where None, at least one) as floats."""
    if not isinstance(value, (list, tuple)) or (len(value) != n if n is not None else not value):
        raise UserError(f"key '{key}' must be " + (f"a list of {n} {what}" if n is not None else
                                                   f"a non-empty list of {what}"))
    return tuple(_number(key, v) for v in value)


def _text(key, value) -> str:
    """A name or a description: a string of valid Unicode (a lone surrogate is no character: neither
    a file nor the TOML this situation writes can hold it)."""
    if not isinstance(value, str):
        raise UserError(f"key '{key}' must be a string, got {type(value).__name__}")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as e:
        raise UserError(f"key '{key}' must be valid Unicode text, got a lone surrogate {value[e.start]!r} at "
                        f"character {e.start}") from None
    return value


def _table(key, value, allowed):
    if not isinstance(value, dict):
        raise UserError(f"'{key}' must be a table ({', '.join(allowed)}), got {type(value).__name__}")
    for k in value:
        if k not in allowed:
            raise UserError(f"unknown key '{k if isinstance(k, str) else _shown(k)}' in '{key}' "
                            f"(allowed: {', '.join(allowed)})")
    for k in allowed:
        if k not in value:
            raise UserError(f"'{key}' needs the key '{k}'")
    return value


def _box(value, i) -> Box:
    """Box `i` of a situation: a Box, its table ``{x = [x0, x1], z = [z0, z1]}`` or 4 numbers
    (x0, x1, z0, z1)."""
    key = f"box[{i}]"
    if isinstance(value, Box):
        return value
    if isinstance(value, dict):
        d = _table(key, value, ("x", "z"))
        (x0, x1), (z0, z1) = _numbers(f"{key}.x", d["x"], 2, "numbers [m]"), _numbers(f"{key}.z", d["z"], 2,
                                                                                      "numbers [m]")
        if not (x1 > x0 and z1 > z0):
            raise UserError(f"{key} has zero or negative size (x = [{x0}, {x1}], z = [{z0}, {z1}]; "
                            "each pair must increase)")
    elif isinstance(value, (list, tuple)) and len(value) == 4:
        x0, x1, z0, z1 = value  # Box checks them
    else:
        raise UserError(f"{key} must be a Box, a table with x and z, or 4 numbers (x0, x1, z0, z1), "
                        f"got {type(value).__name__}")
    try:
        return Box(x0, x1, z0, z1)
    except UserError as e:
        raise UserError(f"{key}: {e}") from None


def _basket(value) -> Basket:
    """A situation's basket: a Basket or its table ``{x = [x0, x1], height = h}``."""
    if isinstance(value, Basket):
        return value
    if not isinstance(value, dict):
        raise UserError(f"key 'basket' must be a Basket or a table (x, height), got {type(value).__name__}")
    d = _table("basket", value, ("x", "height"))
    x0, x1 = _numbers("basket.x", d["x"], 2, "numbers [m]")
    h = _number("basket.height", d["height"])
    if h <= 0:
        raise UserError(f"key 'basket.height' must be positive, got {h}")
    return Basket(x0, x1, h)


def _check(s: "Situation", spec=DEFAULT_SPEC) -> None:
    """The rules of a situation's keys, the one place for them: :class:`Situation`'s constructor applies
    them, and so the file readers (:func:`from_dict`, :func:`load`) and the service do. Types, finite
    values, valid text, a file-name-safe name, non-negative weights and tolerances, positive speed limits,
    targets in the task's target range, the workspace, boxes and a basket that leave the shoulder free
    and room for the ball, a ceiling above the shoulder, the target role and the keys that exclude
    each other. Each value may come in its TOML / JSON shape (lists; ``box`` a list of tables, or of 4
    numbers; ``basket`` a table: ``Situation(**s.to_dict()) == s``) and is stored as floats, tuples,
    Box and Basket. (Whether the arm's limits leave any motion, :func:`impossibility`, and whether a
    room is malformed, :func:`room_problem`, are :func:`from_dict`'s and the search's questions: a
    Situation built directly may be unsolvable.)"""
    def put(key, value):
        object.__setattr__(s, key, value)

    put("name", _text("name", s.name))
    check_name(s.name, None)
    put("description", _text("description", s.description))
    put("joint_angle_weight", _number("joint_angle_weight", s.joint_angle_weight))
    if s.joint_angle_weight < 0:
        raise UserError("key 'joint_angle_weight' must be >= 0 (a negative weight rewards leaving the joint limits)")
    for key in ("floor_min_height", "behind_x_min", "front_x_max", "ceiling_z"):
        if getattr(s, key) is not None:
            put(key, _in_workspace(f"key '{key}'", getattr(s, key)))
    if s.velocity_max is not None:
        put("velocity_max", _numbers("velocity_max", s.velocity_max, 3))
        if min(s.velocity_max) <= 0:
            raise UserError("key 'velocity_max' must be 3 positive numbers [rad/s]")
    if s.landing_tolerance is not None:
        put("landing_tolerance", _number("landing_tolerance", s.landing_tolerance))
        if not 0 <= s.landing_tolerance <= MAX_LANDING_TOLERANCE:
            raise UserError(f"key 'landing_tolerance' must be in [0, {MAX_LANDING_TOLERANCE:.2g}] m (wider, any "
                            f"landing in the target range would count as on target), got {s.landing_tolerance}")
    if not isinstance(s.target_role, str) or s.target_role not in TARGET_ROLES:
        raise UserError(f"key 'target_role' must be one of {', '.join(TARGET_ROLES)}, got {_shown(s.target_role)}")
    if s.targets is not None:
        if isinstance(s.targets, (list, tuple)) and len(s.targets) > MAX_TARGETS:
            raise UserError(f"key 'targets' holds {len(s.targets):,} targets, more than a situation may ({MAX_TARGETS})")
        put("targets", _numbers("targets", s.targets, what="numbers [m]"))
        lo, hi = spec.target_range
        if not all(lo <= v <= hi for v in s.targets):
            raise UserError(f"key 'targets' must lie inside the target range [{lo}, {hi}] m, got "
                            f"{_shown(list(s.targets))}")
    box = (s.box,) if isinstance(s.box, dict) else s.box  # a single [box] table
    if not isinstance(box, (list, tuple)):
        raise UserError(f"key 'box' must be a list of boxes (tables with x and z), got {type(box).__name__}")
    if len(box) > MAX_BOXES:
        raise UserError(f"{len(box)} boxes; a situation holds at most {MAX_BOXES}")
    put("box", tuple(_box(b, i) for i, b in enumerate(box)))
    for i, b in enumerate(s.box):
        if b.z1 <= 0:
            raise UserError(f"box[{i}] lies below the floor (z1 = {b.z1} m)")
        r = spec.link_radius  # the arm's base is a capsule of this radius around the shoulder
        if b.x0 - r <= 0 <= b.x1 + r and b.z0 - r <= spec.shoulder_height <= b.z1 + r:
            raise UserError(f"box[{i}] contains the shoulder (0, {spec.shoulder_height}) m or lies within the link "
                            f"radius ({r} m) of it: the arm's base always touches it")
    if s.ceiling_z is not None and s.ceiling_z <= spec.shoulder_height + spec.link_radius:
        # the ceiling is a solid (everything above it): at or below the shoulder it holds the arm's base
        raise UserError(f"a ceiling_z of {s.ceiling_z} m is impossible: it is not above the shoulder and the arm's "
                        f"link radius ({spec.shoulder_height} + {spec.link_radius} m)")
    if s.basket is not None:
        put("basket", _basket(s.basket))
        bk = s.basket
        if bk.x1 - bk.x0 - spec.basket_wall - 2 * spec.ball_radius <= 0:
            raise UserError(f"the basket's walls (x = [{bk.x0}, {bk.x1}]) leave no room for the ball "
                            f"(its inside must be wider than {spec.basket_wall + 2 * spec.ball_radius:.3g} m)")
        if bk.x0 <= spec.basket_wall / 2:
            raise UserError(f"the basket's near wall (x0 = {bk.x0} m) must stand in front of the shoulder")
        if s.landing_tolerance is not None:
            raise UserError("a basket replaces landing_tolerance; give one of them")
    if s.target_role == "condition" and (s.landing_tolerance is not None or s.basket is not None):
        raise UserError("target_role 'condition' has no landing window; leave out "
                        + ("landing_tolerance" if s.landing_tolerance is not None
                           else "the basket (its walls are a window)"))


def impossibility(s: Situation, spec=DEFAULT_SPEC) -> str | None:
    """Why no motion can satisfy `s` on the face of it (None when it may be possible). The penalised
    points are the elbow, the wrist and the tip; the elbow is always within L1 of the shoulder
    (x in [-L1, L1], height at most shoulder_height + L1)."""
    l1 = spec.link_lengths[0]
    top = spec.shoulder_height + l1
    if s.behind_x_min is not None and s.front_x_max is not None and s.behind_x_min >= s.front_x_max:
        return (f"behind_x_min ({s.behind_x_min} m) must be below front_x_max ({s.front_x_max} m): "
                "no arm fits between the walls")
    if s.behind_x_min is not None and s.behind_x_min > l1:
        return f"behind_x_min ({s.behind_x_min} m) is beyond the elbow's reach ({l1} m): the elbow is always behind it"
    if s.front_x_max is not None and s.front_x_max < -l1:
        return f"front_x_max ({s.front_x_max} m) is behind the elbow's reach (-{l1} m): the elbow is always beyond it"
    if s.floor_min_height is not None and s.floor_min_height > top:
        return (f"floor_min_height ({s.floor_min_height} m) is above the highest point the elbow can reach "
                f"({top:.2f} m)")
    if s.ceiling_z is not None and s.floor_min_height is not None and s.floor_min_height >= s.ceiling_z:
        return f"floor_min_height ({s.floor_min_height} m) is not below ceiling_z ({s.ceiling_z} m)"
    gap = max(spec.ball_radius, spec.link_radius)  # the held ball's top is at least r above the tip
    if s.ceiling_z is not None and s.floor_min_height is not None and s.ceiling_z - s.floor_min_height < gap:
        return (f"ceiling_z ({s.ceiling_z} m) leaves less than {gap} m above floor_min_height "
                f"({s.floor_min_height} m): the tip stays above the floor limit and the ball it holds must "
                "pass under the ceiling")
    if s.velocity_max is not None:
        # Over the whole motion joint i turns at most velocity_max[i] * duration, so the bowl moves at
        # most sum_i velocity_max[i] * duration * (distance from joint i to the tip).
        reach = [sum(spec.link_lengths[i:]) for i in range(spec.n_joints)]
        travel = sum(v * spec.duration * r for v, r in zip(s.velocity_max, reach))
        if travel < spec.ball_radius:
            return (f"velocity_max {list(s.velocity_max)} rad/s lets the bowl move at most {travel * 1000:.3g} mm "
                    f"in the whole motion, less than the ball's radius: no throw is possible")
    return None


def room_problem(s: Situation, target=None, spec=DEFAULT_SPEC) -> str | None:
    """Why a room is malformed (None when it is well formed): a basket under or inside a box, a
    basket above the ceiling, and, with a `target` [m], a landing window (the target itself for
    ``target_role = "condition"``) wholly under solids the ball cannot land beside. A well-formed room
    may still have no feasible throw; a search answers that with "not solved", never with an error."""
    r = spec.ball_radius
    if s.basket is not None:
        bk, half = s.basket, spec.basket_wall / 2
        for i, b in enumerate(s.box):
            if b.x0 < bk.x1 + half and b.x1 > bk.x0 - half and b.z0 < bk.height + 2 * r:
                return (f"box[{i}] (x = [{b.x0}, {b.x1}], z = [{b.z0}, {b.z1}]) covers the basket "
                        f"(walls at {bk.x0} and {bk.x1} m, {bk.height} m high): no ball can drop in")
        if s.ceiling_z is not None and s.ceiling_z < bk.height + 2 * r:
            return f"the ceiling ({s.ceiling_z} m) is below the basket's rim ({bk.height} m) and a ball"
    if target is None:
        return None
    t = float(target)
    w = s.window(t, spec) or (t, t)
    # the floor intervals [x0 - r, x1 + r] where a ball's centre cannot come down (a box reaching the floor)
    blocked = sorted((b.x0 - r, b.x1 + r) for b in s.box if b.z0 < 2 * r)
    lo, hi = w
    for a, b in blocked:  # is [lo, hi] covered by the union of the blocked intervals?
        if a <= lo + 1e-12 and b > lo:
            lo = b
    if (lo >= hi) if hi > w[0] else (lo > w[0]):
        where = f"its landing window [{w[0]:.4g}, {w[1]:.4g}] m is" if hi > w[0] else "it is"
        return f"the target {t} m lies inside a solid: {where} covered by boxes on the floor"
    return None


def from_dict(d: dict, where: str = "situation") -> Situation:
    """Build a Situation from a flat dict (a TOML file's or a service body's keys): unknown keys are
    errors, the values are the constructor's to check (:func:`_check`, the same rules), and the
    situation must not be impossible on its face (:func:`impossibility`) nor its room malformed
    (:func:`room_problem`). UserError naming `where` otherwise."""
    if not isinstance(d, dict):
        raise UserError(f"{where}: a situation must be a table of keys, got {type(d).__name__}")
    fields = {f.name for f in dataclasses.fields(Situation)}
    for key, value in d.items():
        if key not in fields:
            raise UserError(f"{where}: unknown key '{key}' (allowed: {', '.join(sorted(fields))})")
        if value is None:  # JSON's null (TOML has none): a named key gives its value
            raise UserError(f"{where}: key '{key}' is null; give it a value or leave the key out")
    box = d.get("box", [])
    if isinstance(box, list) and not all(isinstance(b, dict) for b in box):  # the file's shape: [[box]] tables
        raise UserError(f"{where}: 'box' must be a list of tables ([[box]] with x and z)")
    try:
        s = Situation(**d)
    except UserError as e:
        raise UserError(f"{where}: {e}") from None
    why = impossibility(s) or room_problem(s)
    if why is not None:
        raise UserError(f"{where} is impossible: {why}")
    return s


def check_name(name: str, where: str | None = "situation") -> str:
    """A situation name is a file-name part (suite runs, reports): 1-64 characters of letters, digits
    and ``_-.+``, not starting with a dot (so no separator, no '..', no absolute path). The message
    names `where` (None: nothing, for a caller that adds its own)."""
    if not name or len(name) > 64 or not set(name) <= NAME_CHARS or name.startswith("."):
        raise UserError(("" if where is None else f"{where}: ") + "key 'name' must be 1-64 characters of letters, "
                        f"digits and _-.+ not starting with '.', got {_shown(name)}")
    return name


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        # JSON's string escapes are TOML's; TOML also refuses DEL raw, which JSON leaves as it is
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v).__name__)


def to_toml(d: dict) -> str:
    """A situation dict (:meth:`Situation.to_toml_dict`) as TOML text: flat keys, then ``[basket]``
    and the ``[[box]]`` tables."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if k not in ("box", "basket")]
    if d.get("basket"):
        lines += ["", "[basket]"] + [f"{k} = {_toml_value(v)}" for k, v in d["basket"].items()]
    for b in d.get("box", []):
        lines += ["", "[[box]]"] + [f"{k} = {_toml_value(v)}" for k, v in b.items()]
    return "\n".join(lines) + "\n"


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def battery_names() -> list[str]:
    """The battery's own situations as load names, ``battery/NAME``, sorted."""
    return sorted(f"{BATTERY_DIR.name}/{p.stem}" for p in BATTERY_DIR.glob("*.toml"))


def clutter_names() -> list[str]:
    """The clutter battery's situations as load names, ``clutter/NAME``, sorted."""
    return sorted(f"{CLUTTER_DIR.name}/{p.stem}" for p in CLUTTER_DIR.glob("*.toml"))


#: The shipped splits of random rooms (``throwing rooms``), loaded as ``rooms-dev/NAME``, ``rooms-test/NAME``.
ROOM_SPLITS = ("rooms-dev", "rooms-test")


def room_names(split=None) -> list[str]:
    """The rooms of a shipped split (None: both) as load names, ``rooms-test/NAME``, sorted (empty where
    the split is not shipped)."""
    splits = ROOM_SPLITS if split is None else (split,)
    return [f"{sp}/{p.stem}" for sp in splits for p in sorted((BUILTIN_DIR / sp).glob("*.toml"))]


def named() -> list[str]:
    """Every situation that loads by name: the built-ins, both batteries and the shipped room splits."""
    return builtin_names() + battery_names() + clutter_names() + room_names()


def path_of(name_or_path) -> Path:
    """The TOML file of a built-in name (e.g. 'l1', 'battery/front_040', 'clutter/NAME' or
    'rooms-test/NAME'), else the path itself."""
    s = str(name_or_path)
    if s in builtin_names() or (s.count("/") == 1 and s.split("/")[0] in ("battery", "clutter") + ROOM_SPLITS
                                and s in named()):
        return BUILTIN_DIR / f"{s}.toml"
    return Path(s)


#: The landing window's half-width [m] where a situation gives no ``landing_tolerance``: the coverage
#: battery's and the suite's window (``throwing.cells.WINDOW``).
DEFAULT_LANDING_TOLERANCE = 0.03
#: The values of ``target_role``: the target as a landing window (the default) or only as the
#: generator's condition (the paper's literal objective).
TARGET_ROLES = ("window", "condition")
#: Widest ``landing_tolerance`` [m]: half the task's target range (0.8-1.4 m); beyond it every
#: landing in the range would count as on target.
MAX_LANDING_TOLERANCE = round((DEFAULT_SPEC.target_range[1] - DEFAULT_SPEC.target_range[0]) / 2, 9)
#: Largest situation TOML read (a file or a service body): a situation is a few hundred bytes.
MAX_TOML_BYTES = 64 * 1024
#: Deepest dotted key a situation's TOML may hold (tomllib's memory grows with the square of the
#: depth: a 40 KB file of one 20,000-level key takes 1.6 GB); its real keys have one or two levels.
MAX_KEY_DEPTH = 16
_BARE = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def _string_end(text: str, i: int) -> int:
    """The index after the TOML string that starts at ``text[i]`` (a quote): basic ``"..."`` (with
    escapes), literal ``'...'``, multi-line ``\"\"\"...\"\"\"`` or ``'''...'''`` (up to two quotes of its own
    before the closing three); a one-line string ends at the end of its line at the latest."""
    q, n = text[i], len(text)
    if text.startswith(q * 3, i):
        j = i + 3
        while j < n and not text.startswith(q * 3, j):
            j += 2 if q == '"' and text[j] == "\\" else 1  # an escape and the character it escapes
        if j >= n:
            return n
        j += 3
        for _ in range(2):
            if j < n and text[j] == q:
                j += 1
        return j
    j = i + 1
    while j < n:
        c = text[j]
        if c == q:
            return j + 1
        if c == "\n":
            return j
        j += 2 if c == "\\" and q == '"' and j + 1 < n and text[j + 1] != "\n" else 1
    return n


def key_depth_exceeded(text: str, limit: int = MAX_KEY_DEPTH) -> bool:
    """Whether TOML `text` holds a dotted key of more than `limit` parts (``a.b.c = 1``, ``[a.b.c]``,
    ``[[a.b]]``, ``{a.b = 1}``; bare, "basic" and 'literal' parts, spaces around the dots), looked at
    before tomllib parses it (see :data:`MAX_KEY_DEPTH`). One pass, linear in the text's length;
    strings and comments are skipped, so a dotted value (``description = "a.b.c..."``) is not a key.
    A chain of parts joined by dots outside strings and comments is a key (a number has one dot)."""
    n, i = len(text), 0
    dots, prev = 0, None  # prev: None (no chain), "part", "part " (a part, then spaces), "." (a dot)
    while i < n:
        c = text[i]
        if c in _BARE:
            if prev != "part":
                dots = dots if prev == "." else 0
                prev = "part"
            i += 1
        elif c == '"' or c == "'":
            multi = text.startswith(c * 3, i)
            i = _string_end(text, i)
            if multi:  # a value, never a key part
                dots, prev = 0, None
            else:
                dots = dots if prev == "." else 0
                prev = "part "
        elif c == " " or c == "\t":
            if prev == "part":
                prev = "part "
            i += 1
        elif c == ".":
            if prev in ("part", "part "):
                dots += 1
                if dots >= limit:
                    return True
                prev = "."
            else:
                dots, prev = 0, None
            i += 1
        elif c == "#":
            k = text.find("\n", i)
            i = n if k < 0 else k
        else:
            dots, prev = 0, None
            i += 1
    return False


def parse_toml(text: str, where: str = "situation") -> dict:
    """The TOML `text` of a situation as a dict, bounded before parsing (at most
    :data:`MAX_TOML_BYTES`, keys at most :data:`MAX_KEY_DEPTH` levels deep); UserError naming
    `where` otherwise, or where it is not valid TOML (an integer of more than the 4,300 digits Python
    converts is not one either). The one reader of situation TOML (files, the service's bodies)."""
    if len(text.encode("utf-8", "surrogatepass")) > MAX_TOML_BYTES:
        raise UserError(f"{where} is larger than a situation can be ({MAX_TOML_BYTES // 1024} KiB)")
    if key_depth_exceeded(text):
        raise UserError(f"{where} has a key nested more than {MAX_KEY_DEPTH} levels deep; a situation's keys "
                        "have one or two")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{where} is not valid TOML: {e}") from None
    except RecursionError:
        raise UserError(f"{where} is nested too deeply to be a situation") from None
    except ValueError as e:  # tomllib's own conversions: int() of more than 4,300 digits
        why = " ".join(str(e).split(";")[0].split())[:200]
        raise UserError(f"{where} is not valid TOML: {why}") from None


def load(name_or_path) -> Situation:
    """A built-in situation by name (e.g. 'l1' or 'battery/front_040') or a TOML file by path."""
    s = str(name_or_path)
    path = path_of(s)
    shown = s if len(s) <= 60 else s[:60] + "..."
    try:
        exists = path.exists()
    except OSError as e:  # a name the system cannot take as a path (too long, a loop of links)
        raise UserError(f"situation '{shown}' is not a usable name or path ({e.strerror})") from None
    if not exists:
        raise UserError(f"situation '{shown}' is neither a built-in ({', '.join(builtin_names())}, "
                        f"battery/NAME, clutter/NAME, rooms-dev/NAME, rooms-test/NAME) nor a file")
    from . import fileio

    data = fileio.read_regular(path, "situation file", MAX_TOML_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise UserError(f"situation file {path} is not valid TOML: {e}") from None
    d = parse_toml(text, f"situation file {path}")
    if "name" not in d:  # a file name may hold characters a name may not (a space): mapped to '_'
        stem = "".join(c if c in NAME_CHARS else "_" for c in path.stem)[:64].lstrip(".") or "custom"
        d["name"] = stem
    return from_dict(d, where=f"situation file {path}")
