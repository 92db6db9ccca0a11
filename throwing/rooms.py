"""Random rooms: a documented distribution of cluttered situations with a target (``throwing rooms``).

A *room* is a :class:`throwing.situation.Situation` with solids, a ceiling or a basket (and maybe the
paper's flat limits) plus one target [m]. :func:`draw` draws rooms from :data:`DISTRIBUTION`, a
frozen, documented :class:`RoomDistribution`: every number of the distribution is a field there,
and ``throwing rooms draw --json`` prints it.

A room has 1-3 *components* (``n_components`` weights), drawn without repetition from the kinds
below (``kind_weights``), each placed relative to the target D ~ U(target_range), and, with
probability ``flat_p``, the paper's flat limits (a random non-empty subset of: a wall behind, a
floor limit, slower joints, an arm range). A draw that is malformed (:func:`throwing.situation.
room_problem`: boxes that overlap, a target inside a solid, a basket under a box) is drawn again,
so the distribution is the conditional one on well-formed rooms; each room's seed is derived from
the split's seed and its index (``numpy.random.SeedSequence((seed, index))``), so room *i* does
not depend on how many rooms are drawn.

Kinds (x is the distance in front of the shoulder, z the height above the floor, D the target):

- ``fence``: a box on the floor between the arm and the target, the ball must clear it;
- ``gap``: a table below and a shelf above it over the same span, the ball flies between them;
- ``shelf``: a board over the arm;
- ``hanging``: a box hanging in the ball's path (off the floor, under the top of its flight);
- ``ceiling``: a ceiling over the whole scene;
- ``basket``: two walls around the target, the ball must drop between them (D is its centre);
- ``workspace``: a box in the arm's reach (a pedestal in front, or a box behind).

Certification (a throw that solves each room, on analytic and on MuJoCo) is :mod:`search.rooms`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .contract import FieldError, as_field
from .situation import Situation, from_dict, room_problem
from .spec import DEFAULT_SPEC

__all__ = ["RoomDistribution", "DISTRIBUTION", "KINDS", "Room", "draw", "draw_one", "describe"]

KINDS = ("fence", "gap", "shelf", "hanging", "ceiling", "basket", "workspace")
"""The component kinds, in the order of :attr:`RoomDistribution.kind_weights`."""
FLAT_KEYS = ("behind_x_min", "floor_min_height", "velocity_max", "front_x_max")


@dataclass(frozen=True)
class RoomDistribution:
    """The distribution of random rooms. Ranges are (low, high) of a uniform draw [m] unless said."""

    target_range: tuple[float, float] = DEFAULT_SPEC.target_range
    """The target D [m] (a basket's centre)."""
    n_components: tuple[float, float, float] = (0.60, 0.30, 0.10)
    """Probabilities of 1, 2 and 3 components."""
    kind_weights: tuple[float, ...] = (0.22, 0.14, 0.12, 0.12, 0.14, 0.12, 0.14)
    """Relative weights of :data:`KINDS` (drawn without repetition within a room)."""
    flat_p: float = 0.65
    """Probability that the room also has the paper's flat limits."""
    fence_near: float = 0.55
    """A fence's near face is at least this far in front of the shoulder [m] ..."""
    fence_before: float = 0.12
    """... and its far face at least this far before the target [m] (closer, the ball must drop almost
    vertically behind it)."""
    fence_width: tuple[float, float] = (0.02, 0.10)
    fence_height: tuple[float, float] = (0.25, 1.05)
    gap_near: tuple[float, float] = (0.40, 0.70)
    """Where the table and the shelf begin [m]; they end at least ``fence_before`` before D."""
    gap_length: tuple[float, float] = (0.15, 0.45)
    gap_table: tuple[float, float] = (0.25, 0.60)
    """The table's height [m]."""
    gap_opening: tuple[float, float] = (0.55, 0.95)
    """The opening between the table's top and the shelf's underside [m]."""
    gap_top: float = 2.2
    """The shelf's top [m] (and a hanging box's highest top)."""
    shelf_x0: tuple[float, float] = (-0.55, 0.0)
    shelf_x1: tuple[float, float] = (0.25, 0.70)
    shelf_z0: tuple[float, float] = (1.15, 1.55)
    shelf_thickness: tuple[float, float] = (0.05, 0.50)
    hanging_x0: tuple[float, float] = (0.35, 1.10)
    """A hanging box's near face [m] (kept before D - ``fence_before``)."""
    hanging_width: tuple[float, float] = (0.05, 0.35)
    hanging_z0: tuple[float, float] = (0.95, 1.60)
    hanging_height: tuple[float, float] = (0.10, 0.60)
    ceiling_z: tuple[float, float] = (0.95, 1.65)
    basket_width: tuple[float, float] = (0.08, 0.16)
    """Distance between the basket's wall centre lines [m]."""
    basket_height: tuple[float, float] = (0.03, 0.30)
    workspace_front_p: float = 0.6
    """Probability that a workspace box is a pedestal in front (else a box behind)."""
    pedestal_x0: tuple[float, float] = (0.12, 0.45)
    pedestal_width: tuple[float, float] = (0.05, 0.30)
    pedestal_height: tuple[float, float] = (0.25, 0.95)
    behind_x1: tuple[float, float] = (-0.45, -0.10)
    behind_width: tuple[float, float] = (0.10, 0.40)
    behind_z0: tuple[float, float] = (0.15, 1.00)
    behind_height: tuple[float, float] = (0.15, 0.80)
    flat_behind_x_min: tuple[float, float] = (-0.20, -0.05)
    flat_floor: tuple[float, float] = (0.10, 0.30)
    flat_speed: tuple[float, float, float] = (1.5, 1.5, 1.3)
    """The paper's slower joints [rad/s], scaled by a draw from ``flat_speed_scale``."""
    flat_speed_scale: tuple[float, float] = (0.85, 1.35)
    flat_front_x_max: tuple[float, float] = (0.45, 0.65)
    flat_keys_p: float = 0.5
    """Each flat limit is in the subset with this probability (at least one is)."""
    max_tries: int = 1000
    """Draws per room before giving up (a distribution that never gives a well-formed room)."""

    def __post_init__(self):
        for name, value in ((n, getattr(self, n)) for n in ("n_components", "kind_weights")):
            if len(value) != {"n_components": 3, "kind_weights": len(KINDS)}[name] or min(value) < 0 or sum(value) <= 0:
                raise ValueError(f"RoomDistribution.{name} must be {'3' if name == 'n_components' else len(KINDS)} "
                                 "non-negative weights with a positive sum")
        for p in ("flat_p", "workspace_front_p", "flat_keys_p"):
            if not 0 <= getattr(self, p) <= 1:
                raise ValueError(f"RoomDistribution.{p} must be a probability in [0, 1]")

    def to_dict(self) -> dict:
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in dataclasses.fields(self)}


DISTRIBUTION = RoomDistribution()
"""The distribution of the shipped splits ``rooms-dev`` and ``rooms-test``."""


@dataclass(frozen=True)
class Room:
    """One drawn room: its situation (a ``targets`` list of one), target, components and seed index."""

    situation: Situation
    target: float
    kinds: tuple[str, ...]
    index: int
    flat: tuple[str, ...] = field(default=())

    @property
    def name(self) -> str:
        return self.situation.name


def _u(rng, lo_hi):
    lo, hi = lo_hi
    return float(rng.uniform(lo, hi))


def _r(x):
    return round(float(x), 3)  # millimetres: TOML files people read


def _component(kind, rng, d, D: RoomDistribution):
    """The keys of one component of kind `kind` for target `d`: (boxes, extra keys)."""
    r = DEFAULT_SPEC.ball_radius
    if kind == "fence":
        x1_max = d - D.fence_before
        w = _u(rng, D.fence_width)
        x0 = _u(rng, (D.fence_near, max(D.fence_near, x1_max - w)))
        return [(x0, x0 + w, 0.0, _u(rng, D.fence_height))], {}
    if kind == "gap":
        x0 = _u(rng, D.gap_near)
        x1 = min(x0 + _u(rng, D.gap_length), d - D.fence_before)
        table = _u(rng, D.gap_table)
        shelf = table + _u(rng, D.gap_opening)
        return [(x0, max(x1, x0 + 0.05), 0.0, table), (x0, max(x1, x0 + 0.05), shelf, D.gap_top)], {}
    if kind == "shelf":
        z0 = _u(rng, D.shelf_z0)
        return [(_u(rng, D.shelf_x0), _u(rng, D.shelf_x1), z0, z0 + _u(rng, D.shelf_thickness))], {}
    if kind == "hanging":
        x0 = _u(rng, (D.hanging_x0[0], min(D.hanging_x0[1], d - D.fence_before - 0.05)))
        x1 = min(x0 + _u(rng, D.hanging_width), d - D.fence_before)
        z0 = _u(rng, D.hanging_z0)
        return [(x0, max(x1, x0 + 0.03), z0, min(z0 + _u(rng, D.hanging_height), D.gap_top))], {}
    if kind == "ceiling":
        return [], {"ceiling_z": _u(rng, D.ceiling_z)}
    if kind == "basket":
        half = _u(rng, D.basket_width) / 2
        return [], {"basket": {"x": [_r(d - half), _r(d + half)], "height": _r(_u(rng, D.basket_height))}}
    if kind == "workspace":
        if rng.uniform() < D.workspace_front_p:
            x0 = _u(rng, D.pedestal_x0)
            return [(x0, x0 + _u(rng, D.pedestal_width), 0.0, _u(rng, D.pedestal_height))], {}
        x1 = _u(rng, D.behind_x1)
        z0 = _u(rng, D.behind_z0)
        return [(x1 - _u(rng, D.behind_width), x1, z0, z0 + _u(rng, D.behind_height))], {}
    raise ValueError(f"unknown room kind {kind!r}")
    del r


def _flat(rng, D: RoomDistribution):
    keys = [k for k in FLAT_KEYS if rng.uniform() < D.flat_keys_p]
    if not keys:
        keys = [FLAT_KEYS[int(rng.integers(len(FLAT_KEYS)))]]
    out = {}
    for k in keys:
        if k == "behind_x_min":
            out[k] = _r(_u(rng, D.flat_behind_x_min))
        elif k == "floor_min_height":
            out[k] = _r(_u(rng, D.flat_floor))
        elif k == "velocity_max":
            s = _u(rng, D.flat_speed_scale)
            out[k] = [_r(v * s) for v in D.flat_speed]
        else:
            out[k] = _r(_u(rng, D.flat_front_x_max))
    return out


def describe(situation: Situation, target: float) -> str:
    """One line for people: the room's solids and limits in words."""
    parts = []
    for b in situation.box:
        where = "on the floor" if b.z0 <= 0 else f"from {b.z0:.2f} m"
        parts.append(f"a box at x {b.x0:.2f}-{b.x1:.2f} m {where} up to {b.z1:.2f} m")
    if situation.ceiling_z is not None:
        parts.append(f"a ceiling at {situation.ceiling_z:.2f} m")
    if situation.basket is not None:
        bk = situation.basket
        parts.append(f"a basket {bk.height:.2f} m high with walls at {bk.x0:.2f} and {bk.x1:.2f} m")
    if situation.behind_x_min is not None:
        parts.append(f"a wall {-situation.behind_x_min:.2f} m behind")
    if situation.front_x_max is not None:
        parts.append(f"the arm within {situation.front_x_max:.2f} m in front")
    if situation.floor_min_height is not None:
        parts.append(f"a floor limit of {situation.floor_min_height:.2f} m")
    if situation.velocity_max is not None:
        parts.append("joint speeds at most " + "/".join(f"{v:.2f}" for v in situation.velocity_max) + " rad/s")
    return "; ".join(parts) + f"; target {target:.2f} m."


#: Most rooms of one draw (``throwing rooms draw --n``; about 1 ms each).
MAX_DRAW = 100_000


def check_prefix(prefix) -> str:
    """A room name's prefix: 1-16 ASCII letters and digits (so that every name stays a distinct, path-safe
    situation name); FieldError naming ``prefix`` otherwise."""
    if not (isinstance(prefix, str) and 1 <= len(prefix) <= 16 and prefix.isalnum() and prefix.isascii()):
        raise FieldError("prefix", f"must be 1-16 ASCII letters and digits, got {str(prefix)[:40]!r}")
    return prefix


def _check_draw(seed, index, prefix):
    from .errors import COUNT_MAX, check_integer, check_seed

    as_field("seed", check_seed, seed)
    as_field("index", check_integer, index, 0, COUNT_MAX)
    check_prefix(prefix)


def draw_one(seed: int, index: int, prefix: str = "room", dist: RoomDistribution = DISTRIBUTION) -> Room:
    """Room `index` of the split with seed `seed` (independent of the other rooms); FieldError naming
    the argument that is out of bounds."""
    _check_draw(seed, index, prefix)
    rng = np.random.default_rng(np.random.SeedSequence((int(seed), int(index))))
    weights = np.asarray(dist.kind_weights, dtype=float)
    for _ in range(dist.max_tries):
        d = _r(_u(rng, dist.target_range))
        n = 1 + int(rng.choice(3, p=np.asarray(dist.n_components) / sum(dist.n_components)))
        kinds = tuple(sorted(rng.choice(len(KINDS), size=n, replace=False, p=weights / weights.sum()),
                             key=int))
        kinds = tuple(KINDS[int(k)] for k in kinds)
        boxes, keys = [], {}
        for kind in kinds:
            b, extra = _component(kind, rng, d, dist)
            boxes += b
            keys.update(extra)
        flat = _flat(rng, dist) if rng.uniform() < dist.flat_p else {}
        keys.update(flat)
        tag = "+".join(kinds) + ("+flat" if flat else "")
        name = f"{prefix}{index:03d}-{tag}"[:64]
        body = {"name": name, "targets": [d], **keys}
        if boxes:
            body["box"] = [{"x": [_r(b[0]), _r(b[1])], "z": [_r(b[2]), _r(b[3])]} for b in boxes]
        try:
            s = from_dict(body, where=f"room {name}")
        except Exception:  # noqa: BLE001 -- a draw the situation rules refuse: draw again
            continue
        if room_problem(s, d) is not None:
            continue
        s = dataclasses.replace(s, description=describe(s, d))
        return Room(situation=s, target=d, kinds=kinds, index=int(index), flat=tuple(flat))
    raise ValueError(f"no well-formed room in {dist.max_tries} draws (seed {seed}, index {index})")


def draw(n: int, seed: int = 0, prefix: str = "room", dist: RoomDistribution = DISTRIBUTION, start: int = 0) -> list[Room]:
    """Rooms ``start .. start + n - 1`` of the split with seed `seed` (n from 1 to :data:`MAX_DRAW`)."""
    from .errors import COUNT_MAX, check_integer

    n = as_field("n", check_integer, n, 1, MAX_DRAW)
    start = as_field("start", check_integer, start, 0, COUNT_MAX)
    _check_draw(seed, start, prefix)
    return [draw_one(seed, i, prefix, dist) for i in range(start, start + n)]
