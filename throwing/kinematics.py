"""Joint trajectories from motions, and batched planar forward kinematics.

Shapes: N motions, K sample times, 3 joints, J primitives.
A motion is ``theta_init`` (N, 3) [rad] and ``weights`` (N, 3, J) [rad].
"""

from __future__ import annotations

import numpy as np

from . import primitives
from .spec import DEFAULT_SPEC, TaskSpec


def joint_trajectory(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, t=None):
    """Joint angles, velocities, accelerations of N motions.

    Args:
        theta_init: (N, 3) [rad]; weights: (N, 3, J) [rad];
        t: times (K,) [s]; defaults to the spec's sample times.
    Returns:
        q, qd, qdd: each (N, 3, K) in rad, rad/s, rad/s^2.
    """
    theta_init = np.asarray(theta_init, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if t is None:
        phi, dphi, ddphi = primitives.basis(spec)
    else:
        phi, dphi, ddphi = primitives.evaluate(t, spec.n_primitives, spec.duration)
    q = theta_init[:, :, None] + weights @ phi.T
    return q, weights @ dphi.T, weights @ ddphi.T


def absolute_angles(q):
    """Cumulative link angles a_i = theta_0 + ... + theta_i along axis 1 (the joint axis)."""
    return np.cumsum(q, axis=1)


def points(q, spec: TaskSpec = DEFAULT_SPEC):
    """Elbow, wrist and tip positions.

    Args: q: (N, 3, ...) joint angles [rad].
    Returns: (N, 3, 2, ...) array: [elbow, wrist, tip] x [x, z] [m].
    """
    a = absolute_angles(q)
    L = spec.array("link_lengths").reshape((1, 3) + (1,) * (q.ndim - 2))
    dx = np.cumsum(L * np.cos(a), axis=1)
    dz = np.cumsum(L * np.sin(a), axis=1) + spec.shoulder_height
    return np.stack([dx, dz], axis=2)


def tip_state(q, qd, qdd, spec: TaskSpec = DEFAULT_SPEC):
    """Tip position, velocity and acceleration.

    Args: q, qd, qdd: (N, 3, ...) [rad, rad/s, rad/s^2].
    Returns: p, v, a: each (N, 2, ...) [m, m/s, m/s^2] (x, z components on axis 1).
    """
    a = absolute_angles(q)
    w = np.cumsum(qd, axis=1)
    al = np.cumsum(qdd, axis=1)
    L = spec.array("link_lengths").reshape((1, 3) + (1,) * (q.ndim - 2))
    c, s = np.cos(a), np.sin(a)
    p = np.stack([(L * c).sum(1), (L * s).sum(1) + spec.shoulder_height], axis=1)
    v = np.stack([(-L * w * s).sum(1), (L * w * c).sum(1)], axis=1)
    acc = np.stack(
        [(L * (-al * s - w**2 * c)).sum(1), (L * (al * c - w**2 * s)).sum(1)],
        axis=1,
    )
    return p, v, acc


def bowl_normal(q, spec: TaskSpec = DEFAULT_SPEC):
    """Unit opening normal n_e of the bowl, (N, 2, ...)."""
    psi = q.sum(axis=1) + spec.bowl_normal_offset
    return np.stack([np.cos(psi), np.sin(psi)], axis=1)


def contact_margin(q, qd, qdd, spec: TaskSpec = DEFAULT_SPEC):
    """n_e . (a_e - g) [m/s^2], (N, ...): the ball stays in the bowl while it is >= 0.

    Evaluated through the relative angles (5 trig calls per sample instead of 6 + 2):
    n_e . u(a_i) = cos(psi - a_i), n_e . perp(a_i) = sin(psi - a_i), n_e . (-g) = g sin(psi).
    """
    L0, L1, L2 = spec.link_lengths
    off = spec.bowl_normal_offset
    w = np.cumsum(qd, axis=1)
    al = np.cumsum(qdd, axis=1)
    b0 = off + q[:, 1] + q[:, 2]  # psi - a_0
    b1 = off + q[:, 2]  # psi - a_1
    psi = q[:, 0] + b0
    co, so = np.cos(off), np.sin(off)
    m = L0 * (al[:, 0] * np.sin(b0) - w[:, 0] ** 2 * np.cos(b0))
    m += L1 * (al[:, 1] * np.sin(b1) - w[:, 1] ** 2 * np.cos(b1))
    m += L2 * (al[:, 2] * so - w[:, 2] ** 2 * co)
    m += spec.gravity * np.sin(psi)
    return m
