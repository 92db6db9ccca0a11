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
    """max(|landing - target| - tolerance, 0), (N,); a motion without a throw counts as landing at x = 0."""
    xp = geometry.ops_for(landing_x)
    if situation.landing_tolerance is None:
        return 0.0 * landing_x if xp is not geometry._NumpyOps else np.zeros(np.shape(landing_x))
    if xp is geometry._NumpyOps:
        landing_x = np.asarray(landing_x, dtype=np.float64)
        x = np.where(np.isfinite(landing_x), landing_x, 0.0)
    else:
        x = landing_x
    return _hinge(xp.abs(x - target) - situation.landing_tolerance)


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


def _arm_terms(q, situation, spec, screen=True, pts=None):
    """(box (N,), ceiling (N,)) of the arm at the samples of q (N, 3, K) (pts: its joint points, if
    already computed)."""
    boxes = geometry.solid_boxes(situation, spec)
    n, _, k = q.shape
    out = {}
    xp = geometry.ops_for(q)
    if xp is not geometry._NumpyOps or not screen:
        a, b, rad, _ = geometry.arm_capsules(q, None, spec)
        if boxes:
            out["box"] = geometry.arm_box_penetration(a, b, rad, boxes).sum(1)
        if situation.ceiling_z is not None:
            out["ceiling"] = geometry.arm_ceiling_excess(a, b, rad, situation.ceiling_z).sum(1)
        return out
    # numpy: only the (motion, sample) pairs whose bounding box comes near a solid or the ceiling
    # are measured exactly (the rest are clear: every capsule lies within `pad` of the shoulder,
    # the joints and the tip).
    pts = kinematics.points(q, spec) if pts is None else pts  # (N, 3, 2, K)
    pad = geometry.tip_reach(spec) + 1e-6
    xs, zs = pts[:, :, 0], pts[:, :, 1]  # elbow, wrist, tip; the shoulder is (0, shoulder_height)
    lo_x, hi_x = np.minimum(xs.min(1), 0.0) - pad, np.maximum(xs.max(1), 0.0) + pad
    lo_z = np.minimum(zs.min(1), spec.shoulder_height) - pad
    hi_z = np.maximum(zs.max(1), spec.shoulder_height) + pad
    for name, hits in (("box", [(lo_x <= x1) & (hi_x >= x0) & (lo_z <= z1) & (hi_z >= z0)
                                for x0, x1, z0, z1 in boxes] if boxes else None),
                       ("ceiling", None if situation.ceiling_z is None else [hi_z >= situation.ceiling_z])):
        if hits is None:
            continue
        total = np.zeros(n)
        near = np.logical_or.reduce(hits)
        i, j = np.nonzero(near)
        if len(i):
            qs = q[i, :, j][:, :, None]  # (M, 3, 1)
            a, b, rad, _ = geometry.arm_capsules(qs, None, spec)
            if name == "box":
                v = geometry.arm_box_penetration(a, b, rad, boxes)[:, 0]
            else:
                v = geometry.arm_ceiling_excess(a, b, rad, situation.ceiling_z)[:, 0]
            np.add.at(total, i, v)
        out[name] = total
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

    def carried(box):
        if xp is geometry._NumpyOps and screen:  # only the samples near the box
            x0, x1, z0, z1 = box
            i, j = np.nonzero(carry & (tip[:, 0] > x0 - r) & (tip[:, 0] < x1 + r)
                              & (tip[:, 1] > z0 - r) & (tip[:, 1] < z1 + r))
            out = np.zeros(n)
            np.add.at(out, i, np.maximum(r - geometry.point_box_distance(tip[i, 0, j], tip[i, 1, j], box), 0.0))
            return out
        pen = xp.relu(r - geometry.point_box_distance(tip[:, 0], tip[:, 1], box))
        return xp.where(carry, pen, 0.0 * pen).sum(1)

    def into(boxes):
        total = 0.0 * tf
        for box in boxes:
            total = total + carried(box)
            if xp is geometry._NumpyOps and screen:
                rows = np.flatnonzero(geometry.flight_may_touch(p0, v0, tf, box, r, g))
                part = np.zeros(n)
                if len(rows):
                    part[rows] = geometry.flight_box_penetration(p0[rows], v0[rows], tf[rows], box, r, g)
                total = total + part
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
    if situation.landing_tolerance is not None:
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
    if situation.landing_tolerance is not None:
        if landing_x is None or target is None:
            raise ValueError("this situation's landing term needs landing_x and target")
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
