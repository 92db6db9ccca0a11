"""``throwing/Throw-v0``: one throw per episode (a contextual bandit), single and vectorised.

Episode: ``reset`` draws a context -- a target distance and a situation -- and returns it as the
observation; ``step(action)`` throws once and ends the episode (``terminated=True``).

Action: ``Box(-1, 1, (33,), float32)``, mapped affinely onto the motion: the 3 initial joint
angles onto the joint limits (Table I) and the 30 primitive weights onto the spec's weight range
(-1 -> lower limit, +1 -> upper limit, 0 -> centre; actions outside the box are clipped).

Observation: ``Box((40,), float32)``, the target and the situation in the order of
:data:`OBS_FIELDS` (one flat vector, whatever the situation):

====== =========================================================================================
index  entries
====== =========================================================================================
0      ``target`` [m]
1      ``joint_angle_weight``
2-5    ``has_velocity_max``, ``velocity_max_0..2`` [rad/s]
6-13   (``has_<limit>``, ``<limit>``) for ``floor_min_height``, ``behind_x_min``,
       ``front_x_max``, ``landing_tolerance`` [m]
14-33  :data:`OBS_BOXES` = 4 box slots, slot i at 14 + 5 i: ``has_box_i``, ``box_i_x0``,
       ``box_i_x1``, ``box_i_z0``, ``box_i_z1`` [m] (the situation's ``[[box]]`` in its order)
34-35  ``has_ceiling``, ``ceiling_z`` [m]
36-39  ``has_basket``, ``basket_x0``, ``basket_x1``, ``basket_height`` [m]
====== =========================================================================================

Something the situation does not have (a limit, a box slot beyond its boxes, the ceiling, the
basket) is encoded as ``has_<...> = 0`` with its value slots 0; a present one as ``has_<...> = 1``
and its value(s) in SI units (m, rad/s). The bounds of the Box are :data:`VALUE_BOUNDS`; a
situation outside them, or with more than :data:`OBS_BOXES` boxes (a situation may hold up to
``throwing.situation.MAX_BOXES``), is refused with a one-line ``UserError``: the observation
always describes the whole situation, so :func:`decode_observation` inverts it exactly (up to
float32 rounding) and the reward is a function of the observation and the action.

Observation layouts of ``Throw-v0`` (the id is kept: entries are only ever appended, so the
indices of an older layout still hold):

- layout 1: 14 entries (indices 0-13), the paper's flat keys;
- layout 2 (:data:`OBS_LAYOUT`, issue 19): 40 entries, the clutter slots 14-39 appended.

Reward: minus the objective of the situation for the motion (:func:`throwing.objective.
evaluate`, the same function as ``throwing.objective``), so 0 when every term is 0: the paper's
terms plus, for a situation with clutter, the terms ``box``, ``ceiling``, ``ball_box``,
``ball_ceiling`` and ``basket``, whose ball-flight parts start from the release state of the
backend that threw (``sim=`` its result). Where the MuJoCo backend simulates a clutter
situation's solids as geoms and reports contacts, they add the ``contacts`` term, as in the
search's evaluator. The target enters it through the situation's landing window: its
``landing_tolerance``, 3 cm where it gives none (also for a situation of the paper's literal
objective, ``target_role = "condition"`` such as l1 and l2: an episode asks for its target, as a
suite cell does), the basket's inside for a basket; the observation's ``landing_tolerance`` entry is
the window in force. ``info``: ``objective``, ``terms`` (each of
:data:`TERM_NAMES`, 0 where the situation has no such term), ``released``, ``landing_x`` [m] (0
when there is no throw: the objective's own convention), ``release_time`` [s] (inf when there is
no throw), ``valid`` (a valid throw: released, landing in the target range, contact at t = 0,
inside Table I), ``validity`` (how far from valid, 0 iff valid: what the search adds to rank
candidates), ``solved`` (objective 0 and valid, the search's rule), ``target``, ``situation``
(its name). No info value is NaN, so seeded steps compare equal.

Situations with clutter enter like any other: in the constructor's ``situations`` (a reset
draws uniformly from them) or as ``reset(options={"situation": ...})`` (a name, a TOML path, a
dict or a :class:`~throwing.situation.Situation`); nothing here generates random clutter.

:class:`ThrowVectorEnv` runs N such environments with one batched backend call per step;
sub-environment i, seeded with ``seed + i``, gives exactly what ``Throw-v0`` seeded with
``seed + i`` gives (as ``SyncVectorEnv`` seeds them), in gymnasium's ``SyncVectorEnv`` info layout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import gymnasium as gym
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import objective
from ..backends import BACKENDS, get_backend
from ..errors import UserError, check_integer, check_number, check_real_array, check_target_range
from ..situation import Basket, Box, Situation, builtin_names
from ..spec import DEFAULT_SPEC, TaskSpec

#: Box slots in the observation (a situation with more boxes is refused, see the module docstring).
OBS_BOXES = 4
#: The observation layout (the module docstring's history); entries are only ever appended.
OBS_LAYOUT = 2
_BOX_COORDS = ("x0", "x1", "z0", "z1")
#: The observation's entries, in order.
OBS_FIELDS = (("target", "joint_angle_weight",
               "has_velocity_max", "velocity_max_0", "velocity_max_1", "velocity_max_2",
               "has_floor_min_height", "floor_min_height", "has_behind_x_min", "behind_x_min",
               "has_front_x_max", "front_x_max", "has_landing_tolerance", "landing_tolerance")
              + tuple(f for i in range(OBS_BOXES) for f in (f"has_box_{i}", *(f"box_{i}_{c}" for c in _BOX_COORDS)))
              + ("has_ceiling", "ceiling_z", "has_basket", "basket_x0", "basket_x1", "basket_height"))
#: Index of each entry of :data:`OBS_FIELDS`.
OBS_INDEX = {name: i for i, name in enumerate(OBS_FIELDS)}
#: The optional scalar limits, each a (has_, value) pair in the observation.
_SCALAR_LIMITS = ("floor_min_height", "behind_x_min", "front_x_max", "landing_tolerance")
#: Every objective term, reported in ``info["terms"]`` (0 where the situation has no such term):
#: the paper's, the clutter terms (:data:`throwing.objective.CLUTTER_TERMS`) and ``contacts``
#: (MuJoCo's count of contacts with a clutter situation's solids, where the backend reports it).
TERM_NAMES = (("joint_angle", "velocity", "floor", "behind", "front", "landing") + objective.CLUTTER_TERMS
              + ("contacts",))
#: Bounds of the observation's value entries (a situation outside them is refused): generous
#: boxes around the arm's workspace [m], speeds [rad/s] and the joint-angle weight. ``box``
#: bounds each box's x0, x1, z0, z1; ``basket`` its x0, x1 and height (the near wall stands in
#: front of the shoulder); a ceiling lies above the shoulder.
VALUE_BOUNDS = {"joint_angle_weight": (0.0, 1e3), "velocity_max": (0.0, 100.0), "floor_min_height": (-10.0, 10.0),
                "behind_x_min": (-10.0, 10.0), "front_x_max": (-10.0, 10.0), "landing_tolerance": (0.0, 10.0),
                "box": (-10.0, 10.0), "ceiling_z": (0.0, 10.0), "basket": (0.0, 10.0)}
#: The situations a reset draws from by default.
DEFAULT_SITUATIONS = tuple(builtin_names())


def encode(target, situation) -> np.ndarray:
    """The observation (40,) float32 of one context: target [m] and a Situation."""
    s = check_bounds(Situation.of(situation))
    return np.concatenate([[float(target)], _situation_row(s)]).astype(np.float32)


def _situation_row(s: Situation) -> np.ndarray:
    """Entries 1.. of the observation of `s` (checked by :func:`check_bounds`)."""
    row = [s.joint_angle_weight]
    row += [1.0, *s.velocity_max] if s.velocity_max is not None else [0.0, 0.0, 0.0, 0.0]
    for k in _SCALAR_LIMITS:
        v = s.tolerance if k == "landing_tolerance" else getattr(s, k)  # the window in force (3 cm by default)
        row += [0.0, 0.0] if v is None else [1.0, v]
    for i in range(OBS_BOXES):
        row += [1.0, *s.box[i].as_tuple()] if i < len(s.box) else [0.0] * 5
    row += [0.0, 0.0] if s.ceiling_z is None else [1.0, s.ceiling_z]
    b = s.basket
    row += [0.0] * 4 if b is None else [1.0, b.x0, b.x1, b.height]
    return np.asarray(row, dtype=np.float64)


def decode_observation(obs) -> tuple[float, Situation]:
    """(target [m], Situation) of one observation (40,); the inverse of :func:`encode`
    (up to float32 rounding; the name and description are not observed)."""
    o = np.asarray(obs, dtype=np.float64).reshape(-1)
    if o.shape != (len(OBS_FIELDS),):
        raise UserError(f"an observation has {len(OBS_FIELDS)} entries, got {o.shape}")
    at = OBS_INDEX
    kw = {"joint_angle_weight": float(o[at["joint_angle_weight"]])}
    if o[at["has_velocity_max"]] > 0.5:
        kw["velocity_max"] = tuple(float(o[at[f"velocity_max_{j}"]]) for j in range(3))
    for k in _SCALAR_LIMITS:
        if o[at[f"has_{k}"]] > 0.5:
            kw[k] = float(o[at[k]])
    kw["box"] = tuple(Box(*(float(o[at[f"box_{i}_{c}"]]) for c in _BOX_COORDS))
                      for i in range(OBS_BOXES) if o[at[f"has_box_{i}"]] > 0.5)
    if o[at["has_ceiling"]] > 0.5:
        kw["ceiling_z"] = float(o[at["ceiling_z"]])
    if o[at["has_basket"]] > 0.5:
        kw["basket"] = Basket(*(float(o[at[f"basket_{c}"]]) for c in ("x0", "x1", "height")))
    elif "landing_tolerance" not in kw:
        kw["target_role"] = "condition"  # no window observed and no basket: the paper's literal objective
    return float(o[0]), Situation(**kw)


def _bound_key(name: str) -> str:
    """The :data:`VALUE_BOUNDS` key of a value entry of :data:`OBS_FIELDS`."""
    for prefix in ("velocity_max", "box", "basket"):
        if name.startswith(prefix + "_"):
            return prefix
    return name


def observation_space(target_range) -> spaces.Box:
    """The Box of :data:`OBS_FIELDS`: the target in `target_range` [m], flags in [0, 1], values
    in :data:`VALUE_BOUNDS`."""
    low, high = [], []
    for name in OBS_FIELDS:
        lo, hi = (target_range if name == "target" else (0.0, 1.0) if name.startswith("has_")
                  else VALUE_BOUNDS[_bound_key(name)])
        low.append(lo)
        high.append(hi)
    return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)


def _values(s: Situation, key: str) -> tuple:
    v = getattr(s, key)
    if v is None:
        return ()
    if key == "box":
        return tuple(x for b in v for x in b.as_tuple())
    if key == "basket":
        return (v.x0, v.x1, v.height)
    return v if isinstance(v, tuple) else (v,)


def check_bounds(s: Situation) -> Situation:
    """`s` if the observation can describe it: at most :data:`OBS_BOXES` boxes and its values
    inside :data:`VALUE_BOUNDS`; a one-line UserError naming the limit or the key otherwise."""
    if len(s.box) > OBS_BOXES:
        raise UserError(f"situation '{s.name}' has {len(s.box)} boxes; Throw-v0's observation holds at most "
                        f"OBS_BOXES = {OBS_BOXES}")
    for key, (lo, hi) in VALUE_BOUNDS.items():
        if any(not lo <= x <= hi for x in _values(s, key)):
            v = getattr(s, key)
            v = [b.as_tuple() for b in v] if key == "box" else v
            raise UserError(f"situation '{s.name}': {key} = {v} is outside the observation's bounds [{lo}, {hi}]")
    return s


def _take(sim: dict, rows, n: int) -> dict:
    """The rows of a backend's result of n motions (per-motion arrays; totals as they are)."""
    return {k: v[rows] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == n else v for k, v in sim.items()}


#: Most environments one vector environment holds (each step simulates all of them at once).
MAX_ENVS = 1_000_000
#: Largest rendered frame (width, height) [px]: the MJCF model's off-screen framebuffer
#: (``<global offwidth offheight>``, :mod:`throwing.model`).
MAX_RENDER_SIZE = (1280, 720)


def _check_actions(actions, n, dim, what):
    """`actions` as an (n, dim) float64 array; UserError naming the argument where it has another
    shape, is complex or is not finite."""
    a = check_real_array(actions, what)
    want = (dim,) if n == 1 and a.ndim == 1 else (n, dim)
    if a.shape != want:
        raise UserError(f"{what} must have shape {(dim,) if n == 1 else (n, dim)}, got {a.shape}")
    if not np.isfinite(a).all():
        raise UserError(f"{what} must be finite")
    return a.reshape(n, dim)


class Task:
    """The batched core both the single and the vector environments use: contexts, observations,
    the action -> motion map and the evaluation of N throws in one backend call."""

    def __init__(self, backend="analytic", situations=None, target_range=None, spec: TaskSpec = DEFAULT_SPEC):
        if not isinstance(backend, str) or backend not in BACKENDS:
            raise UserError(f"unknown backend {backend!r} (choose from {', '.join(BACKENDS)})")
        self.spec, self.backend = _check_spec(spec), backend
        self.simulate = get_backend(backend)
        self._simulators: dict[int, object] = {}  # table index -> MuJoCo simulate with its solids
        names = DEFAULT_SITUATIONS if situations is None else situations
        if isinstance(names, (str, Path, Situation, dict)):
            names = [names]
        if not isinstance(names, (list, tuple)):
            raise UserError(f"situations must be a situation (a name, a TOML path, a dict or a Situation) "
                            f"or a list of them, got {type(names).__name__}")
        self.table: list[Situation] = []  # index -> Situation; the draw list comes first
        self._index: dict[Situation, int] = {}
        for s in names:
            try:
                self.situation_index(s)
            except UserError as e:
                raise UserError(f"situations: {e}") from None
        if not self.table:
            raise UserError("situations must name at least one situation")
        self.n_draw = len(self.table)
        self.target_range = self.check_range(target_range, spec.target_range)
        self._rows = []  # observation rows (39,) per table entry

    @staticmethod
    def check_range(r, default):
        """(lo, hi) [m]: two finite increasing distances in (0, 10) m, the generators' rule
        (:func:`throwing.errors.check_target_range`); `default` where `r` is None."""
        return check_target_range(default if r is None else r, "target_range")

    def situation_index(self, s) -> int:
        """Index of situation `s` (a name, a TOML path, a dict or a Situation) in the table."""
        s = Situation.of(s)
        if s is None:
            raise UserError("a situation is required")
        # an episode asks for the target: a situation of the paper's literal objective gets the default
        # window, as a suite cell does (throwing.cells.cell_situation)
        if s.target_role == "condition":
            from ..cells import cell_situation

            s = cell_situation(s)
        check_bounds(s)
        if s not in self._index:
            self._index[s] = len(self.table)
            self.table.append(s)
        return self._index[s]

    def check_target(self, t) -> float:
        """A reset's ``options["target"]``: one finite number inside the target range."""
        lo, hi = self.target_range
        t = check_number(t, "reset option 'target'")
        if not lo - 1e-12 <= t <= hi + 1e-12:
            raise UserError(f"target {t} m is outside the target range [{lo}, {hi}] m")
        return t

    def draw(self, u) -> tuple[np.ndarray, np.ndarray]:
        """Targets (N,) and situation indices (N,) from uniform numbers u (N, 2) in [0, 1)."""
        lo, hi = self.target_range
        u = np.asarray(u, dtype=np.float64).reshape(-1, 2)
        k = np.minimum((u[:, 1] * self.n_draw).astype(np.int64), self.n_draw - 1)
        return lo + (hi - lo) * u[:, 0], k

    def observe(self, targets, ks) -> np.ndarray:
        """Observations (N, 40) float32."""
        while len(self._rows) < len(self.table):
            self._rows.append(_situation_row(self.table[len(self._rows)]))
        rows = np.asarray(self._rows)[np.asarray(ks, dtype=np.int64)]
        return np.concatenate([np.asarray(targets, np.float64).reshape(-1, 1), rows], axis=1).astype(np.float32)

    def _groups(self, ks):
        """(simulate, rows) pairs covering the N motions: one batched call for all of them, except
        that on MuJoCo each clutter situation is simulated with its solids as geoms
        (``get_backend(..., situation=)``, as the search does), so in a call of its own."""
        if self.backend == "analytic" or not any(self.table[k].has_clutter for k in set(ks.tolist())):
            return [(self.simulate, np.arange(len(ks)))]
        out, plain = [], np.zeros(len(ks), dtype=bool)
        for k in np.unique(ks):
            rows = np.flatnonzero(ks == k)
            if not self.table[k].has_clutter:
                plain[rows] = True
                continue
            if k not in self._simulators:
                self._simulators[k] = get_backend(self.backend, situation=self.table[k])
            out.append((self._simulators[k], rows))
        if plain.any():
            out.insert(0, (self.simulate, np.flatnonzero(plain)))
        return out

    def evaluate(self, theta_init, weights, targets, ks) -> tuple[np.ndarray, dict]:
        """Rewards (N,) and info arrays (each (N,); ``terms``: a dict of (N,)) of N motions,
        simulated in one backend call (see :meth:`_groups`); the objective once per distinct
        situation, its clutter terms from that backend's release states."""
        n = len(theta_init)
        ks = np.asarray(ks, dtype=np.int64)
        targets = np.asarray(targets, dtype=np.float64)
        total = np.empty(n)
        terms = {k: np.zeros(n) for k in TERM_NAMES}
        released, valid = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        landing, release_time, validity = np.full(n, np.nan), np.full(n, np.inf), np.empty(n)
        for simulate, rows in self._groups(ks):
            th, w = theta_init[rows], weights[rows]
            sim = simulate(th, w, self.spec)
            rel = np.asarray(sim["released"], dtype=bool) & np.isfinite(sim["landing_x"])
            land = np.where(rel, sim["landing_x"], np.nan)
            for k in np.unique(ks[rows]):
                sub = np.flatnonzero(ks[rows] == k)
                part = sim if len(sub) == len(rows) else _take(sim, sub, len(rows))
                with np.errstate(invalid="ignore", over="ignore"):
                    tot, tm = objective.evaluate(th[sub], w[sub], self.table[k], self.spec, landing_x=land[sub],
                                                 target=targets[rows[sub]], sim=part)
                contacts = objective.contact_term(part)  # MuJoCo's physical judge, as search.engine.Evaluator
                if contacts is not None:
                    tm["contacts"] = contacts
                    tot = tot + contacts
                total[rows[sub]] = tot
                for name, v in tm.items():
                    terms[name][rows[sub]] = v
            released[rows], landing[rows] = rel, land
            release_time[rows] = np.where(rel, np.asarray(sim["release_time"], dtype=np.float64), np.inf)
            valid[rows] = np.asarray(sim["valid"], dtype=bool)
            validity[rows] = objective.validity_term(sim, land, self.spec)
        info = {
            "objective": total,
            "terms": terms,
            "released": released,
            "landing_x": np.where(released, landing, 0.0),
            "release_time": release_time,
            "valid": valid,
            "validity": validity,
            "solved": (total <= 0) & valid,
            "target": targets.copy(),
            "situation": np.array([self.table[k].name for k in ks], dtype=object),
        }
        return -total, info


class MotionDecoder:
    """Action (N, 33) in [-1, 1] -> theta_init (N, 3), weights (N, 3, J), affinely."""

    def __init__(self, spec: TaskSpec = DEFAULT_SPEC):
        lo, hi = spec.array("joint_min"), spec.array("joint_max")
        wlo, whi = spec.weight_range
        nw = spec.n_joints * spec.n_primitives
        self.spec = spec
        self.centre = np.concatenate([(lo + hi) / 2, np.full(nw, (wlo + whi) / 2)])
        self.half = np.concatenate([(hi - lo) / 2, np.full(nw, (whi - wlo) / 2)])
        self.action_space = spaces.Box(-1.0, 1.0, (spec.motion_dim,), dtype=np.float32)
        self.target_range = spec.target_range

    def __call__(self, actions, targets):
        from ..fileio import unflatten

        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1, self.spec.motion_dim), -1.0, 1.0)
        th, w = unflatten(self.centre + self.half * a, self.spec)
        return np.ascontiguousarray(th), np.ascontiguousarray(w)

    def encode(self, theta_init, weights):
        """The action (N, 33) of motions (the inverse map; outside [-1, 1] where out of range)."""
        from ..fileio import flatten

        return (flatten(theta_init, weights) - self.centre) / self.half


def _scalar_info(info: dict, i: int = 0) -> dict:
    """Row i of a batched info dict as Python scalars (what a single environment returns)."""
    out = {}
    for k, v in info.items():
        if isinstance(v, dict):
            out[k] = _scalar_info(v, i)
        elif v.dtype == object:
            out[k] = v[i]
        elif v.dtype == bool:
            out[k] = bool(v[i])
        else:
            out[k] = float(v[i])
    return out


def _vector_info(info: dict) -> dict:
    """A batched info dict in SyncVectorEnv's layout: every key beside a ``_key`` mask."""
    out = {}
    for k, v in info.items():
        out[k] = _vector_info(v) if isinstance(v, dict) else v
        n = len(next(iter(v.values()))) if isinstance(v, dict) else len(v)
        out[f"_{k}"] = np.ones(n, dtype=bool)
    return out


def _check_seed(seed, what="seed"):
    """A reset's seed: None or an integer >= 0 (a numpy integer too), as a Python int; UserError
    naming `what` otherwise (Gymnasium's own check takes Python ints only)."""
    return None if seed is None else check_integer(seed, what, 0)


def _check_spec(spec) -> TaskSpec:
    if not isinstance(spec, TaskSpec):
        raise UserError(f"spec must be a TaskSpec, got {type(spec).__name__}")
    return spec


def _options(options):
    from collections.abc import Mapping

    if options is not None and not isinstance(options, Mapping):
        raise UserError(f"reset options must be a dict (keys target, situation), got {type(options).__name__}")
    options = dict(options or {})
    unknown = set(options) - {"target", "situation"}
    if unknown:
        raise UserError(f"unknown reset option(s) {sorted(unknown)} (allowed: target, situation)")
    return options


class ThrowEnv(gym.Env):
    """``throwing/Throw-v0``; see the module docstring.

    Args:
        backend: 'analytic' (default) or 'mujoco'.
        situations: names, TOML paths, dicts or Situations a reset draws from uniformly
            (default: the built-ins, :data:`DEFAULT_SITUATIONS`).
        target_range: (lo, hi) [m] a reset draws the target from (default: the spec's): two finite
            increasing distances in (0, 10) m, the generators' rule (:func:`throwing.errors.check_target_range`).
        render_mode: None or 'rgb_array' (a snapshot sheet of the last throw, :mod:`throwing.render`).
        width, height: size of a rendered frame [px], integers up to :data:`MAX_RENDER_SIZE`
            (checked here, whatever the render_mode).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, backend="analytic", situations=None, target_range=None, render_mode=None,
                 width=480, height=272, spec: TaskSpec = DEFAULT_SPEC):
        if render_mode not in (None, "rgb_array"):
            raise UserError(f"unknown render_mode '{render_mode}' (None or 'rgb_array')")
        self.width = check_integer(width, "width", 1, MAX_RENDER_SIZE[0])  # a frame's size: here, not at render
        self.height = check_integer(height, "height", 1, MAX_RENDER_SIZE[1])
        self.decoder = self._make_decoder(_check_spec(spec))
        self.task = Task(backend, situations, self.decoder.target_range if target_range is None else target_range,
                         spec)
        self.observation_space = observation_space(self.task.target_range)
        self.action_space = self.decoder.action_space
        self.render_mode = render_mode
        self._scenes = {}
        self._context = None
        self._last = None

    def _make_decoder(self, spec):
        return MotionDecoder(spec)

    # -------------------------------------------------------------- gymnasium API
    def reset(self, *, seed=None, options=None):
        super().reset(seed=_check_seed(seed))
        options = _options(options)
        t, k = self.task.draw(self.np_random.random(2))
        t, k = float(t[0]), int(k[0])
        if "target" in options:
            t = self.task.check_target(options["target"])
        if "situation" in options:
            k = self.task.situation_index(options["situation"])
        self._context = (t, k)
        self._last = None
        return self.task.observe([t], [k])[0], {"situation": self.task.table[k].name}

    def step(self, action):
        if self._context is None:
            raise UserError("call reset() before step()")
        t, k = self._context
        th, w = self.decoder(_check_actions(action, 1, self.action_space.shape[0], "action"), np.array([t]))
        reward, info = self.task.evaluate(th, w, [t], [k])
        self._last = (th[0], w[0], t, k)
        return self.task.observe([t], [k])[0], float(reward[0]), True, False, _scalar_info(info)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .. import render

        t, k = self._context if self._context is not None else (None, 0)
        sit = self.task.table[k]
        if k not in self._scenes:
            self._scenes[k] = render.Scene(self.task.spec, sit if sit.has_geometry() else None,
                                           self.width, self.height)
        sc = self._scenes[k]
        if self._last is None:  # before a throw: the arm at rest at the centre of the action box
            th, w = self.decoder(np.zeros((1,) + self.action_space.shape), np.array([t or 0.0]))
            return sc.frame(th[0], render.rest_ball(th[0], self.task.spec), target=t)
        th, w, t, _ = self._last
        return sc.sheet(render.throw_of(th, w, self.task.backend, self.task.spec), target=t)

    def close(self):
        for sc in self._scenes.values():
            sc.close()
        self._scenes = {}


class ThrowVectorEnv(VectorEnv):
    """N ``Throw-v0`` environments stepped by one batched backend call (``gymnasium.make_vec(...,
    vectorization_mode="vector_entry_point")``).

    autoreset_mode: SAME_STEP (default; a step throws in every sub-environment and returns the
    next contexts, the thrown ones in ``info["final_obs"]`` / ``info["final_info"]``) or NEXT_STEP
    (a step returns the throw; the step after it starts new episodes and ignores its actions).
    Other keywords: as :class:`ThrowEnv` (no rendering).
    """

    single_env_class = ThrowEnv

    def __init__(self, num_envs: int = 1, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or not 1 <= num_envs <= MAX_ENVS:
            raise UserError(f"num_envs must be an integer from 1 to {MAX_ENVS:,}, got {num_envs!r}")
        if kwargs.get("render_mode") is not None:
            raise UserError("the vector environment does not render (use the single environment)")
        try:
            mode = AutoresetMode(autoreset_mode) if not isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        except (TypeError, ValueError):
            raise UserError(f"autoreset_mode must be SAME_STEP or NEXT_STEP, got {autoreset_mode!r}"[:200]) from None
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
            raise UserError(f"autoreset_mode must be SAME_STEP or NEXT_STEP, got {mode}")
        self.env = self.single_env_class(**kwargs)  # spaces, task and decoder (never stepped itself)
        self.task, self.decoder = self.env.task, self.env.decoder
        self.num_envs = int(num_envs)
        self.metadata = {"autoreset_mode": mode}
        self.render_mode = None
        self.single_observation_space = self.env.observation_space
        self.single_action_space = self.env.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = None
        self._targets = self._ks = None
        self._needs_reset = False

    def _draw(self):
        # One stream per sub-environment (seed + i), exactly as Throw-v0's own draws: a loop over
        # the N generators (2 numbers each), not over motions.
        return self.task.draw(np.array([r.random(2) for r in self._rngs]))

    def reset(self, *, seed=None, options=None):
        from gymnasium.utils import seeding

        n = self.num_envs
        if seed is not None or self._rngs is None:
            if seed is None:
                seeds = [None] * n
            elif isinstance(seed, (list, tuple, np.ndarray)):
                seeds = [_check_seed(s, "seed") for s in (seed.tolist() if isinstance(seed, np.ndarray) else seed)]
            else:
                seeds = [_check_seed(seed, "seed") + i for i in range(n)]
            if len(seeds) != n:
                raise UserError(f"reset(seed=...) needs {n} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        options = _options(options)
        t, k = self._draw()
        if "target" in options:
            v = check_real_array(options["target"], "reset option 'target'")
            if v.ndim > 1 or v.ndim == 1 and len(v) not in (1, n):
                raise UserError(f"reset option 'target' needs 1 or {n} numbers, got shape {v.shape}")
            t = np.array([self.task.check_target(x) for x in np.broadcast_to(v, (n,))])
        if "situation" in options:
            s = options["situation"]
            s = [s] * n if isinstance(s, (str, Situation, dict)) or not hasattr(s, "__len__") else list(s)
            if len(s) != n:
                raise UserError(f"reset option 'situation' needs 1 or {n} entries, got {len(s)}")
            k = np.array([self.task.situation_index(v) for v in s])
        self._targets, self._ks = t, k
        self._needs_reset = False
        names = np.array([self.task.table[i].name for i in k], dtype=object)
        return self.task.observe(t, k), _vector_info({"situation": names})

    def step(self, actions):
        if self._targets is None:
            raise UserError("call reset() before step()")
        n = self.num_envs
        if self._needs_reset:  # NEXT_STEP: this step only starts the new episodes
            self._targets, self._ks = self._draw()
            self._needs_reset = False
            names = np.array([self.task.table[i].name for i in self._ks], dtype=object)
            return (self.task.observe(self._targets, self._ks), np.zeros(n), np.zeros(n, bool), np.zeros(n, bool),
                    _vector_info({"situation": names}))
        th, w = self.decoder(_check_actions(actions, n, self.single_action_space.shape[0], "actions"), self._targets)
        rewards, info = self.task.evaluate(th, w, self._targets, self._ks)
        obs = self.task.observe(self._targets, self._ks)
        term, trunc = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
        if self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP:
            self._needs_reset = True
            return obs, rewards, term, trunc, _vector_info(info)
        final_obs = np.empty(n, dtype=object)
        final_obs[:] = list(obs)
        self._targets, self._ks = self._draw()
        names = np.array([self.task.table[i].name for i in self._ks], dtype=object)
        infos = _vector_info({"situation": names})
        infos.update({"final_obs": final_obs, "_final_obs": np.ones(n, dtype=bool),
                      "final_info": _vector_info(info), "_final_info": np.ones(n, dtype=bool)})
        return self.task.observe(self._targets, self._ks), rewards, term, trunc, infos

    def close_extras(self, **kwargs):
        self.env.close()
