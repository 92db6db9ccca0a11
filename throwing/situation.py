"""Situations: the constraints of a new scene (walls, floor, joint speeds, landing tolerance),
read from TOML files of flat keys. One type, read by the objective (``search.objective``), the
MuJoCo model (walls drawn as geoms), the renderer and the environments.

Keys (all optional): name, description, joint_angle_weight (default 10), velocity_max [3]
(rad/s, symmetric), floor_min_height (m), behind_x_min (m), front_x_max (m),
landing_tolerance (m), targets [m] (the coverage battery's targets; search ignores it).
Unknown keys and wrong types are errors naming the key, and so are values that are nonsense
(a negative weight or tolerance, a non-positive speed limit) or a situation impossible on its face
for the task spec (:func:`impossibility`: walls crossing, a wall or a floor the elbow cannot
clear, speed limits that freeze the arm); such a situation is refused before any search.
Built-in situations live in ``throwing/situations/*.toml``; the coverage battery's extra ones in
``throwing/situations/battery/*.toml`` (loaded as ``battery/NAME``). The battery's cells
(``search.situations.battery_cells``) are (situation, target) for every situation file, built-in
or battery, with a ``targets`` key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC

BUILTIN_DIR = Path(__file__).parent / "situations"
#: The coverage battery's situations (beside the built-ins), loaded by the name ``battery/NAME``.
BATTERY_DIR = BUILTIN_DIR / "battery"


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
    """Adds max(|landing - target| - tolerance, 0) once per motion [m]."""
    targets: tuple[float, ...] | None = None
    """The targets [m] the coverage battery tries this situation at; search ignores it."""

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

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
        """Whether it has a wall or a floor limit to draw."""
        return bool(self.constraint_lines())

    def constraint_lines(self) -> dict:
        """The geometric limits for drawing: {behind_x_min, front_x_max, floor_min_height}."""
        return {k: getattr(self, k) for k in ("behind_x_min", "front_x_max", "floor_min_height")
                if getattr(self, k) is not None}


def _number(key, value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{where}: key '{key}' must be a number, got {type(value).__name__}")
    try:
        v = float(value)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v):
        raise UserError(f"{where}: key '{key}' must be finite, got {value}")
    return v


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
    if s.velocity_max is not None:
        # Over the whole motion joint i turns at most velocity_max[i] * duration, so the bowl moves at
        # most sum_i velocity_max[i] * duration * (distance from joint i to the tip).
        reach = [sum(spec.link_lengths[i:]) for i in range(spec.n_joints)]
        travel = sum(v * spec.duration * r for v, r in zip(s.velocity_max, reach))
        if travel < spec.ball_radius:
            return (f"velocity_max {list(s.velocity_max)} rad/s lets the bowl move at most {travel * 1000:.3g} mm "
                    f"in the whole motion, less than the ball's radius: no throw is possible")
    return None


def from_dict(d: dict, where: str = "situation") -> Situation:
    """Build a Situation from a flat dict, checking keys, types, values and that it is not
    impossible on its face (:func:`impossibility`)."""
    if not isinstance(d, dict):
        raise UserError(f"{where}: a situation must be a table of keys, got {type(d).__name__}")
    fields = {f.name for f in dataclasses.fields(Situation)}
    out = {}
    for key, value in d.items():
        if key not in fields:
            raise UserError(f"{where}: unknown key '{key}' (allowed: {', '.join(sorted(fields))})")
        if key in ("name", "description"):
            if not isinstance(value, str):
                raise UserError(f"{where}: key '{key}' must be a string, got {type(value).__name__}")
            out[key] = value
        elif key == "velocity_max":
            if not isinstance(value, list) or len(value) != 3:
                raise UserError(f"{where}: key 'velocity_max' must be a list of 3 numbers")
            vals = tuple(_number(key, v, where) for v in value)
            if min(vals) <= 0:
                raise UserError(f"{where}: key 'velocity_max' must be positive")
            out[key] = vals
        elif key == "targets":
            lo, hi = DEFAULT_SPEC.target_range
            if not isinstance(value, list) or not value:
                raise UserError(f"{where}: key 'targets' must be a non-empty list of numbers [m]")
            vals = tuple(_number(key, v, where) for v in value)
            if not all(lo <= v <= hi for v in vals):
                raise UserError(f"{where}: key 'targets' must lie inside the target range [{lo}, {hi}] m, "
                                f"got {list(vals)}")
            out[key] = vals
        else:
            out[key] = _number(key, value, where)
    if out.get("landing_tolerance", 0.0) < 0:
        raise UserError(f"{where}: key 'landing_tolerance' must be >= 0")
    if out.get("joint_angle_weight", 0.0) < 0:
        raise UserError(f"{where}: key 'joint_angle_weight' must be >= 0 (a negative weight rewards leaving "
                        "the joint limits)")
    s = Situation(**out)
    why = impossibility(s)
    if why is not None:
        raise UserError(f"{where} is impossible: {why}")
    return s


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def battery_names() -> list[str]:
    """The battery's own situations as load names, ``battery/NAME``, sorted."""
    return sorted(f"{BATTERY_DIR.name}/{p.stem}" for p in BATTERY_DIR.glob("*.toml"))


def path_of(name_or_path) -> Path:
    """The TOML file of a built-in name (e.g. 'l1' or 'battery/front_040'), else the path itself."""
    s = str(name_or_path)
    return BUILTIN_DIR / f"{s}.toml" if s in builtin_names() + battery_names() else Path(s)


def load(name_or_path) -> Situation:
    """A built-in situation by name (e.g. 'l1' or 'battery/front_040') or a TOML file by path."""
    s = str(name_or_path)
    path = path_of(s)
    if not path.exists():
        raise UserError(f"situation '{s}' is neither a built-in ({', '.join(builtin_names())}, "
                        f"battery/NAME) nor a file")
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"situation file {path} is not valid TOML: {e}") from None
    except RecursionError:
        raise UserError(f"situation file {path} is nested too deeply to be a situation") from None
    except OSError as e:
        raise UserError(f"situation file {path} cannot be read: {e.strerror}") from None
    d.setdefault("name", path.stem)
    return from_dict(d, where=f"situation file {path}")
