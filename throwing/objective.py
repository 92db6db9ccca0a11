"""The paper's situation objectives: hinge penalties summed over the sample times.

l = sum_{t=0}^{T-dt} [ w_x l_x + l_xdot + l_flr + l_lim1 + l_lim2 ] (+ landing term once).
Each hinge is max(violation, 0) in metres or radians, summed over joints or over the
points elbow, wrist, tip. The kinematic terms come from the closed-form trajectory.

The objective is pure task code (kinematics and a situation), so it lives in the core: the
search (``search.objective`` re-exports this module), the dataset, the coverage battery and the
Gymnasium environments (:mod:`throwing.envs`) all evaluate this one definition.
"""

from __future__ import annotations

import numpy as np

from . import kinematics
from .situation import Situation
from .spec import DEFAULT_SPEC, TaskSpec


def _hinge(x):
    return np.maximum(x, 0.0)


def penalty_terms(q, qd, pts, situation: Situation, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Per-term penalties (each (N,)) of trajectories sampled at t = 0 .. T - dt.

    Args: q, qd: (N, 3, K') [rad, rad/s]; pts: (N, 3, 2, K') elbow/wrist/tip x, z [m].
    """
    lo, hi = spec.array("joint_min")[None, :, None], spec.array("joint_max")[None, :, None]
    terms = {"joint_angle": situation.joint_angle_weight * (_hinge(lo - q) + _hinge(q - hi)).sum(axis=(1, 2))}
    n = len(q)
    zero = np.zeros(n)
    if situation.velocity_max is not None:
        vmax = np.asarray(situation.velocity_max)[None, :, None]
        terms["velocity"] = _hinge(np.abs(qd) - vmax).sum(axis=(1, 2))
    else:
        terms["velocity"] = zero
    x, z = pts[:, :, 0], pts[:, :, 1]
    terms["floor"] = zero if situation.floor_min_height is None else _hinge(situation.floor_min_height - z).sum(axis=(1, 2))
    terms["behind"] = zero if situation.behind_x_min is None else _hinge(situation.behind_x_min - x).sum(axis=(1, 2))
    terms["front"] = zero if situation.front_x_max is None else _hinge(x - situation.front_x_max).sum(axis=(1, 2))
    return terms


def landing_term(landing_x, target, situation: Situation):
    """max(|landing - target| - tolerance, 0), (N,); a motion without a throw counts as landing at x = 0."""
    if situation.landing_tolerance is None:
        return np.zeros(np.shape(landing_x))
    x = np.where(np.isfinite(landing_x), landing_x, 0.0)
    return _hinge(np.abs(x - target) - situation.landing_tolerance)


def kinematic_terms(theta_init, weights, situation: Situation, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Penalty terms of N motions from their closed-form trajectories (t = 0 .. T - dt)."""
    t = spec.times[:-1]
    q, qd, _ = kinematics.joint_trajectory(theta_init, weights, spec, t=t)
    return penalty_terms(q, qd, kinematics.points(q, spec), situation, spec)


def evaluate(theta_init, weights, situation: Situation, spec: TaskSpec = DEFAULT_SPEC,
             landing_x=None, target=None):
    """Objective of N motions: (total (N,), terms dict). NaN totals become +inf.

    `landing_x` and `target` are needed only when the situation has a landing term.
    """
    terms = kinematic_terms(theta_init, weights, situation, spec)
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
