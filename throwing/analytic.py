"""The analytic backend: the paper's contact rule, batched over N motions.

At the sample times t_k = k dt the ball moves with the bowl while n_e . (a_e - g) >= 0.
It separates at the first t_k where the margin is negative and leaves with the tip's
position and velocity at t_k, then flies ballistically; the landing time is solved
exactly (z = 0 going down). The flying distance is the landing x. A ball that never
separates in [0, T] has no throw (landing_x = NaN).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from threadpoolctl import threadpool_limits

from . import kinematics, primitives
from .spec import DEFAULT_SPEC, TaskSpec

#: Motions per block; keeps the (block, 3, K) work arrays inside the CPU caches.
BLOCK = 4096

RESULT_FIELDS = (
    "released", "release_index", "release_time", "release_pos", "release_vel",
    "landing_x", "flight_time", "contact_at_start", "within_limits", "valid",
)


def sample_candidates(rng, n, weight_range, spec: TaskSpec = DEFAULT_SPEC):
    """n uniform candidates: theta_init (n, 3) in the joint limits, weights (n, 3, J)."""
    th = rng.uniform(spec.array("joint_min"), spec.array("joint_max"), (n, spec.n_joints))
    w = rng.uniform(weight_range[0], weight_range[1], (n, spec.n_joints, spec.n_primitives))
    return th, w


def landing(p0, v0, gravity: float, plane: float = 0.0):
    """Exact ballistic landing on z = plane (going down) from position p0 (N, 2) and velocity v0 (N, 2).

    Returns (landing_x, flight_time), each (N,). A start below the plane counts as on it.
    """
    z0, vz = np.maximum(p0[:, 1] - plane, 0.0), v0[:, 1]
    tf = (vz + np.sqrt(np.maximum(vz * vz + 2.0 * gravity * z0, 0.0))) / gravity
    return p0[:, 0] + v0[:, 0] * tf, tf


def limits_ok(q, qd, spec: TaskSpec = DEFAULT_SPEC):
    """True where joint angles and velocities stay within Table I at every sample. (N,)

    Args: q, qd: (N, 3, K) joint angles [rad] and velocities [rad/s].
    """
    lo, hi = spec.array("joint_min")[None, :, None], spec.array("joint_max")[None, :, None]
    vlo, vhi = spec.array("velocity_min")[None, :, None], spec.array("velocity_max")[None, :, None]
    ok = ((q >= lo) & (q <= hi)).all(axis=(1, 2))
    ok &= ((qd >= vlo) & (qd <= vhi)).all(axis=(1, 2))
    return ok


#: Every COARSE-th sample is checked first; most violations show there already.
COARSE = 16


def _limits_ok_fast(theta_init, weights, spec, basis):
    """:func:`limits_ok` from the motion parameters, screening on a coarse grid first."""
    phi, dphi, _ = basis
    n, nj = weights.shape[0], weights.shape[-1]
    w2 = weights.reshape(-1, nj)

    def check(rows, sel):
        w = w2[(rows[:, None] * 3 + np.arange(3)).ravel()]
        q = theta_init[rows, :, None] + (w @ phi[sel].T).reshape(len(rows), 3, len(phi[sel]))
        qd = (w @ dphi[sel].T).reshape(q.shape)
        return limits_ok(q, qd, spec)

    ok = np.zeros(n, dtype=bool)
    rows = np.arange(n)
    coarse = np.r_[0:len(phi):COARSE, len(phi) - 1]
    rows = rows[check(rows, coarse)]
    ok[rows[check(rows, slice(None))]] = True
    return ok


def first_negative(margin):
    """Index of the first negative entry along the last axis, -1 where none. (N,)"""
    neg = margin < 0
    idx = neg.argmax(axis=-1)
    return np.where(neg.any(axis=-1), idx, -1)


#: Sample times per slice of the release search; motions drop out once released.
SLICE = 16

# Rows select the angle / rate combinations the contact margin needs from the joints:
# angles [q1 + q2, q2, q0 + q1 + q2] (psi - a_0 - off, psi - a_1 - off, psi - off) and
# cumulative rates [q0, q0 + q1, q0 + q1 + q2].
_ANGLE_MIX = np.array([[0, 1, 1], [0, 0, 1], [1, 1, 1]], dtype=np.float64)
_RATE_MIX = np.array([[1, 0, 0], [1, 1, 0], [1, 1, 1]], dtype=np.float64)


def release_indices(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, basis=None):
    """First sample index where n_e . (a_e - g) < 0 (-1 if none), and the margin at t = 0.

    The fast path of :func:`throwing.kinematics.contact_margin`: the needed angle and rate
    combinations are linear in the weights, so they are formed per slice of sample times
    by small matrix products, and motions leave the computation once released.
    Returns (index (N,) int, margin_at_start (N,)).
    """
    phi, dphi, ddphi = primitives.basis(spec) if basis is None else basis
    n, n_samples = len(theta_init), phi.shape[0]
    wa = np.einsum("ij,njk->nik", _ANGLE_MIX, weights).reshape(n * 3, weights.shape[-1])
    wr = np.einsum("ij,njk->nik", _RATE_MIX, weights).reshape(n * 3, weights.shape[-1])
    ca = (theta_init @ _ANGLE_MIX.T + spec.bowl_normal_offset).reshape(n * 3, 1)
    L0, L1, L2 = spec.link_lengths
    co, so = np.cos(spec.bowl_normal_offset), np.sin(spec.bowl_normal_offset)
    # At t = 0 the arm is at rest (phi'(0) = phi''(0) = 0): the margin is g sin(psi_0).
    start = spec.gravity * np.sin(theta_init.sum(axis=1) + spec.bowl_normal_offset)
    idx = np.where(start < 0, 0, -1)
    alive = np.flatnonzero(start >= 0)
    for k0 in range(0, n_samples, SLICE):
        if len(alive) == 0:
            break
        sl = slice(k0, min(k0 + SLICE, n_samples))
        rows = (alive[:, None] * 3 + np.arange(3)).ravel()
        m_alive = len(alive)
        shape = (m_alive, 3, sl.stop - sl.start)
        ang = (wa[rows] @ phi[sl].T + ca[rows]).reshape(shape)
        vel = (wr[rows] @ dphi[sl].T).reshape(shape)
        acc = (wr[rows] @ ddphi[sl].T).reshape(shape)
        b0, b1, psi = ang[:, 0], ang[:, 1], ang[:, 2]
        m = L0 * (acc[:, 0] * np.sin(b0) - vel[:, 0] ** 2 * np.cos(b0))
        m += L1 * (acc[:, 1] * np.sin(b1) - vel[:, 1] ** 2 * np.cos(b1))
        m += L2 * (acc[:, 2] * so - vel[:, 2] ** 2 * co)
        m += spec.gravity * np.sin(psi)
        neg = m < 0
        found = neg.any(axis=1)
        idx[alive[found]] = k0 + neg[found].argmax(axis=1)
        alive = alive[~found]
    return idx, start


def screen(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, basis=None):
    """Fast validity screen of N candidate motions (the dataset generator's inner loop).

    Cheapest tests first: contact at t = 0 (at rest the margin is g sin psi_0, since
    phi'(0) = phi''(0) = 0), then the joint limits, then the release search and landing.
    Returns (valid (N,) bool, landing_x (N,), NaN where not valid).
    """
    basis = primitives.basis(spec) if basis is None else basis
    n = len(theta_init)
    landing_x = np.full(n, np.nan)
    rows = np.flatnonzero(np.sin(theta_init.sum(axis=1) + spec.bowl_normal_offset) >= 0)
    rows = rows[_limits_ok_fast(theta_init[rows], weights[rows], spec, basis)]
    th, w = theta_init[rows], weights[rows]
    idx, _ = release_indices(th, w, spec, basis)
    keep = idx >= 0
    rows, th, w, k = rows[keep], th[keep], w[keep], idx[keep]
    p, v = _release_state(th, w, k, basis, spec)
    landing_x[rows] = landing(p, v, spec.gravity)[0]
    lo, hi = spec.target_range
    with np.errstate(invalid="ignore"):
        valid = (landing_x >= lo) & (landing_x <= hi)
    landing_x[~valid] = np.nan
    return valid, landing_x


def _release_state(theta_init, weights, k, basis, spec):
    """Tip position and velocity (each (N, 2)) at sample index k (N,)."""
    phi, dphi, ddphi = basis
    q_k = theta_init + np.einsum("njk,nk->nj", weights, phi[k])
    qd_k = np.einsum("njk,nk->nj", weights, dphi[k])
    qdd_k = np.einsum("njk,nk->nj", weights, ddphi[k])
    p, v, _ = kinematics.tip_state(q_k, qd_k, qdd_k, spec)
    return p, v


def _simulate_block(theta_init, weights, spec, basis):
    within = _limits_ok_fast(theta_init, weights, spec, basis)
    idx, start = release_indices(theta_init, weights, spec, basis)
    released = idx >= 0
    k = np.where(released, idx, 0)
    p, v = _release_state(theta_init, weights, k, basis, spec)
    x, tf = landing(p, v, spec.gravity)
    nan = np.where(released, 1.0, np.nan)
    return {
        "released": released,
        "release_index": idx,
        "release_time": k * spec.dt * nan,
        "release_pos": p * nan[:, None],
        "release_vel": v * nan[:, None],
        "landing_x": x * nan,
        "flight_time": tf * nan,
        "contact_at_start": start >= 0,
        "within_limits": within,
    }


def is_valid(landing_x, contact_at_start, within_limits, spec: TaskSpec = DEFAULT_SPEC):
    """The paper's validity: landing in the target range, contact at t = 0, within Table I."""
    lo, hi = spec.target_range
    with np.errstate(invalid="ignore"):
        in_range = (landing_x >= lo) & (landing_x <= hi)
    return in_range & contact_at_start & within_limits


def check_inputs(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, trajectories: bool = False):
    """theta_init (N, 3) and weights (N, 3, J) as contiguous float64 arrays, the simulators' one check of
    their arguments: UserError (a ValueError) naming the argument where `spec` is not a TaskSpec, either
    array is not real finite numbers of those shapes, the counts differ, or N
    motions would not fit in memory (checked before the arrays are copied)."""
    from .backends import check_batch
    from .errors import UserError, check_motion_array

    if not isinstance(spec, TaskSpec):
        raise UserError(f"spec must be a TaskSpec, got {type(spec).__name__}")
    rows = lambda n: check_batch(n, trajectories)  # noqa: E731
    th = check_motion_array(theta_init, "theta_init", (None, spec.n_joints), rows)
    w = check_motion_array(weights, "weights", (None, spec.n_joints, spec.n_primitives), rows)
    if len(th) != len(w):
        raise UserError(f"theta_init and weights hold {len(th)} and {len(w)} motions")
    return th, w


def simulate(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, trajectories: bool = False,
             threads: int | None = None):
    """Simulate N motions with the paper's contact rule.

    Args:
        theta_init: (N, 3) initial joint angles [rad]; weights: (N, 3, J) [rad]; finite, each
            finite number (:func:`check_inputs`).
        trajectories: also return the full trajectories (see :func:`trajectories_of`).
        threads: worker threads over blocks of motions, 1 to :data:`throwing.errors.MAX_THREADS`
            (default: all cores).
    Returns:
        dict of arrays with the batch first: released (N, bool), release_index (N, int,
        -1 if none), release_time (N) [s], release_pos / release_vel (N, 2) [m, m/s],
        landing_x (N) [m], flight_time (N) [s], contact_at_start, within_limits,
        valid (N, bool). NaN where there is no throw.
    """
    from .errors import check_threads

    theta_init, weights = check_inputs(theta_init, weights, spec, trajectories)
    threads = (os.cpu_count() or 1) if threads is None else check_threads(threads)
    n = len(theta_init)
    basis = primitives.basis(spec)
    starts = range(0, n, BLOCK)

    def run(i):
        # motions far outside the joint limits may fly nowhere (inf / NaN landings): no throw, no warning
        with np.errstate(all="ignore"):
            return _simulate_block(theta_init[i:i + BLOCK], weights[i:i + BLOCK], spec, basis)

    if threads > 1 and n > BLOCK:
        # numpy releases the GIL inside its kernels, so blocks run in parallel threads;
        # BLAS's own threads would only compete with them on these small products.
        with threadpool_limits(1, user_api="blas"), ThreadPoolExecutor(threads) as pool:
            parts = list(pool.map(run, starts))
    else:
        parts = [run(i) for i in starts]
    if parts:
        out = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    else:
        out = _simulate_block(np.zeros((0, 3)), np.zeros((0, 3, spec.n_primitives)), spec, basis)
    out["valid"] = is_valid(out["landing_x"], out["contact_at_start"], out["within_limits"], spec)
    if trajectories:
        with np.errstate(all="ignore"):
            out.update(trajectories_of(theta_init, weights, out, spec))
    return out


def trajectories_of(theta_init, weights, result, spec: TaskSpec = DEFAULT_SPEC):
    """Full trajectories at the sample times for objectives and rendering.

    Returns dict: times (K,), q, qd (N, 3, K), points (N, 3, 2, K) [elbow, wrist, tip],
    ball (N, 2, K): in the bowl until release, then on its parabola, resting at the
    landing point after it lands.
    """
    q, qd, qdd = kinematics.joint_trajectory(theta_init, weights, spec)
    pts = kinematics.points(q, spec)
    t = spec.times
    ball = pts[:, 2].copy()
    rel = result["released"]
    if rel.any():
        tr = result["release_time"][rel][:, None]
        p0, v0 = result["release_pos"][rel], result["release_vel"][rel]
        tf = result["flight_time"][rel][:, None]
        s = np.clip(t[None, :] - tr, 0.0, None)
        s = np.minimum(s, tf)
        bx = p0[:, :1] + v0[:, :1] * s
        bz = p0[:, 1:] + v0[:, 1:] * s - 0.5 * spec.gravity * s**2
        after = t[None, :] >= tr
        ball[rel, 0] = np.where(after, bx, ball[rel, 0])
        ball[rel, 1] = np.where(after, bz, ball[rel, 1])
    return {"times": t, "q": q, "qd": qd, "points": pts, "ball": ball}
