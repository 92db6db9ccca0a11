"""The MuJoCo backend: rigid-contact ground truth for the analytic contact rule, batched.

N motions run through ``mujoco.rollout`` (C threads, one per core) in chunks of
``CHUNK`` steps; a motion leaves the batch as soon as its ball can no longer touch the
arm, so the cost is about (release time + a short flight) / timestep steps per throw.

Driving the arm. Each joint has a large armature and a feedforward + PD actuator (see
:mod:`throwing.model`). MuJoCo's Euler integrator is semi-implicit (q_{n+1} = q_n +
h v_{n+1}): it is the leapfrog scheme with positions at the steps t_n = n h and velocities
at the half steps. The feedforward is the reference's second difference,
a_n = (q(t_{n+1}) - 2 q(t_n) + q(t_{n-1})) / h^2, so the positions follow the closed-form
reference exactly at every step and the velocities are its half-step difference
quotients; the PD (60 rad/s) only removes what the ball and the links' own dynamics add.

Events:
- release: the ball-bowl contact is lost for good: ``release_time`` is the first step
  after the last step with a ball-bowl contact (contact sensor); release state = the ball
  at that step.
- landing: once the ball is outside the disc the arm can reach (shoulder distance > reach
  + bowl size + ball radius) it can never touch the arm again; its free flight from there
  is solved exactly for the ball centre reaching z = ball_radius (it touches the floor),
  ``landing_x``; ``landing_x_z0`` continues to z = 0, the analytic backend's plane.
  A ball still touching the arm (or not clear of it) at T + ``POST_T`` has no throw.
- unstable: non-finite state, a MuJoCo reset (time jumps back) or a ball faster than
  ``MAX_SPEED``; such a motion gets NaN results and ``unstable = True``, the batch goes on.

Clutter (``situation=`` with boxes, a ceiling or a basket; MuJoCo is then the physical judge of
the situation's solids, which the scene holds as collision geoms, :func:`throwing.model._add_solids`):
- the ball's flight is simulated for as long as a solid may still be in its way: a ball out of the
  arm's reach (or clear of it by the look-ahead) is handed to the exact parabola only once that
  parabola cannot come within ``SOLID_MARGIN`` of any solid or the ceiling slab
  (:func:`throwing.geometry.flight_may_touch`, a necessary condition for a touch). Until then it
  flies in MuJoCo, bounces off what it hits, up to T + ``CLUTTER_POST_T``; when its centre first
  comes below z = ball_radius (it touches the floor) its ``landing_x`` is where it crosses that
  plane on the parabola from the step before. A ball still touching the arm, or in the bowl,
  at T + POST_T has no throw, as without clutter; one that comes to rest on a solid (the ball's
  rolling friction holds it on a box's top, even on its edge) or has not reached the floor by
  T + CLUTTER_POST_T has none either (``landing_x`` NaN).
- ``ball_obstacle_contact``: the ball touched a solid or the ceiling (contact sensor) in the bowl or
  before it first touched the floor; contacts after that (bouncing inside a basket) do not count.
- ``arm_obstacle_contacts``: the number of steps of the motion (t <= T) at which any collision geom
  of the arm touches a solid. These contacts are detected only (inactive, ``model.ARM_SOLID_GAP``):
  they never push the arm. A throw stays in the batch until T unless the arm's reference keeps
  ``ARM_SOLID_MARGIN`` (plus what it moves in half a sample) clear of every solid after its ball is
  done (:func:`arm_near_until`), so no contact of the arm goes uncounted.
"""

from __future__ import annotations

import functools
import logging
import os
import time

import numpy as np

from . import analytic, geometry, kinematics
from .spec import DEFAULT_SPEC, TaskSpec


class _QuietUnstable(logging.Filter):
    """Drop MuJoCo's "Nan, Inf or huge value in ... The simulation is unstable" warnings (relayed by
    dm_control to the absl logger, one line per environment): an extreme motion makes one per throw,
    and the backend already reports such a throw (not released, not valid; render says so)."""

    def filter(self, record):
        return "simulation is unstable" not in record.getMessage()


logging.getLogger("absl").addFilter(_QuietUnstable())

#: Steps per rollout call; finished motions leave the batch between calls.
CHUNK = 50
#: Motions per rollout batch (bounds memory: BATCH x CHUNK x nstate doubles).
BATCH = 512
#: Simulated time after the end of the motion T for the ball to clear the arm [s].
POST_T = 0.4
#: A ball faster than this is a numerical blow-up [m/s].
MAX_SPEED = 50.0

#: With a situation's solids: how long after T a ball that has left the arm may still be
#: simulated, a solid being in its way [s].
CLUTTER_POST_T = 2.5
#: A ball that touched the arm (or the bowl) within this time before T + POST_T is still the
#: arm's at T + POST_T: no throw (with solids; without, any ball not clear by then has none) [s].
HELD_T = 0.1
#: A ball touching a solid that moves less than this over a chunk of steps is at rest on it [m]
#: (falling from rest, it would move 3 mm in the shortest chunk).
REST_MOVE = 1e-4
#: Clearance beyond contact [m] that the ball's parabola must keep from every solid before the
#: backend hands its flight to the exact parabola.
SOLID_MARGIN = 0.002
#: Clearance [m] of the arm's reference from the solids (beyond contact and what it moves in half
#: a sample) after which the backend stops watching the arm's contacts (the ideal arm tracks its
#: reference to < 1e-3 rad, < 1 mm at the tip; the servo arm's error is bounded by the larger one).
ARM_SOLID_MARGIN = 0.01
SERVO_ARM_SOLID_MARGIN = 0.05

EXTRA_FIELDS = ("unstable", "track_rms", "track_max", "landing_x_z0", "arm_contact_after_release",
                "clear_time", "clear_state", "torque_peak", "torque_demand_peak", "saturated_steps",
                "saturated", "arm_obstacle_contacts", "ball_obstacle_contact")


@functools.lru_cache(maxsize=16)
def _cached_model(spec: TaskSpec, model_dir, robot="ideal", situation=None):
    from . import model

    return model.build(spec, situation=situation, model_dir=model_dir, robot=robot)


def clutter_of(situation):
    """The part of `situation` the backend's scene depends on: a Situation with only its boxes,
    ceiling and basket (so situations with the same solids share one compiled model), or None
    where it has no clutter (or is None)."""
    from .situation import Situation

    s = Situation.of(situation)
    if s is None or not s.has_clutter:
        return None
    return Situation(box=s.box, ceiling_z=s.ceiling_z, basket=s.basket)


def get_model(spec: TaskSpec = DEFAULT_SPEC, robot: str = "ideal", situation=None):
    """The compiled scene for `spec`, `robot` and the solids of `situation` (models/*.xml for the
    default spec in a source checkout, else generated in memory: :func:`throwing.model.model_dir_for`).
    Cached per (spec, robot, solids): a search builds its model once."""
    from . import model

    model.check_robot(robot)
    d = model.model_dir_for(spec)
    return _cached_model(spec, None if d is None else str(d), robot, clutter_of(situation))


def _reference(theta_init, weights, spec, n0, n1, h):
    """Joint reference q(t_n) for n = n0 - 1 .. n1 (t clamped to [0, T]), (N, 3, n1 - n0 + 2)."""
    n = np.arange(n0 - 1, n1 + 1)
    t = np.clip(n, 0, None) * h
    q, _, _ = kinematics.joint_trajectory(theta_init, weights, spec, t=t)
    return q


def _controls(qref, h):
    """ctrl for steps n0 .. n1 - 1 from q(t_{n0-1}) .. q(t_{n1}) (N, 3, m + 2) -> (N, m, 3)."""
    from .model import ARMATURE, KP, KV

    qm, q0, qp = qref[..., :-2], qref[..., 1:-1], qref[..., 2:]
    acc = (qp - 2.0 * q0 + qm) / h**2
    vel = (q0 - qm) / h
    ctrl = q0 + (ARMATURE * acc + KV * vel) / KP
    return np.ascontiguousarray(ctrl.transpose(0, 2, 1))


def initial_states(M, theta_init):
    """Full-physics states at t = 0: arm at theta_init at rest, ball seated at the tip. (N, nstate)"""
    import mujoco

    m = M.model
    nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    st = np.zeros((len(theta_init), nstate))
    tip = kinematics.points(theta_init[:, :, None], M.spec)[:, 2, :, 0]
    st[:, 1 + M.arm_qpos] = theta_init
    st[:, 1 + M.ball_qpos[0]] = tip[:, 0]
    st[:, 1 + M.ball_qpos[1]] = tip[:, 1]
    return st


def clear_radius(spec: TaskSpec = DEFAULT_SPEC) -> float:
    """Distance from the shoulder beyond which the ball cannot touch the arm [m]."""
    return spec.reach + geometry.bowl_extent(spec) + spec.ball_radius + 0.002


def _land(x, z, vx, vz, g, plane):
    """Exact ballistic landing x and flight time from (x, z, vx, vz) onto z = plane. (N,)"""
    return analytic.landing(np.stack([x, z], 1), np.stack([vx, vz], 1), g, plane)


#: Time step of the free-flight look-ahead that decides a ball is clear of the arm [s].
LOOKAHEAD_DT = 0.001
#: Extra clearance the look-ahead demands beyond contact [m].
LOOKAHEAD_MARGIN = 0.001


def may_touch(theta_init, weights, t0: float, ball, spec: TaskSpec = DEFAULT_SPEC):
    """Whether free balls could touch the arm again before they land or leave its reach.

    Args: theta_init, weights: (c, 3), (c, 3, J); t0: now [s]; ball: (c, 4) x, z, vx, vz.
    The ball's parabola and the arm's reference are sampled every LOOKAHEAD_DT; a sample
    counts as touching if the ball comes within radius + margin + the distance both can
    move in half a sample of any capsule of :func:`throwing.geometry.arm_capsules`. Evaluated in blocks of
    samples; a ball leaves as soon as it touches or is out of reach. Returns (c,) bool.
    """
    g, r = spec.gravity, spec.ball_radius
    r_clear = clear_radius(spec)
    touch = np.zeros(len(ball), dtype=bool)
    alive = np.arange(len(ball))
    block = 25
    for k0 in range(0, int(round(1.0 / LOOKAHEAD_DT)), block):
        if len(alive) == 0:
            break
        s = (k0 + 1 + np.arange(block)) * LOOKAHEAD_DT
        x, z, vx, vz = (ball[alive, i:i + 1] for i in range(4))
        bx = x + vx * s
        bz = z + vz * s - 0.5 * g * s * s
        gone = (bz <= r) | (np.hypot(bx, bz - spec.shoulder_height) >= r_clear)
        # Samples up to the first one out of reach count (it cannot come back within it).
        live = np.cumsum(gone, axis=1) == 0
        q, qd, _ = kinematics.joint_trajectory(theta_init[alive], weights[alive], spec, t=t0 + s)
        a, b, rad, speed = geometry.arm_capsules(q, qd, spec)
        vb = np.hypot(vx, vz - g * s)
        d = geometry.segment_distance(bx[:, None], bz[:, None], a[:, :, 0], a[:, :, 1], b[:, :, 0], b[:, :, 1])
        need = (r + rad)[None, :, None] + LOOKAHEAD_MARGIN + 0.5 * LOOKAHEAD_DT * (speed + vb[:, None])
        hit = ((d < need) & live[:, None]).any(axis=(1, 2))
        touch[alive[hit]] = True
        alive = alive[~hit & ~gone.any(axis=1)]
    touch[alive] = True  # still within reach after the horizon: keep simulating
    return touch


def flight_may_hit(ball, solids, spec: TaskSpec = DEFAULT_SPEC):
    """Whether free balls (..., 4) = x, z, vx, vz may come within SOLID_MARGIN of any of `solids`
    [(x0, x1, z0, z1)] on their parabolas down to z = ball_radius (:func:`throwing.geometry.flight_may_touch`,
    a necessary condition, so False means clear). Returns (...) bool."""
    shape = ball.shape[:-1]
    b = ball.reshape(-1, 4)
    p0, v0 = b[:, :2], b[:, 2:]
    _, tf = analytic.landing(p0, v0, spec.gravity, spec.ball_radius)
    hit = np.zeros(len(b), dtype=bool)
    for box in solids:
        hit |= geometry.flight_may_touch(p0, v0, tf, box, spec.ball_radius + SOLID_MARGIN, spec.gravity)
    return hit.reshape(shape)


def arm_near_until(theta_init, weights, solids, spec: TaskSpec = DEFAULT_SPEC, margin: float = ARM_SOLID_MARGIN):
    """The last sample time [s] at which the arm's reference may come within `margin` (plus what
    its capsules move in half a sample) of any of `solids`, (N,); -1 where it never does.

    The capsules are :func:`throwing.geometry.arm_capsules` (the MJCF's collision geoms) at the
    spec's sample times t = 0 .. T."""
    t = spec.times
    q, qd, _ = kinematics.joint_trajectory(theta_init, weights, spec, t=t)
    a, b, rad, speed = geometry.arm_capsules(q, qd, spec)
    need = rad[None, :, None] + margin + 0.5 * spec.dt * speed
    near = np.zeros((len(theta_init), len(t)), dtype=bool)
    for box in solids:
        d = geometry.segment_box_distance(a[:, :, 0], a[:, :, 1], b[:, :, 0], b[:, :, 1], box)
        near |= (d < need).any(axis=1)
    last = len(t) - 1 - np.argmax(near[:, ::-1], axis=1)
    return np.where(near.any(axis=1), t[np.minimum(last + 1, len(t) - 1)], -1.0)


def simulate(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, trajectories: bool = False,
             threads: int | None = None, progress: bool = False, robot: str = "ideal",
             variation=None, situation=None):
    """Simulate N motions in MuJoCo.

    Args:
        theta_init: (N, 3) [rad]; weights: (N, 3, J) [rad].
        trajectories: also return times (K,), q, qd (N, 3, K), points (N, 3, 2, K) and ball
            (N, 2, K) at the spec's sample times (ball on its parabola after it is clear of
            the arm, resting where it lands).
        threads: rollout threads (default: all cores).
        progress: show a tqdm progress bar.
        robot: 'ideal' (kinematic replay) or 'servo' (computed-torque control of a physical
            arm, :mod:`throwing.servo`).
        variation: a :class:`throwing.servo.Variation` (every row its own ball, friction,
            start offset and sensor noise; the draws are returned as ``trial_*`` fields) or None.
        situation: a :class:`throwing.situation.Situation` (or what :meth:`Situation.of` takes) or
            None. With clutter (boxes, ceiling, basket) its solids are collision geoms of the
            scene and the ball's flight is simulated as long as one may be in its way (see the
            module docstring); without clutter it changes nothing.
    Returns:
        dict with the fields of :data:`throwing.analytic.RESULT_FIELDS` (same shapes and
        units; release_index = first sample index k with t_k >= release_time) plus
        unstable (N, bool), track_rms / track_max (N, 3) [rad] (|q - q_ref| over the
        simulated steps), landing_x_z0 (N) [m], arm_contact_after_release (N, bool),
        mj_warnings (MuJoCo warning counts, summed), mj_steps (steps simulated, total),
        torque_peak / torque_demand_peak (N, 3) [N m] (largest |actuator force| applied /
        asked for by the control law before the torque limit), saturated_steps (N, 3) (steps
        at the limit), saturated (N, bool), arm_obstacle_contacts (N, int: steps of the motion,
        t <= T, with a contact of the arm with a solid of the situation), ball_obstacle_contact
        (N, bool: the ball touched a solid or the ceiling in the bowl or before it first touched
        the floor); both 0 / False without clutter. With clutter and `trajectories`, also
        ball_path (N, 2, K') the simulated ball centre at t = k dt up to where its flight was
        handed to the parabola (NaN after; K' covers T + CLUTTER_POST_T).
    """
    import mujoco
    from mujoco import rollout

    theta_init = np.ascontiguousarray(theta_init, dtype=np.float64)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    n = len(theta_init)
    from . import servo

    M = get_model(spec, robot, situation)
    m = M.model
    h = m.opt.timestep
    g = spec.gravity
    n_max = int(round((spec.duration + POST_T) / h))
    stride = int(round(spec.dt / h))
    clutter = bool(M.solids)
    arm_steps = np.zeros(n, dtype=np.int64)
    ball_hit = np.zeros(n, dtype=bool)
    if clutter:
        solids = [box for _, box in M.solids]
        n_post, n_T = n_max, int(round(spec.duration / h))
        n_max = int(round((spec.duration + CLUTTER_POST_T) / h))
        n_held = int(round(HELD_T / h))
        flying = np.ones(n, dtype=bool)  # the ball's part of the motion goes on
        arm_end = np.full(n, -1, dtype=np.int64)  # last step whose arm contacts may matter
        margin = SERVO_ARM_SOLID_MARGIN if robot == "servo" else ARM_SOLID_MARGIN
        if trajectories:
            K_path = n_max // stride + 1
            traj_path = np.full((n, 2, K_path), np.nan)
    threads = (os.cpu_count() or 1) if threads is None else max(1, threads)
    r_clear = clear_radius(spec)
    ia, ib = 1 + M.arm_qpos, 1 + M.ball_qpos
    vb = 1 + m.nq + M.ball_dof

    def ball4(s_):  # ball (x, z, vx, vz) at the step times (leapfrog: v is a half step old)
        return np.stack([s_[..., ib[0]], s_[..., ib[1]], s_[..., vb[0]],
                         s_[..., vb[1]] - g * h / 2], axis=-1)

    last_bowl = np.full(n, -1, dtype=np.int64)  # last step index n (time n h) with bowl contact
    last_arm = np.full(n, -1, dtype=np.int64)
    start_ok = np.ones(n, dtype=bool)
    done_step = np.full(n, -1, dtype=np.int64)
    done_state = np.full((n, 4), np.nan)
    rel_state = np.full((n, 4), np.nan)
    unstable = np.zeros(n, dtype=bool)
    sq_err = np.zeros((n, 3))
    max_err = np.zeros((n, 3))
    n_err = np.zeros(n)
    K = spec.n_samples
    if trajectories:
        traj_ball = np.full((n, 2, K), np.nan)
        traj_q = np.full((n, 3, K), np.nan)
    warnings = np.zeros(mujoco.mjtWarning.mjNWARNING.value, dtype=np.int64)
    total_steps = 0
    gain = m.actuator_gainprm[:3, 0].copy()
    bias = m.actuator_biasprm[:3, :3].copy()  # force = gain ctrl + b0 + b1 q + b2 qd
    limit = np.where(m.actuator_forcelimited[:3] > 0, m.actuator_forcerange[:3, 1], np.inf)
    torque_peak = np.zeros((n, 3))
    demand_peak = np.zeros((n, 3))
    sat_steps = np.zeros((n, 3), dtype=np.int64)
    va = 1 + m.nq + M.arm_dof
    draws = models = None
    if variation is not None:
        draws = servo.draw(variation, n, spec)

    bar = None
    if progress:
        from .progress import bar as progress_bar

        bar = progress_bar(total=n, unit="throw", desc="mujoco", leave=False)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    runner = rollout.Rollout(nthread=threads if threads > 1 else 0)
    try:
        for b0 in range(0, n, BATCH):
            rows = np.arange(b0, min(b0 + BATCH, n))
            state = initial_states(M, theta_init[rows])
            if draws is not None:  # this batch's models and sensor noise
                state[:, ib] = servo.ball_start(theta_init[rows], draws.ball_radius[rows],
                                                   draws.offset[rows], spec)
                models = dict(zip(rows.tolist(), servo.varied_models(M, draws, rows)))
                n_q, n_qd = draws.noise(rows, n_max)
                # Measured = true + noise, so the law's ctrl shifts by -(n_q + KV / KP n_qd).
                noise_shift = -(n_q + (-bias[:, 2] / gain) * n_qd)
                noise_row = {int(r): k for k, r in enumerate(rows)}
            if robot == "servo":  # feed-forward of the whole horizon, (B, n_max, 3)
                qs, vs, accs = servo.reference_steps(
                    _reference(theta_init[rows], weights[rows], spec, 0, n_max, h), h)
                ff = servo.feedforward(qs, vs, accs, spec)
                ff_ctrl = qs + (ff + (-bias[:, 2]) * vs) / gain
                ff_row = {int(r): k for k, r in enumerate(rows)}
            if trajectories:
                traj_q[rows, :, 0] = theta_init[rows]
                traj_ball[rows, :, 0] = state[:, ib]
            if clutter:
                until = arm_near_until(theta_init[rows], weights[rows], solids, spec, margin)
                arm_end[rows] = np.where(until >= 0, np.minimum(np.ceil(until / h - 1e-9), n_T), -1)
                if trajectories:
                    traj_path[rows, :, 0] = state[:, ib]
            step = 0  # `state` is at time step * h
            while len(rows) and step < n_max:
                ms = min(CHUNK, n_max - step)
                if clutter and step < n_post:  # a chunk ends at T + POST_T (the held balls drop out)
                    ms = min(ms, n_post - step)
                qref = _reference(theta_init[rows], weights[rows], spec, step, step + ms, h)
                if robot == "servo":
                    ctrl = ff_ctrl[[ff_row[int(r)] for r in rows], step:step + ms]
                else:
                    ctrl = _controls(qref, h)
                if draws is not None:
                    ctrl = ctrl + noise_shift[[noise_row[int(r)] for r in rows], step:step + ms]
                ctrl = np.ascontiguousarray(ctrl)
                mods = m if models is None else [models[int(r)] for r in rows]
                st, sd = runner.rollout(mods, datas, state, ctrl)
                total_steps += len(rows) * ms
                for d in datas:
                    warnings += [wn.number for wn in d.warning]
                    for wn in d.warning:
                        wn.number = 0
                idx = step + 1 + np.arange(ms)  # step index of st[:, j]
                # Stability: MuJoCo resets the data (time back to 0) on a bad qacc.
                bad = ~np.isfinite(st).all(axis=(1, 2))
                bad |= np.abs(st[:, :, 0] - idx * h).max(axis=1) > h / 2
                fast = np.hypot(st[:, :, vb[0]], st[:, :, vb[1]]) > MAX_SPEED
                if clutter:  # after its flight, a ball the arm knocks about is no blow-up
                    fast &= flying[rows][:, None]
                bad |= fast.any(axis=1)
                bowl = sd[:, :, M.sensor_bowl] > 0
                arm = sd[:, :, M.sensor_arm] > 0
                if step == 0:
                    # The ball starts touching at zero distance; it must be pressed into
                    # the bowl (a contact) at t = dt, the first sample after the start.
                    start_ok[rows] = bowl[:, stride - 1]
                # Finished: out of the arm's reach, or (at the chunk's end) free and clear of
                # the arm for the rest of its flight (look-ahead).
                dist = np.hypot(st[:, :, ib[0]], st[:, :, ib[1]] - spec.shoulder_height)
                out_of_reach = (dist > r_clear) & ~arm
                fin = out_of_reach.any(axis=1)
                first = np.where(fin, np.argmax(out_of_reach, axis=1), ms - 1)
                had_bowl = (last_bowl[rows] >= 0) | bowl.any(axis=1)
                if not clutter:
                    cand = np.where(~fin & ~bad & had_bowl & ~arm[:, -1])[0]
                    if len(cand):
                        clear = ~may_touch(theta_init[rows[cand]], weights[rows[cand]],
                                           idx[-1] * h, ball4(st[cand, -1]), spec)
                        fin[cand[clear]] = True
                    upto = np.where(fin, first, ms)  # samples [0, upto) belong to the motion
                    done_j = first + 1  # index into [state, st...] of the state the flight starts from
                else:
                    live_r = flying[rows]
                    b_solid = sd[:, :, M.sensor_ball_solid] > 0
                    clear_s = ~b_solid & ~flight_may_hit(ball4(st), solids, spec)
                    landed = (st[:, :, ib[1]] < spec.ball_radius) & ~bowl & ~arm
                    ev = (out_of_reach & clear_s) | landed
                    fin = ev.any(axis=1)
                    first = np.where(fin, np.argmax(ev, axis=1), ms - 1)
                    on_floor = fin & landed[np.arange(len(rows)), first]
                    # A landed ball's flight starts from the step before it touched the floor.
                    done_j = np.where(on_floor, first, first + 1)
                    cand = np.where(~fin & ~bad & had_bowl & ~arm[:, -1] & clear_s[:, -1] & live_r)[0]
                    if len(cand):
                        clear = ~may_touch(theta_init[rows[cand]], weights[rows[cand]],
                                           idx[-1] * h, ball4(st[cand, -1]), spec)
                        fin[cand[clear]] = True
                    fin &= live_r
                    drop = np.zeros(len(rows), dtype=bool)
                    if step + ms == n_post:  # still the arm's (or never in the bowl): no throw
                        held = np.maximum(np.where(bowl.any(axis=1), idx[ms - 1 - np.argmax(bowl[:, ::-1], axis=1)],
                                                   last_bowl[rows]),
                                          np.where(arm.any(axis=1), idx[ms - 1 - np.argmax(arm[:, ::-1], axis=1)],
                                                   last_arm[rows]))
                        drop = live_r & ~fin & ((held >= n_post - n_held) | ~had_bowl)
                    # A ball come to rest on a solid (the ball's rolling friction holds it on a box's
                    # top, even on its edge) stays there: its part ends without a landing.
                    pos = st[:, :, ib]
                    still = (np.abs(pos - pos[:, -1:]).max(axis=(1, 2)) < REST_MOVE) & b_solid[:, -1]
                    drop |= live_r & ~fin & still & ~bowl.any(axis=1) & ~arm.any(axis=1)
                    upto = np.where(live_r, np.where(fin, first, ms), 0)
                    jj = np.arange(ms)[None, :]
                    # A step's sensors report the state it starts from (sd[j]: the state before
                    # st[j]): the ball's states up to the last one of its part are sd[0 .. upto].
                    ball_hit[rows] |= (b_solid & (jj <= upto[:, None]) & live_r[:, None]).any(axis=1)
                    arm_steps[rows] += ((sd[:, :, M.sensor_arm_solid] > 0) & (idx - 1 <= n_T)[None, :]).sum(axis=1)
                    if trajectories:  # the simulated ball, up to the state its parabola starts from
                        for j in np.where(idx % stride == 0)[0]:
                            ok = live_r & (j <= upto)
                            traj_path[rows[ok], :, idx[j] // stride] = st[ok, j][:, ib]
                jj = np.arange(ms)[None, :]
                within = jj < upto[:, None]
                bowl &= within
                arm &= within
                any_b, any_a = bowl.any(axis=1), arm.any(axis=1)
                lb = idx[ms - 1 - np.argmax(bowl[:, ::-1], axis=1)]
                la = idx[ms - 1 - np.argmax(arm[:, ::-1], axis=1)]
                last_bowl[rows] = np.where(any_b, lb, last_bowl[rows])
                last_arm[rows] = np.where(any_a, la, last_arm[rows])
                # Torques: applied (sensor, after the limit) and asked for (the law before it);
                # the law acts at the step's start state: the previous step's end.
                tq = np.where(within[:, :, None], np.abs(sd[:, :, M.sensor_torque]), 0.0)
                prev = np.concatenate([state[:, None], st[:, :-1]], axis=1)
                dem = gain * ctrl + bias[:, 0] + bias[:, 1] * prev[:, :, ia] + bias[:, 2] * prev[:, :, va]
                dem = np.where(within[:, :, None], np.abs(dem), 0.0)
                torque_peak[rows] = np.maximum(torque_peak[rows], tq.max(axis=1))
                demand_peak[rows] = np.maximum(demand_peak[rows], dem.max(axis=1))
                sat_steps[rows] += (tq >= limit * (1 - 1e-9)).sum(axis=1)
                err = np.abs(st[:, :, ia] - qref[:, :, 2:].transpose(0, 2, 1))
                err = np.where(within[:, :, None], err, 0.0)
                sq_err[rows] += (err**2).sum(axis=1)
                max_err[rows] = np.maximum(max_err[rows], err.max(axis=1))
                n_err[rows] += within.sum(axis=1)
                # Release state: the first step after the last bowl contact, if in this chunk.
                rel_j = last_bowl[rows] + 1 - (step + 1)
                r_ok = (rel_j >= 0) & (rel_j < ms)
                if clutter:
                    r_ok &= live_r
                r_ = np.where(r_ok)[0]
                if len(r_):
                    rel_state[rows[r_]] = ball4(st[r_, rel_j[r_]])
                if trajectories:
                    for j in np.where(idx % stride == 0)[0]:
                        k = idx[j] // stride
                        if k < K:
                            live = j < upto
                            traj_q[rows[live], :, k] = st[live, j][:, ia]
                            traj_ball[rows[live], :, k] = st[live, j][:, ib]
                f_ = np.where(fin & ~bad)[0]
                if len(f_):
                    ext = np.concatenate([state[f_, None], st[f_]], axis=1)  # states at step + 0 .. ms
                    done_step[rows[f_]] = step + done_j[f_]
                    done_state[rows[f_]] = ball4(ext[np.arange(len(f_)), done_j[f_]])
                unstable[rows[bad]] = True
                keep = ~(fin | bad)
                if clutter:  # rows stay while their ball flies or their arm may still touch a solid
                    flying[rows] = live_r & ~fin & ~drop
                    keep = ~bad & (flying[rows] | (idx[-1] < arm_end[rows]))
                if bar is not None:
                    bar.update(int((~keep).sum()))
                state = np.ascontiguousarray(st[keep, -1])
                rows = rows[keep]
                step += ms
            if bar is not None and len(rows):
                bar.update(len(rows))
    finally:
        runner.close()
        if bar is not None:
            bar.close()

    released = (done_step >= 0) & (last_bowl >= 0) & ~unstable
    x, z, vx, vz = done_state.T
    landing_x, tf = _land(x, z, vx, vz, g, spec.ball_radius)
    landing_z0, _ = _land(x, z, vx, vz, g, 0.0)
    nan = np.where(released, 1.0, np.nan)
    release_time = (last_bowl + 1) * h * nan
    q0, qd0, qdd0 = kinematics.joint_trajectory(theta_init, weights, spec, t=np.zeros(1))
    start_margin = kinematics.contact_margin(q0, qd0, qdd0, spec)[:, 0]
    q, qd, _ = kinematics.joint_trajectory(theta_init, weights, spec)
    within = analytic.limits_ok(q, qd, spec)
    rel_idx = np.where(released, np.ceil(np.nan_to_num(release_time) / spec.dt - 1e-9), -1)
    out = {
        "released": released,
        "release_index": rel_idx.astype(np.int64),
        "release_time": release_time,
        "release_pos": rel_state[:, :2] * nan[:, None],
        "release_vel": rel_state[:, 2:] * nan[:, None],
        "landing_x": landing_x * nan,
        "flight_time": (done_step * h + tf) * nan - release_time,
        "contact_at_start": (start_margin >= 0) & start_ok,
        "within_limits": within,
        "unstable": unstable,
        "track_rms": np.sqrt(sq_err / np.maximum(n_err, 1)[:, None]),
        "track_max": max_err,
        "landing_x_z0": landing_z0 * nan,
        "arm_contact_after_release": released & (last_arm > last_bowl),
        "clear_time": done_step * h * nan,
        "clear_state": done_state * nan[:, None],
        "torque_peak": torque_peak,
        "torque_demand_peak": demand_peak,
        "saturated_steps": sat_steps,
        "saturated": (sat_steps > 0).any(axis=1),
    }
    out["arm_obstacle_contacts"] = arm_steps
    out["ball_obstacle_contact"] = ball_hit
    if draws is not None:
        out.update({"trial_" + k: v for k, v in draws.as_dict().items()})
    out["valid"] = analytic.is_valid(out["landing_x"], out["contact_at_start"], within, spec) & ~unstable
    out["mj_warnings"] = warnings
    out["mj_steps"] = np.array(total_steps)
    if trajectories:
        out.update(_finish_trajectories(theta_init, weights, spec, out, traj_q, traj_ball,
                                        done_step, done_state, h, stride))
        if clutter:
            out["ball_path"] = traj_path
    return out


def _finish_trajectories(theta_init, weights, spec, out, traj_q, traj_ball, done_step,
                         done_state, h, stride):
    """Fill the samples after the ball is clear with its exact parabola, then the rest."""
    t = spec.times
    q_ref, qd, _ = kinematics.joint_trajectory(theta_init, weights, spec)
    q = np.where(np.isnan(traj_q), q_ref, traj_q)
    ball = traj_ball.copy()
    ok = done_step >= 0
    g, r = spec.gravity, spec.ball_radius
    for i in np.where(ok)[0]:
        t0 = done_step[i] * h
        x, z, vx, vz = done_state[i]
        _, tf = _land(np.array([x]), np.array([z]), np.array([vx]), np.array([vz]), g, r)
        s = np.clip(t - t0, 0.0, tf[0])
        after = t > t0
        ball[i, 0, after] = x + vx * s[after]
        ball[i, 1, after] = z + vz * s[after] - 0.5 * g * s[after] ** 2
    # Samples never reached (unstable / not released): hold the last known ball position.
    for i in np.where(np.isnan(ball[:, 0]).any(axis=1))[0]:
        good = np.where(~np.isnan(ball[i, 0]))[0]
        last = good[-1] if len(good) else 0
        ball[i, :, last + 1:] = ball[i, :, last:last + 1]
    pts = kinematics.points(q, spec)
    return {"times": t, "q": q, "qd": qd, "points": pts, "ball": ball}


# ------------------------------------------------------------------------ benchmark
def _python_loop(M, theta_init, weights, spec):
    """Baseline: one motion at a time, mj_step in a Python loop over the full horizon."""
    import mujoco

    m = M.model
    d = mujoco.MjData(m)
    h = m.opt.timestep
    n_max = int(round((spec.duration + POST_T) / h))
    for i in range(len(theta_init)):
        st = initial_states(M, theta_init[i:i + 1])[0]
        mujoco.mj_setState(m, d, st, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        qref = _reference(theta_init[i:i + 1], weights[i:i + 1], spec, 0, n_max, h)
        ctrl = _controls(qref, h)[0]
        for k in range(n_max):
            d.ctrl[:] = ctrl[k]
            mujoco.mj_step(m, d)


def bench(n: int = 2000, n_loop: int = 20, seed: int = 0, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Throws/s of :func:`simulate` (batched rollout) beside a per-step Python loop.

    Motions: `n` valid dataset-like motions (uniform candidates screened by the analytic
    backend). Returns dict: n, throws_per_s, seconds, n_loop, loop_throws_per_s,
    loop_seconds, speedup, threads, timestep, steps_per_throw.
    """
    th, w = sample_valid(n, seed, spec)
    M = get_model(spec)
    simulate(th[:8], w[:8], spec)  # warm up (model compile, thread pool)
    t0 = time.perf_counter()
    res = simulate(th, w, spec)
    dt = time.perf_counter() - t0
    t0 = time.perf_counter()
    _python_loop(M, th[:n_loop], w[:n_loop], spec)
    dt_loop = time.perf_counter() - t0
    return {
        "n": int(n),
        "throws_per_s": n / dt,
        "seconds": dt,
        "n_loop": int(n_loop),
        "loop_throws_per_s": n_loop / dt_loop,
        "loop_seconds": dt_loop,
        "speedup": (n / dt) / (n_loop / dt_loop),
        "threads": os.cpu_count() or 1,
        "timestep": M.model.opt.timestep,
        "released": int(res["released"].sum()),
    }


def sample_valid(n: int, seed: int = 0, spec: TaskSpec = DEFAULT_SPEC):
    """`n` valid motions (analytic rule) from uniform candidates: theta_init (n, 3), weights (n, 3, J)."""
    rng = np.random.default_rng(seed)
    ths, ws, have = [], [], 0
    while have < n:
        c = max(4 * n * 70, 10000)
        th, w = analytic.sample_candidates(rng, c, spec.weight_range, spec)
        v = analytic.simulate(th, w, spec)["valid"]
        ths.append(th[v])
        ws.append(w[v])
        have += int(v.sum())
    return np.concatenate(ths)[:n], np.concatenate(ws)[:n]
