"""The paper's situation objectives: hinge penalties summed over the sample times.

l = sum_{t=0}^{T-dt} [ w_x l_x + l_xdot + l_flr + l_lim1 + l_lim2 ] (+ landing term once).
Each hinge is max(violation, 0) in metres or radians, summed over joints or over the
points elbow, wrist, tip. The kinematic terms come from the closed-form trajectory.

Clutter (beyond the paper; the geometry is :mod:`throwing.geometry`). A situation with boxes, a
ceiling or a basket adds one hinge term for each, each exactly 0 when that constraint holds:

- ``box``: the arm's capsules (links and bowl) into the solids (boxes and basket walls), the
  penetration depths [m] summed over capsules, solids and the sample times t = 0 .. T - dt;
- ``ceiling``: how far the arm's capsules rise above ``ceiling_z``, summed the same way;
- ``ball_box``: the ball (a disc of ``ball_radius``) into the boxes, summed over the sample times
  while it is in the bowl and over its flight sampled every :data:`throwing.geometry.FLIGHT_DT`;
- ``ball_ceiling``: how far the ball rises above the ceiling, in the bowl (summed) and at the
  apex of its flight (exact);
- ``basket``: the ball into the basket's walls (as ``ball_box``), plus how far its landing lies
  outside the basket's inside.

The flight starts from the release state of whichever backend ran the throw (``sim``) and follows
the exact parabola until the ball touches the floor (its centre at z = ball_radius).

The objective is pure task code (kinematics and a situation), so it lives in the core: the
search (``throwing.objective`` re-exports this module), the dataset, the coverage battery and the
Gymnasium environments (:mod:`throwing.envs`) all evaluate this one definition.
"""

from __future__ import annotations

import numpy as np

from . import geometry, kinematics
from .situation import Situation
from .spec import DEFAULT_SPEC, TaskSpec


def _hinge(x):
    return geometry.ops_for(x).relu(x)


def penalty_terms(q, qd, pts, situation: Situation, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Per-term penalties (each (N,)) of trajectories sampled at t = 0 .. T - dt.

    Args: q, qd: (N, 3, K') [rad, rad/s]; pts: (N, 3, 2, K') elbow/wrist/tip x, z [m]. numpy
    arrays, or torch tensors (the same terms, differentiable: gradient search).
    """
    xp = geometry.ops_for(q)
    arr = (lambda a: a) if xp is geometry._NumpyOps else (lambda a: xp._t(np.asarray(a), q))
    lo, hi = arr(spec.array("joint_min")[None, :, None]), arr(spec.array("joint_max")[None, :, None])
    terms = {"joint_angle": situation.joint_angle_weight * (_hinge(lo - q) + _hinge(q - hi)).sum(axis=(1, 2))}
    zero = 0.0 * q[:, 0, 0]
    if situation.velocity_max is not None:
        vmax = arr(np.asarray(situation.velocity_max)[None, :, None])
        terms["velocity"] = _hinge(xp.abs(qd) - vmax).sum(axis=(1, 2))
    else:
        terms["velocity"] = zero
    x, z = pts[:, :, 0], pts[:, :, 1]
    terms["floor"] = zero if situation.floor_min_height is None else _hinge(situation.floor_min_height - z).sum(axis=(1, 2))
    terms["behind"] = zero if situation.behind_x_min is None else _hinge(situation.behind_x_min - x).sum(axis=(1, 2))
    terms["front"] = zero if situation.front_x_max is None else _hinge(x - situation.front_x_max).sum(axis=(1, 2))
    return terms


def landing_term(landing_x, target, situation: Situation):
    """max(|landing - target| - tolerance, 0), (N,), with the situation's window
    (:attr:`throwing.situation.Situation.tolerance`: its ``landing_tolerance``, else 3 cm; none for
    ``target_role = "condition"`` or a basket, whose term is its own); a motion without a throw counts
    as landing at x = 0."""
    xp = geometry.ops_for(landing_x)
    if situation.tolerance is None:
        return 0.0 * landing_x if xp is not geometry._NumpyOps else np.zeros(np.shape(landing_x))
    if xp is geometry._NumpyOps:
        landing_x = np.asarray(landing_x, dtype=np.float64)
        x = np.where(np.isfinite(landing_x), landing_x, 0.0)
    else:
        x = landing_x
    return _hinge(xp.abs(x - target) - situation.tolerance)


def kinematic_terms(theta_init, weights, situation: Situation, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Penalty terms of N motions from their closed-form trajectories (t = 0 .. T - dt)."""
    t = spec.times[:-1]
    q, qd, _ = kinematics.joint_trajectory(theta_init, weights, spec, t=t)
    return penalty_terms(q, qd, kinematics.points(q, spec), situation, spec)


#: The clutter terms, in the order :func:`clutter_terms` returns them.
CLUTTER_TERMS = ("box", "ceiling", "ball_box", "ball_ceiling", "basket")


def contact_term(sim):
    """MuJoCo's verdict on a clutter situation's solids as a term, (N,) or None where the backend
    reports no contacts (the analytic one): the steps at which the arm touches a solid, plus 1 where
    the ball touches one before it lands. A contact is a violation whatever the other terms say."""
    if "arm_obstacle_contacts" not in sim:
        return None
    return (np.asarray(sim["arm_obstacle_contacts"], dtype=float)
            + np.asarray(sim["ball_obstacle_contact"], dtype=float))


def clutter_term_names(situation: Situation) -> tuple[str, ...]:
    """The clutter terms a situation has (empty for the paper's flat keys)."""
    names = []
    if situation.box or situation.basket is not None:
        names.append("box")
    if situation.ceiling_z is not None:
        names += ["ceiling"]
    if situation.box:
        names.append("ball_box")
    if situation.ceiling_z is not None:
        names.append("ball_ceiling")
    if situation.basket is not None:
        names.append("basket")
    return tuple(n for n in CLUTTER_TERMS if n in names)


#: Margin of the screens of the numpy clutter terms [m]: a shape that a bounding test keeps this far
#: from a solid is clear of it whatever the rounding of the exact measure.
_SCREEN_MARGIN = 1e-6
#: Motions per block of the screened numpy arm terms: a block's temporaries (its samples' bounds, the
#: capsules of its pairs near a solid) stay in the core's cache, where whole-batch arrays would not.
_ARM_BLOCK = 32


def _near_box(lo_x, hi_x, lo_z, hi_z, box):
    """Where the bounds [lo_x, hi_x] x [lo_z, hi_z] (broadcast together) overlap box (x0, x1, z0, z1)."""
    x0, x1, z0, z1 = box
    return (lo_x <= x1) & (hi_x >= x0) & (lo_z <= z1) & (hi_z >= z0)


def _capsule_bounds(lo, hi, spec):
    """Bounds (lo_x, hi_x, lo_z, hi_z), each (N, 4, K), of the arm's capsules where its joint points
    (elbow, wrist, tip) lie within [lo, hi] (each (N, 3, 2, K); lo = hi = the joint points at the
    samples), in the groups of :func:`throwing.geometry.capsule_reach`: link 1 (shoulder to elbow),
    link 2 (elbow to wrist), link 3 (wrist to tip) and the bowl (at the tip), each segment widened
    by its group's reach and :data:`_SCREEN_MARGIN` (kinematics' joint points and the capsules' own
    end points may differ in the last bits)."""
    n, _, _, k = lo.shape
    pad = np.asarray(geometry.capsule_reach(spec))[None, :, None] + _SCREEN_MARGIN
    out = []
    for c, base in ((0, 0.0), (1, spec.shoulder_height)):  # x, z; the shoulder's coordinate
        for v, fn, sign in ((lo[:, :, c], np.minimum, -1.0), (hi[:, :, c], np.maximum, 1.0)):
            b = np.empty((n, 4, k))
            fn(v[:, 0], base, out=b[:, 0])
            fn(v[:, :2], v[:, 1:], out=b[:, 1:3])
            b[:, 3] = v[:, 2]
            b += sign * pad
            out.append(b)
    return out[0], out[1], out[2], out[3]


def _near_any(lo_x, hi_x, lo_z, hi_z, boxes, ceiling):
    """For each box, then the ceiling (if any), where the bounds (each (N, 4, K), :func:`_capsule_bounds`)
    come near it: [(N, 4, K) bool]."""
    near = [_near_box(lo_x, hi_x, lo_z, hi_z, box) for box in boxes]
    if ceiling is not None:
        near.append(hi_z >= ceiling)
    return near


def _arm_block(q, pts, boxes, ceiling, spec):
    """The screened numpy arm terms (box (N,), ceiling (N,); None where the situation has none) of one
    block of motions: q (N, 3, K), pts (N, 3, 2, K).

    Each (motion, sample, capsule group) is first bounded (:func:`_capsule_bounds`); the capsules of
    the pairs whose bounds come near a box or the ceiling are computed (once, for all of them), and
    each group's capsules are measured exactly only against the boxes that group's bounds overlap.
    Whatever a bound keeps apart penetrates by exactly 0, so the sums are those of
    :func:`throwing.geometry.arm_box_penetration` and :func:`~throwing.geometry.arm_ceiling_excess`
    (added in another order: equal to rounding).
    """
    n, _, k = q.shape
    box_total = np.zeros(n) if boxes else None
    ceiling_total = None if ceiling is None else np.zeros(n)
    near = _near_any(*_capsule_bounds(pts, pts, spec), boxes, ceiling)  # each (N, 4, K)
    i, j = np.nonzero(np.logical_or.reduce([h.any(1) for h in near]))
    m = len(i)
    if not m:
        return box_total, ceiling_total
    at = i * (3 * k) + j  # the pairs' joint 0 in q's flat layout (joint g: + g K)
    ax, az, bx, bz, rad = geometry.capsule_ends(*(q.ravel()[at + g * k] for g in range(3)), spec=spec,
                                                x=bool(boxes))  # each (G, M)
    group = np.minimum(np.arange(len(rad)), 3)  # the bounds' group of each capsule
    at = (i * (4 * k) + j)[None, :] + (group * k)[:, None]  # each capsule's group in the bounds' layout
    for box, hit in zip(boxes, near):
        if not hit.any():
            continue
        cap, pair = np.nonzero(hit.ravel()[at])  # (G, M) -> the capsules near the box
        if not len(cap):
            continue
        flat = cap * m + pair
        v = geometry.capsule_box_penetration(ax.ravel()[flat], az.ravel()[flat], bx.ravel()[flat],
                                             bz.ravel()[flat], rad[cap], box)
        box_total += np.bincount(i[pair], weights=v, minlength=n)
    if ceiling is not None:
        if boxes:  # the pairs near the ceiling, of those near anything
            p = np.flatnonzero(near[-1].any(1).ravel()[i * k + j])
            az, bz, i = az[:, p], bz[:, p], i[p]
        top = np.maximum(az, bz) + rad[:, None]
        ceiling_total += np.bincount(i, weights=np.maximum(top - ceiling, 0.0).sum(0), minlength=n)
    return box_total, ceiling_total


def _arm_terms(q, situation, spec, screen=True, pts=None):
    """(box (N,), ceiling (N,)) of the arm at the samples of q (N, 3, K) (pts: its joint points, if
    already computed)."""
    boxes = geometry.solid_boxes(situation, spec)
    n = q.shape[0]
    out = {}
    xp = geometry.ops_for(q)
    ceiling = situation.ceiling_z
    if xp is not geometry._NumpyOps or not screen:
        a, b, rad, _ = geometry.arm_capsules(q, None, spec)
        if boxes:
            out["box"] = geometry.arm_box_penetration(a, b, rad, boxes).sum(1)
        if ceiling is not None:
            out["ceiling"] = geometry.arm_ceiling_excess(a, b, rad, ceiling).sum(1)
        return out
    # numpy: only what a bounding test leaves near a solid or the ceiling is measured exactly: the
    # motions whose joints' range over all samples comes near one, a block at a time (:func:`_arm_block`).
    if not boxes and ceiling is None:
        return out
    pts = kinematics.points(q, spec) if pts is None else pts  # (N, 3, 2, K)
    bounds = _capsule_bounds(pts.min(3, keepdims=True), pts.max(3, keepdims=True), spec)  # each (N, 4, 1)
    near = _near_any(*bounds, boxes, ceiling)
    sel = np.flatnonzero(np.logical_or.reduce([h.any(axis=(1, 2)) for h in near]))
    box_total, ceiling_total = np.zeros(n), np.zeros(n)
    for s in range(0, len(sel), _ARM_BLOCK):
        rows = sel[s:s + _ARM_BLOCK]
        b, c = _arm_block(q[rows], pts[rows], boxes, ceiling, spec)
        if boxes:
            box_total[rows] = b
        if ceiling is not None:
            ceiling_total[rows] = c
    if boxes:
        out["box"] = box_total
    if ceiling is not None:
        out["ceiling"] = ceiling_total
    return out


def _carry_mask(release_index, n, k, xp, like):
    """(N, K) True at the samples while the ball is in the bowl (before release; all if never)."""
    if xp is geometry._NumpyOps:
        ri = np.where(np.asarray(release_index) < 0, k, np.asarray(release_index))
        return np.arange(k)[None, :] < ri[:, None]
    import torch

    ri = torch.where(release_index < 0, torch.full_like(release_index, k), release_index)
    return torch.arange(k, device=like.device)[None, :] < ri[:, None]


def _ball_terms(tip, release_index, p0, v0, landing_x, situation, spec, screen=True):
    """The ball's terms: tip (N, 2, K) its centre while in the bowl at the samples; release_index
    (N,) (-1: never released); p0, v0 (N, 2) release state (NaN where none); landing_x (N,)."""
    xp = geometry.ops_for(tip, p0)
    r, g = spec.ball_radius, spec.gravity
    n, _, k = tip.shape
    carry = _carry_mask(release_index, n, k, xp, tip)
    released = (release_index >= 0) & (p0[:, 0] == p0[:, 0]) & (v0[:, 0] == v0[:, 0])  # NaN: none
    zero2 = 0.0 * tip[:, :, 0]
    p0 = xp.where(released[:, None], p0, zero2)
    v0 = xp.where(released[:, None], v0, zero2)
    # The flight ends where the ball touches the floor (its centre at z = ball_radius), as MuJoCo's.
    vz, z0 = v0[:, 1], xp.maximum(p0[:, 1] - r, 0.0)
    tf = (vz + xp.sqrt(vz * vz + 2.0 * g * z0 + geometry._TINY)) / g
    tf = xp.where(released, tf, 0.0 * tf)
    out = {}
    screened = xp is geometry._NumpyOps and screen
    if screened and (situation.box or situation.basket is not None):
        # numpy: each motion's range of the tip, to pick the motions whose ball comes near a box
        tip_x, tip_z = np.ascontiguousarray(tip[:, 0]), np.ascontiguousarray(tip[:, 1])
        lo_x, hi_x, lo_z, hi_z = tip_x.min(1), tip_x.max(1), tip_z.min(1), tip_z.max(1)

    def carried(box):
        if screened:  # only the samples near the box, of the motions whose tip comes near it
            x0, x1, z0, z1 = box
            rows = np.flatnonzero((hi_x > x0 - r) & (lo_x < x1 + r) & (hi_z > z0 - r) & (lo_z < z1 + r))
            tx, tz = tip_x[rows], tip_z[rows]
            i, j = np.nonzero(carry[rows] & (tx > x0 - r) & (tx < x1 + r) & (tz > z0 - r) & (tz < z1 + r))
            pen = np.maximum(r - geometry.point_box_distance(tx[i, j], tz[i, j], box), 0.0)
            return np.bincount(rows[i], weights=pen, minlength=n)
        pen = xp.relu(r - geometry.point_box_distance(tip[:, 0], tip[:, 1], box))
        return xp.where(carry, pen, 0.0 * pen).sum(1)

    def into(boxes):
        total = 0.0 * tf
        for box in boxes:
            total = total + carried(box)
            if screened:  # only the flight samples that can touch
                total = total + geometry.flight_box_penetration_numpy(p0, v0, tf, box, r, g)
            else:
                total = total + geometry.flight_box_penetration(p0, v0, tf, box, r, g)
        return total

    if situation.box:
        out["ball_box"] = into(geometry.solid_boxes(situation, spec, basket=False))
    if situation.ceiling_z is not None:
        c = situation.ceiling_z
        over = xp.relu(tip[:, 1] + r - c)
        apex = geometry.flight_apex(p0, v0, tf, g)
        out["ball_ceiling"] = xp.where(carry, over, 0.0 * over).sum(1) + xp.where(
            released, xp.relu(apex + r - c), 0.0 * apex)
    if situation.basket is not None:
        lo, hi = geometry.basket_inside(situation.basket, spec)
        x = xp.where(landing_x == landing_x, landing_x, 0.0)  # no throw: lands at x = 0 (0 * NaN is NaN)
        out["basket"] = into(geometry.basket_walls(situation.basket, spec)) + xp.relu(lo - x) + xp.relu(x - hi)
    return out


def clutter_terms(q, tip, sim, landing_x, situation: Situation, spec: TaskSpec = DEFAULT_SPEC,
                  screen: bool = True, pts=None) -> dict:
    """The clutter terms (each (N,), see the module docstring) of N motions.

    Args: q (N, 3, K) joint angles and tip (N, 2, K) the tip (the seated ball's centre) at the
    sample times t = 0 .. T - dt; sim: the backend's result (release_index, release_pos,
    release_vel); landing_x (N,) [m]. numpy or torch (for torch, sim's arrays are tensors).
    screen: numpy only, skip the exact measures where a bounding test shows the shapes apart
    (the same values, faster); pts: the joint points (N, 3, 2, K) where already computed.
    """
    if not situation.has_clutter:
        return {}
    out = _arm_terms(q, situation, spec, screen, pts)
    out.update(_ball_terms(tip, sim["release_index"], sim["release_pos"], sim["release_vel"], landing_x,
                           situation, spec, screen))
    return {k: out[k] for k in CLUTTER_TERMS if k in out}


def torch_terms(out: dict, situation: Situation, target=None, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """The situation's terms from a :class:`throwing.torchsim.TorchSim` output (torch, (N,) each,
    differentiable through the trajectories and the release state): the same functions as
    :func:`evaluate` on the numpy backend's results, so the values agree (tests/test_geometry.py)."""
    q, qd = out["q"][:, :, :-1], out["qd"][:, :, :-1]
    pts = geometry.joint_points(q, spec)
    terms = penalty_terms(q, qd, pts, situation, spec)
    terms.update(clutter_terms(q, pts[:, 2], out, out["landing_x"], situation, spec, screen=False))
    if situation.tolerance is not None:
        terms["landing"] = landing_term(out["landing_x"], target, situation)
    return terms


def evaluate(theta_init, weights, situation: Situation, spec: TaskSpec = DEFAULT_SPEC,
             landing_x=None, target=None, sim=None):
    """Objective of N motions: (total (N,), terms dict). NaN totals become +inf.

    `landing_x` and `target` are needed only when the situation has a landing term. `sim` (a
    backend's result) gives the clutter terms their release state; without it a situation with
    clutter is simulated on the analytic backend here (and its landing used where none is given).
    """
    t = spec.times[:-1]
    q, qd, _ = kinematics.joint_trajectory(theta_init, weights, spec, t=t)
    pts = kinematics.points(q, spec)
    terms = penalty_terms(q, qd, pts, situation, spec)
    if situation.has_clutter:
        if sim is None:
            from . import analytic

            sim = analytic.simulate(theta_init, weights, spec)
            if landing_x is None:
                landing_x = sim["landing_x"]
        if landing_x is None:
            landing_x = sim["landing_x"]
        terms.update(clutter_terms(q, pts[:, 2], sim, np.asarray(landing_x, dtype=np.float64), situation, spec,
                                   pts=pts))
    if situation.tolerance is not None:
        if landing_x is None or target is None:
            raise ValueError("this situation's landing window (its landing_tolerance, 3 cm by default; none for target_role "
                             "'condition') needs landing_x and target")
        terms["landing"] = landing_term(landing_x, target, situation)
    total = sum(terms.values())
    total = np.where(np.isnan(total), np.inf, total)
    return total, terms


def validity_term(sim, landing, spec: TaskSpec = DEFAULT_SPEC):
    """How far a throw is from valid (0 iff valid), (N,): 1 for no release, 1 for no contact at
    t = 0, 1 for leaving Table I, plus the distance [m] of the landing outside the target range.

    Args: sim: a backend's result dict (released, contact_at_start, within_limits, each (N,));
    landing: (N,) landing x [m] (NaN: no throw). The search adds it to the objective to rank
    candidates (``search.engine``); the environments report it as ``info["validity"]``.
    """
    lo, hi = spec.target_range
    released = np.asarray(sim["released"], dtype=bool) & np.isfinite(landing)
    x = np.where(released, landing, lo)
    v = (~released).astype(float) + (~np.asarray(sim["contact_at_start"], dtype=bool)).astype(float)
    v += (~np.asarray(sim["within_limits"], dtype=bool)).astype(float)
    v += np.maximum(lo - x, 0.0) + np.maximum(x - hi, 0.0)
    return v
