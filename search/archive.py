"""The planner's archive of throws, and screening it against a room in one vectorised pass.

The archive holds the *seed throws* -- a fixed, diverse subset of the stored dataset throws shipped
with the package (:data:`SEED_FILE`, made by :func:`build_seed`; reproducible) -- and, where the
planner is given an archive file (``--archive PATH``, :mod:`search.plan_store`), every plan it has
made there that was clean on MuJoCo.

Each throw's swept geometry is computed once, when the archive is loaded (:class:`Features`):
its analytic landing and release state, the extremes of its joints' points and speeds (the paper's
flat limits are exactly zero where the extremes are inside them), and per chunk of
:data:`CHUNK` sample times the bounding box of each of the arm's capsule groups and of the carried
ball. :meth:`Archive.screen` ranks every archived throw against a room from those features alone
(bounding-box overlaps with the solids, the exact necessary condition of the ball's flight meeting
a box, the flat limits, the landing window) and then computes the room's exact objective for the
best :data:`EXACT` of them. Like the lookup baselines' ranking of the stored throws, screening is
not counted as simulated motions: the throws' landings and release states are their stored
properties (``search/baselines.py``; docs/rooms.md, "Counting").
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from throwing import fileio, geometry
from throwing.errors import UserError
from throwing.contract import FieldError
from throwing.spec import DEFAULT_SPEC, TaskSpec

#: The shipped seed throws (float32 motions; landings are recomputed on load).
SEED_FILE = Path(__file__).with_name("archive_seed.npz")
#: Seed throws of :func:`build_seed` (a few MB in git).
SEED_SIZE = 30_000
#: Sample times per bounding-box chunk of a throw's sweep.
CHUNK = 10
#: Archived throws whose exact objective :meth:`Archive.screen` computes (the best-screened ones).
EXACT = 256
#: Throws per block when features are computed (bounds the (block, 3, K) arrays).
BLOCK = 4096


@dataclass
class Features:
    """What screening needs of N throws (numpy, float32 unless said)."""

    landing: np.ndarray  # (N,) float64 analytic landing [m], NaN: none
    valid: np.ndarray  # (N,) bool
    release_pos: np.ndarray  # (N, 2) float64
    release_vel: np.ndarray  # (N, 2) float64
    flight_time: np.ndarray  # (N,) float64, to z = ball_radius
    apex: np.ndarray  # (N,) ball's highest centre in flight [m]
    min_x: np.ndarray  # (N,) least x of elbow, wrist, tip over t in [0, T)
    max_x: np.ndarray
    min_z: np.ndarray
    max_speed: np.ndarray  # (N, 3) largest |qd| per joint
    arm_top: np.ndarray  # (N,) highest point of any capsule (with its radius)
    arm_boxes: np.ndarray  # (N, C, G, 4) per chunk and capsule group: x0, x1, z0, z1 (inflated by the radius)
    ball_boxes: np.ndarray  # (N, C, 4) the carried ball's box per chunk (NaN after the release)


#: The arm's capsule groups of :attr:`Features.arm_boxes`: link 1, link 2, link 3 and the bowl.
GROUPS = 3


def features(motions, spec: TaskSpec = DEFAULT_SPEC) -> Features:
    """:class:`Features` of motions (N, 33), in blocks of :data:`BLOCK`. The capsule groups' boxes
    are those of their end points widened by the link radius (link 3's by the bowl's reach,
    :func:`throwing.geometry.tip_reach`): each holds its group's capsules."""
    from throwing import analytic, kinematics

    x = np.asarray(motions, dtype=np.float64)
    parts = []
    t = spec.times[:-1]
    k = len(t)
    c = -(-k // CHUNK)
    pad = c * CHUNK - k
    r, g = spec.ball_radius, spec.gravity
    widen = (spec.link_radius, spec.link_radius, geometry.tip_reach(spec) + spec.link_radius)

    def chunked(v, fn):  # (n, ..., K) -> (n, ..., C) by fn over each chunk (edge-padded)
        v = np.concatenate([v, np.repeat(v[..., -1:], pad, axis=-1)], axis=-1) if pad else v
        return fn(v.reshape(*v.shape[:-1], c, CHUNK), axis=-1)

    for i in range(0, len(x), BLOCK):
        th, w = fileio.unflatten(x[i:i + BLOCK], spec)
        th, w = np.ascontiguousarray(th), np.ascontiguousarray(w)
        sim = analytic.simulate(th, w, spec, threads=1)
        q, qd, _ = kinematics.joint_trajectory(th, w, spec, t=t)
        pts = kinematics.points(q, spec)  # (n, 3, 2, K): elbow, wrist, tip
        n = len(th)
        shoulder = np.broadcast_to(np.array([0.0, spec.shoulder_height])[None, :, None], (n, 2, k))
        ends = [shoulder, pts[:, 0], pts[:, 1], pts[:, 2]]
        boxes = np.empty((n, c, GROUPS, 4), dtype=np.float32)
        for gi in range(GROUPS):
            a, b = ends[gi], ends[gi + 1]
            boxes[:, :, gi, 0] = chunked(np.minimum(a[:, 0], b[:, 0]), np.min) - widen[gi]
            boxes[:, :, gi, 1] = chunked(np.maximum(a[:, 0], b[:, 0]), np.max) + widen[gi]
            boxes[:, :, gi, 2] = chunked(np.minimum(a[:, 1], b[:, 1]), np.min) - widen[gi]
            boxes[:, :, gi, 3] = chunked(np.maximum(a[:, 1], b[:, 1]), np.max) + widen[gi]
        tip = pts[:, 2]  # the seated ball's centre
        ri = np.where(sim["release_index"] < 0, k, sim["release_index"])
        carry = np.arange(k)[None, :] < ri[:, None]
        ball = np.full((n, c, 4), np.nan, dtype=np.float32)
        big = np.float64(1e9)
        ball[..., 0] = chunked(np.where(carry, tip[:, 0], big), np.min) - r
        ball[..., 1] = chunked(np.where(carry, tip[:, 0], -big), np.max) + r
        ball[..., 2] = chunked(np.where(carry, tip[:, 1], big), np.min) - r
        ball[..., 3] = chunked(np.where(carry, tip[:, 1], -big), np.max) + r
        ball[ball[..., 0] > ball[..., 1]] = np.nan  # chunks after the release: no carried ball
        p0, v0 = sim["release_pos"], sim["release_vel"]
        rel = np.isfinite(p0[:, 0])
        vz, z0 = np.where(rel, v0[:, 1], 0.0), np.where(rel, np.maximum(p0[:, 1] - r, 0.0), 0.0)
        tf = np.where(rel, (vz + np.sqrt(vz * vz + 2.0 * g * z0)) / g, 0.0)
        apex = np.where(rel, geometry.flight_apex(np.nan_to_num(p0), np.nan_to_num(v0), tf, g), -np.inf)
        top = np.maximum(boxes[..., 3].max(axis=(1, 2)), spec.shoulder_height + spec.link_radius)
        parts.append(dict(
            landing=np.asarray(sim["landing_x"], dtype=np.float64), valid=np.asarray(sim["valid"], dtype=bool),
            release_pos=p0, release_vel=v0, flight_time=tf, apex=apex.astype(np.float32),
            min_x=pts[:, :, 0].min(axis=(1, 2)).astype(np.float32), max_x=pts[:, :, 0].max(axis=(1, 2)).astype(np.float32),
            min_z=pts[:, :, 1].min(axis=(1, 2)).astype(np.float32),
            max_speed=np.abs(qd).max(axis=2).astype(np.float32), arm_top=top.astype(np.float32), arm_boxes=boxes,
            ball_boxes=ball))
    return Features(**{key: np.concatenate([p[key] for p in parts]) for key in parts[0]}) if parts else None


def _overlap(boxes, solid):
    """(...,) how deep the boxes (..., 4) [x0, x1, z0, z1] reach into the solid (x0, x1, z0, z1) [m]:
    the least of the four overlaps, 0 where they are apart (NaN boxes: apart)."""
    x0, x1, z0, z1 = solid
    with np.errstate(invalid="ignore"):
        d = np.minimum(np.minimum(boxes[..., 1] - x0, x1 - boxes[..., 0]),
                       np.minimum(boxes[..., 3] - z0, z1 - boxes[..., 2]))
        d = np.minimum(d, min(x1 - x0, z1 - z0))  # a box inside the solid reaches at most its size
    return np.where(d > 0, d, 0.0)


def _flight_lack(f: Features, solid, r, g):
    """(N,) how far the ball's flight misses clearing the solid [m]: over the solid's x range (widened
    by the ball's radius, and cut at the landing) the parabola must pass above its top or below its
    underside by the ball's radius; the lesser shortfall of the two, 0 where it clears."""
    x0, x1, z0, z1 = solid
    p, v = np.nan_to_num(f.release_pos), np.nan_to_num(f.release_vel)
    vx = np.where(np.abs(v[:, 0]) > 1e-9, v[:, 0], 1e-9)
    land = np.where(np.isfinite(f.landing), f.landing, p[:, 0])
    a, b = np.maximum(x0 - r, np.minimum(p[:, 0], land)), np.minimum(x1 + r, np.maximum(p[:, 0], land))
    meets = a < b
    z = lambda x: p[:, 1] + v[:, 1] * (x - p[:, 0]) / vx - 0.5 * g * ((x - p[:, 0]) / vx) ** 2
    xc = np.clip(p[:, 0] + v[:, 0] * v[:, 1] / g, a, b)  # the apex, where it lies inside [a, b]
    lo, hi = np.minimum(z(a), z(b)), np.maximum(np.maximum(z(a), z(b)), z(xc))
    over = np.maximum(z1 + r - lo, 0.0)  # to pass above it
    under = np.maximum(hi - (z0 - r), 0.0) if z0 > 0 else np.inf  # to pass below it (off the floor only)
    return np.where(meets & f.valid, np.minimum(over, under), 0.0)


def screen_scores(f: Features, situation, target, spec: TaskSpec = DEFAULT_SPEC):
    """A ranking score per throw (N,) [m], 0 where the features show nothing in the way (a necessary
    condition of a zero objective; the exact objective decides): the flat limits' largest
    violations, how deep the bounding boxes of the arm and the carried ball reach into the solids,
    how far the ball's flight misses clearing each solid, the ceiling, and the distance of the
    landing from the window; +inf for no valid throw."""
    s = situation
    score = np.zeros(len(f.landing))
    if s.behind_x_min is not None:
        score += np.maximum(s.behind_x_min - f.min_x, 0.0)
    if s.front_x_max is not None:
        score += np.maximum(f.max_x - s.front_x_max, 0.0)
    if s.floor_min_height is not None:
        score += np.maximum(s.floor_min_height - f.min_z, 0.0)
    if s.velocity_max is not None:
        score += np.maximum(f.max_speed - np.asarray(s.velocity_max, dtype=np.float32)[None], 0.0).sum(1)
    solids = geometry.solid_boxes(s, spec)
    r = spec.ball_radius
    for box in solids:
        score += _overlap(f.arm_boxes, box).sum(axis=(1, 2)) + _overlap(f.ball_boxes, box).sum(axis=1)
        score += _flight_lack(f, box, r, spec.gravity)
    if s.ceiling_z is not None:
        score += np.maximum(f.arm_top - s.ceiling_z, 0.0) + np.maximum(f.apex + r - s.ceiling_z, 0.0)
    window = s.window(target, spec)
    x = np.where(np.isfinite(f.landing), f.landing, 0.0)
    if window is not None:
        score += np.maximum(window[0] - x, 0.0) + np.maximum(x - window[1], 0.0)
    else:
        score += 0.01 * np.abs(x - target)  # the paper's rule: no window, nearer the target first
    return np.where(f.valid, score, np.inf)


#: Version of the cached features (another version is computed again).
FEATURES_FORMAT = 1


def cached_features(motions, spec: TaskSpec = DEFAULT_SPEC) -> Features:
    """:func:`features`, kept in the cache folder (``THROWING_CACHE``) under the hash of the motions,
    the spec and :data:`FEATURES_FORMAT`: a later load of the same throws reads them in milliseconds.
    A damaged or foreign cache file is computed again; a cache that cannot be written is skipped."""
    from throwing.environment import cache_dir

    folder = cache_dir()
    if folder is None or not len(motions):
        return features(motions, spec)
    key = hashlib.sha256(np.ascontiguousarray(motions, dtype=np.float64).tobytes()
                         + spec.fingerprint().encode() + str(FEATURES_FORMAT).encode()).hexdigest()[:32]
    path = folder / f"archive-features-{key}.npz"
    names = [f.name for f in fields(Features)]
    if path.is_file():
        try:
            d = fileio.load_npz(path, "archive features cache")
            if d["meta"].get("key") == key and all(n in d for n in names) and len(d["landing"]) == len(motions):
                return Features(**{n: np.asarray(d[n]) for n in names})
        except (UserError, KeyError, AttributeError, ValueError, TypeError):
            pass
    f = features(motions, spec)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fileio.save_npz(path, meta={"key": key, "about": "search.archive features (a cache; safe to delete)"},
                        **{n: getattr(f, n) for n in names})
    except (UserError, OSError):
        pass  # a read-only home: no cache, the answer is the same
    return f


class Archive:
    """Archived throws (the seed throws, plus the clean plans of an archive file) and their features.

    Safe to share between threads (the service's ``--threads`` searches): :meth:`refresh` appends
    under a lock and replaces the pair (motions, features) at once, and :meth:`screen` reads one
    pair. Rows are only appended, so an index into :attr:`motions` stays valid."""

    def __init__(self, motions, spec: TaskSpec = DEFAULT_SPEC, source="seed", store=None, cache=True):
        import threading

        self.spec = spec
        motions = np.ascontiguousarray(np.asarray(motions, dtype=np.float64))
        self._state = (motions, (cached_features if cache else features)(motions, spec))
        self._lock = threading.Lock()
        self.source = source
        self.store = store
        self.plans = 0

    @property
    def motions(self) -> np.ndarray:
        return self._state[0]

    @property
    def features(self) -> Features:
        return self._state[1]

    @classmethod
    def load(cls, store=None, seed_file=SEED_FILE, spec: TaskSpec = DEFAULT_SPEC) -> "Archive":
        """The seed throws of `seed_file` plus, where `store` (:class:`search.plan_store.PlanStore`)
        is given, its plans that were clean on MuJoCo (:meth:`refresh` adds later ones)."""
        arch = cls(load_seed(seed_file), spec, source=str(seed_file), store=store)
        arch.last_plan = 0
        arch.refresh()
        return arch

    def refresh(self) -> int:
        """Add the store's clean plans recorded since the last call (their features computed now);
        returns how many were added."""
        if self.store is None:
            return 0
        with self._lock:  # two threads refreshing at once mixed the fields of two lengths (a 500 under a flood)
            ids, extra, _, _ = self.store.motions(clean_only=True, since_id=getattr(self, "last_plan", 0))
            new = ids > getattr(self, "last_plan", 0)
            if not new.any():
                return 0
            more = features(extra[new], self.spec)
            motions, old = self._state
            self._state = (np.concatenate([motions, extra[new]]),
                           Features(**{f.name: np.concatenate([getattr(old, f.name), getattr(more, f.name)])
                                       for f in fields(Features)}))
            self.last_plan = int(ids[new].max())
            self.plans += int(new.sum())
            return int(new.sum())

    def __len__(self):
        return len(self.motions)

    def screen(self, situation, target, k: int = EXACT):
        """The best `k` archived throws for the room: (indices (M,), exact objective (M,), validity (M,))
        sorted by the exact objective (the room's terms and window, plus the validity term)."""
        from throwing import analytic, objective

        motions, feats = self._state  # one consistent pair, whatever another thread appends meanwhile
        score = screen_scores(feats, situation, target, self.spec)
        finite = np.flatnonzero(np.isfinite(score))
        if not len(finite):
            return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
        # the best-screened throws and those landing nearest the target (where every throw meets a
        # solid, the screen's depths rank them less well than the exact terms do)
        near = finite[np.argsort(np.abs(feats.landing[finite] - target), kind="stable")[:k]]
        top = np.unique(np.concatenate([finite[np.argsort(score[finite], kind="stable")[:k]], near]))
        th, w = fileio.unflatten(motions[top], self.spec)
        th, w = np.ascontiguousarray(th), np.ascontiguousarray(w)
        sim = analytic.simulate(th, w, self.spec, threads=1)
        with np.errstate(invalid="ignore", over="ignore"):
            total, _ = objective.evaluate(th, w, situation, self.spec, landing_x=sim["landing_x"], target=target,
                                          sim=sim)
        vterm = objective.validity_term(sim, sim["landing_x"], self.spec)
        total = np.where(np.isfinite(total), total, np.inf)
        order = np.lexsort((score[top], total + vterm))
        return top[order], total[order], vterm[order]


def load_seed(path=SEED_FILE) -> np.ndarray:
    """The seed throws (M, 33) float64 of a seed file (:func:`build_seed`)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"the planner's seed throws {path} are missing (throwing archive seed, or reinstall)")
    d = fileio.load_npz(path, "seed archive")
    x = fileio.array(d, "motions", str(path), shape=(None, DEFAULT_SPEC.motion_dim))
    return np.asarray(x, dtype=np.float64)


def build_seed(data, out=SEED_FILE, n: int = SEED_SIZE, seed: int = 0):
    """Write the seed file: `n` stored throws of dataset `data` drawn at random (seed `seed`), as
    float32 motions (their landings are recomputed from these numbers when loaded)."""
    from training.dataset import load_dataset

    th, w, x, meta = load_dataset(data)
    if n > len(x):
        raise FieldError("n", f"{n} is more than the dataset's {len(x)} throws")
    pick = np.sort(np.random.default_rng(seed).choice(len(x), n, replace=False))
    motions = fileio.flatten(th[pick], w[pick]).astype(np.float32)
    digest = hashlib.sha256(motions.tobytes()).hexdigest()[:16]
    fileio.save_npz(out, meta={"source": str(data), "n": int(n), "seed": int(seed), "sha256": digest,
                               "about": "the planner's seed throws (search/archive.py)"}, motions=motions,
                    compress=True)
    return {"out": str(out), "n": int(n), "seed": int(seed), "sha256": digest}


_DEFAULT = {}


def default(spec: TaskSpec = DEFAULT_SPEC, store=None) -> Archive:
    """The seed archive (plus the clean plans of `store`, a :class:`search.plan_store.PlanStore`),
    loaded once per process and store (its features take seconds to compute, then come from the
    cache); a store's archive is refreshed with its new plans on every call."""
    key = (spec.fingerprint(), None if store is None else str(store.path))
    if key not in _DEFAULT:
        _DEFAULT[key] = Archive.load(store=store, spec=spec)
    elif store is not None:
        _DEFAULT[key].refresh()
    return _DEFAULT[key]


def record(store, summary: dict, situation, target, motion, seconds) -> int | None:
    """Record a plan's answer in `store` (None: nothing); returns the row's id."""
    if store is None:
        return None
    row = {"situation": situation.to_toml_dict(), "target": float(target), "motion": [float(v) for v in motion],
           "solved": bool(summary["solved"]), "clean_on_mujoco": summary.get("clean_on_mujoco"),
           "landing_x": summary.get("landing_x"), "landing_x_mujoco": (summary.get("mujoco") or {}).get("landing_x"),
           "evaluations": int(summary["evaluations"]), "method": summary.get("method") or "plan",
           "backend": summary.get("backend") or "analytic", "seed": int(summary.get("seed") or 0),
           "generator": summary.get("generator"), "seconds": float(seconds)}
    return store.record(row)
