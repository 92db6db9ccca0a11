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

Code: states are read through a :class:`StateLayout` (named places in MuJoCo's full physics state);
one :func:`simulate` call is a ``_Rollout`` with one method per job (batches, chunks, instability,
release, the end of the ball's flight with and without solids, the records, the result). The
benchmark is :mod:`throwing.mujoco_bench`, the sampler of valid motions :mod:`throwing.samplers`.
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import dataclass

import numpy as np

from . import analytic, geometry, kinematics
from .spec import DEFAULT_SPEC, MAX_SUBSTEPS, TaskSpec


class _QuietUnstable(logging.Filter):
    """Drop MuJoCo's "Nan, Inf or huge value in ... The simulation is unstable" warnings (relayed by
    dm_control to the absl logger, one line per environment): an extreme motion makes one per throw,
    and the backend already reports such a throw (not released, not valid; render says so)."""

    def filter(self, record):
        return "simulation is unstable" not in record.getMessage()


logging.getLogger("absl").addFilter(_QuietUnstable())


def _warning(message: bytes):
    """MuJoCo's warnings, as dm_control relays them (to the logger, whose filter drops the "unstable"
    ones): installed by :func:`get_model`, so the same holds where dm_control is never imported (the
    scene's cached XML, throwing/model.py)."""
    text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
    logging.getLogger("absl").warning(text)


_WARNING_CALLBACK = None


def _install_warning_callback():
    global _WARNING_CALLBACK
    if _WARNING_CALLBACK is not None:
        return
    import ctypes

    import mujoco

    if mujoco.get_mju_user_warning() is not None:  # dm_control (or a caller) already set one
        _WARNING_CALLBACK = True
        return
    _WARNING_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_char_p)(_warning)  # kept: C calls it later
    mujoco.set_mju_user_warning(_WARNING_CALLBACK)

#: Steps per rollout call; finished motions leave the batch between calls.
CHUNK = MAX_SUBSTEPS  # a chunk holds at least one sample dt (throwing.spec.MAX_SUBSTEPS MuJoCo steps)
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

#: Slack [m] beyond the arm's reach, the bowl's extent and the ball's radius in the radius out of
#: which the ball cannot touch the arm (covers rounding of the bound, which is exact for the reference
#: arm, and the arm's tracking error).
CLEAR_MARGIN = 0.002
#: Horizon of the free-flight look-ahead [s]: a ball still within the arm's reach after it is kept in
#: MuJoCo (it is close to the arm, rising slowly, or the motion is still going on).
LOOKAHEAD_T = 1.0
#: Samples of the look-ahead evaluated together: a ball that touches or leaves the reach early stops
#: after a block instead of paying for the whole horizon, and a block is still a vectorised call.
LOOKAHEAD_BLOCK = 25
#: Slack [steps] when a time is rounded up to a whole number of steps (or samples): a time that is a
#: whole number up to floating-point rounding stays on it instead of moving one step later.
STEP_ROUND_TOL = 1e-9
#: Relative slack of the torque limit: a force this close to it is saturated (MuJoCo clamps the force
#: to the limit, up to rounding).
SATURATION_TOL = 1e-9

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

    _install_warning_callback()
    model.check_robot(robot)
    d = model.model_dir_for(spec)
    return _cached_model(spec, None if d is None else str(d), robot, clutter_of(situation))


def reference(theta_init, weights, spec, n0, n1, h):
    """Joint reference q(t_n) for n = n0 - 1 .. n1 (t clamped to [0, T]), (N, 3, n1 - n0 + 2)."""
    n = np.arange(n0 - 1, n1 + 1)
    t = np.clip(n, 0, None) * h
    q, _, _ = kinematics.joint_trajectory(theta_init, weights, spec, t=t)
    return q


def controls(qref, h):
    """The ideal arm's ctrl for steps n0 .. n1 - 1 from its reference q(t_{n0-1}) .. q(t_{n1})
    (:func:`reference`, (N, 3, m + 2)): the feedforward of the module docstring, (N, m, 3)."""
    from .model import ARMATURE, KP, KV

    qm, q0, qp = qref[..., :-2], qref[..., 1:-1], qref[..., 2:]
    acc = (qp - 2.0 * q0 + qm) / h**2
    vel = (q0 - qm) / h
    ctrl = q0 + (ARMATURE * acc + KV * vel) / KP
    return np.ascontiguousarray(ctrl.transpose(0, 2, 1))


@dataclass(frozen=True, eq=False)
class StateLayout:
    """Named places in MuJoCo's full physics state (``mjSTATE_FULLPHYSICS``), the state vector that
    ``mujoco.rollout`` takes and returns and ``mj_getState`` / ``mj_setState`` exchange.

    Its parts follow mjtState's bit order: time (1), qpos (nq), qvel (nv), then the rest (act and, by
    MuJoCo's version, history, plastic and plugin state); the arm's and the ball's coordinates are
    the model's joint addresses (:class:`throwing.model.Model`) within qpos and qvel. Index a state
    array's last axis with them: ``st[..., layout.ball_pos]`` is the ball's (x, z) [m]. Built once
    per model (:meth:`of`).
    """

    size: int  # length of a state vector
    time: int  # t [s]
    qpos: slice  # generalized positions (nq)
    qvel: slice  # generalized velocities (nv)
    arm_q: np.ndarray  # (3,) joint angles [rad]
    arm_qd: np.ndarray  # (3,) joint velocities [rad/s]
    ball_pos: np.ndarray  # (2,) ball centre x, z [m]
    ball_vel: np.ndarray  # (2,) ball velocity vx, vz [m/s]

    @classmethod
    def of(cls, M) -> "StateLayout":
        """The layout of `M` (a :class:`throwing.model.Model`)."""
        import mujoco

        m, part = M.model, mujoco.mjtState

        def size(p):
            return mujoco.mj_stateSize(m, p)

        q0 = size(part.mjSTATE_TIME)
        v0 = q0 + size(part.mjSTATE_QPOS)
        index = [q0 + M.arm_qpos, v0 + M.arm_dof, q0 + M.ball_qpos, v0 + M.ball_dof]
        for a in index:
            a.setflags(write=False)
        return cls(size(part.mjSTATE_FULLPHYSICS), 0, slice(q0, q0 + m.nq), slice(v0, v0 + m.nv), *index)


def initial_states(M, theta_init):
    """Full-physics states at t = 0: arm at theta_init at rest, ball seated at the tip. (N, nstate)"""
    L = StateLayout.of(M)
    st = np.zeros((len(theta_init), L.size))
    tip = kinematics.points(theta_init[:, :, None], M.spec)[:, 2, :, 0]
    st[:, L.arm_q] = theta_init
    st[:, L.ball_pos[0]] = tip[:, 0]
    st[:, L.ball_pos[1]] = tip[:, 1]
    return st


def clear_radius(spec: TaskSpec = DEFAULT_SPEC) -> float:
    """Distance from the shoulder beyond which the ball cannot touch the arm [m]."""
    return spec.reach + geometry.bowl_extent(spec) + spec.ball_radius + CLEAR_MARGIN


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
    The ball's parabola and the arm's reference are sampled every LOOKAHEAD_DT up to
    LOOKAHEAD_T; a sample counts as touching if the ball comes within radius + margin + the
    distance both can move in half a sample of any capsule of :func:`throwing.geometry.arm_capsules`.
    Evaluated in blocks of LOOKAHEAD_BLOCK samples; a ball leaves as soon as it touches or is out
    of reach. Returns (c,) bool.
    """
    g, r = spec.gravity, spec.ball_radius
    r_clear = clear_radius(spec)
    touch = np.zeros(len(ball), dtype=bool)
    alive = np.arange(len(ball))
    for k0 in range(0, int(round(LOOKAHEAD_T / LOOKAHEAD_DT)), LOOKAHEAD_BLOCK):
        if len(alive) == 0:
            break
        s = (k0 + 1 + np.arange(LOOKAHEAD_BLOCK)) * LOOKAHEAD_DT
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
        theta_init: (N, 3) [rad]; weights: (N, 3, J) [rad]; checked as the analytic backend's
            (:func:`throwing.analytic.check_inputs`: real and finite).
        trajectories: also return times (K,), q, qd (N, 3, K), points (N, 3, 2, K) and ball
            (N, 2, K) at the spec's sample times (ball on its parabola after it is clear of
            the arm, resting where it lands).
        threads: rollout threads, 1 to :data:`throwing.errors.MAX_THREADS` (default: all cores).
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
    from .analytic import check_inputs
    from .errors import UserError, check_threads

    # the analytic backend's check: UserError naming the argument (shapes, counts, real finite numbers,
    # memory), before MuJoCo is touched
    theta_init, weights = check_inputs(theta_init, weights, spec, trajectories)
    threads = (os.cpu_count() or 1) if threads is None else check_threads(threads)
    if variation is not None:
        from .servo import Variation

        if not isinstance(variation, Variation):
            raise UserError(f"variation must be a throwing.servo.Variation or None, got {type(variation).__name__}")
    rollout = _Rollout(theta_init, weights, spec, get_model(spec, robot, situation), robot,
                       trajectories, variation)
    bar = None
    if progress:
        from .progress import bar as progress_bar

        bar = progress_bar(total=len(theta_init), unit="throw", desc="mujoco", leave=False)
    try:
        # A finite motion far outside the joint limits overflows the reference's velocities: it is
        # simulated quietly (MuJoCo reports it unstable, no valid throw) as on the analytic backend.
        with np.errstate(over="ignore", invalid="ignore"):
            rollout.run(threads, bar)
            return rollout.result()
    finally:
        if bar is not None:
            bar.close()


@dataclass
class _Batch:
    """Up to BATCH motions in ``mujoco.rollout``: those still simulated and their states."""

    rows: np.ndarray  # the motions still simulated (indices into N)
    state: np.ndarray  # their states at time step h (StateLayout), (len(rows), nstate)
    b0: int  # the batch's first motion: rows - b0 indexes the per-batch arrays below
    step: int = 0
    models: list | None = None  # with a variation: one MjModel per motion of the batch
    noise_shift: np.ndarray | None = None  # with a variation: the sensor noise's ctrl shift (B, n_max, 3)
    ff_ctrl: np.ndarray | None = None  # servo robot: ctrl of the whole horizon (B, n_max, 3)


@dataclass
class _Chunk:
    """What one rollout call of a batch's motions returned (steps step + 1 .. step + ms)."""

    rows: np.ndarray  # the motions (indices into N), (B,)
    step: int  # `start` is at time step * h
    ms: int  # steps simulated
    idx: np.ndarray  # step index of st[:, j], (ms,)
    start: np.ndarray  # states the chunk started from, (B, nstate)
    st: np.ndarray  # states after each step, (B, ms, nstate)
    sd: np.ndarray  # sensordata of each step's start state (sd[j]: before st[j]), (B, ms, nsensordata)
    qref: np.ndarray  # the arm's reference (:func:`reference`), (B, 3, ms + 2)
    ctrl: np.ndarray  # (B, ms, 3)
    bowl: np.ndarray  # ball-bowl contact, (B, ms) bool
    arm: np.ndarray  # ball-arm contact (any arm geom), (B, ms) bool
    live: np.ndarray  # the ball's part of the motion went on at the chunk's start, (B,) bool


class _Rollout:
    """One :func:`simulate` call, one method per job.

    The N motions run through ``mujoco.rollout`` in batches of BATCH (:meth:`_start_batch`) and
    chunks of at most CHUNK steps (:meth:`_advance`); after each chunk its states and sensors are
    read (instability, release, the end of the ball's part of the motion, with or without the
    situation's solids) and recorded in per-motion arrays of N, and the motions that are done leave
    the batch. :meth:`result` turns the records into :func:`simulate`'s dict.
    """

    def __init__(self, theta_init, weights, spec: TaskSpec, M, robot: str, trajectories: bool, variation):
        import mujoco

        from . import servo

        n = len(theta_init)
        m = M.model
        self.theta_init, self.weights, self.spec, self.M, self.robot = theta_init, weights, spec, M, robot
        self.trajectories = trajectories
        self.layout = StateLayout.of(M)
        self.h = h = m.opt.timestep
        self.g = spec.gravity
        self.stride = int(round(spec.dt / h))  # steps per sample of the spec
        self.n_T = int(round(spec.duration / h))  # steps of the motion
        self.n_post = int(round((spec.duration + POST_T) / h))  # steps to T + POST_T
        self.clutter = bool(M.solids)
        self.solids = [box for _, box in M.solids]
        # Without solids every ball is done by T + POST_T; with them it may fly on.
        self.n_max = int(round((spec.duration + CLUTTER_POST_T) / h)) if self.clutter else self.n_post
        self.n_held = int(round(HELD_T / h))
        self.arm_margin = SERVO_ARM_SOLID_MARGIN if robot == "servo" else ARM_SOLID_MARGIN
        self.r_clear = clear_radius(spec)
        self.gain = m.actuator_gainprm[:3, 0].copy()
        self.bias = m.actuator_biasprm[:3, :3].copy()  # force = gain ctrl + b0 + b1 q + b2 qd
        self.limit = np.where(m.actuator_forcelimited[:3] > 0, m.actuator_forcerange[:3, 1], np.inf)
        self.draws = None if variation is None else servo.draw(variation, n, spec)

        self.n = n
        self.last_bowl = np.full(n, -1, dtype=np.int64)  # last step index n (time n h) with bowl contact
        self.last_arm = np.full(n, -1, dtype=np.int64)
        self.start_ok = np.ones(n, dtype=bool)
        self.done_step = np.full(n, -1, dtype=np.int64)  # step whose ball state the parabola starts from
        self.done_state = np.full((n, 4), np.nan)
        self.rel_state = np.full((n, 4), np.nan)
        self.unstable = np.zeros(n, dtype=bool)
        self.sq_err = np.zeros((n, 3))
        self.max_err = np.zeros((n, 3))
        self.n_err = np.zeros(n)
        self.torque_peak = np.zeros((n, 3))
        self.demand_peak = np.zeros((n, 3))
        self.sat_steps = np.zeros((n, 3), dtype=np.int64)
        self.arm_steps = np.zeros(n, dtype=np.int64)
        self.ball_hit = np.zeros(n, dtype=bool)
        self.flying = np.ones(n, dtype=bool)  # the ball's part of the motion goes on
        self.arm_end = np.full(n, -1, dtype=np.int64)  # last step whose arm contacts may matter
        self.warnings = np.zeros(mujoco.mjtWarning.mjNWARNING.value, dtype=np.int64)
        self.total_steps = 0
        if trajectories:
            self.traj_ball = np.full((n, 2, spec.n_samples), np.nan)
            self.traj_q = np.full((n, 3, spec.n_samples), np.nan)
            if self.clutter:
                self.traj_path = np.full((n, 2, self.n_max // self.stride + 1), np.nan)

    # ------------------------------------------------------------ driving the rollout
    def run(self, threads: int, bar=None):
        """Simulate every motion, batch by batch, on `threads` rollout threads; `bar` (tqdm or
        None) counts the motions done."""
        import mujoco
        from mujoco import rollout

        datas = [mujoco.MjData(self.M.model) for _ in range(threads)]
        runner = rollout.Rollout(nthread=threads if threads > 1 else 0)
        try:
            for b0 in range(0, self.n, BATCH):
                b = self._start_batch(np.arange(b0, min(b0 + BATCH, self.n)))
                while len(b.rows) and b.step < self.n_max:
                    left = self._advance(b, runner, datas)
                    if bar is not None:
                        bar.update(left)
                if bar is not None and len(b.rows):
                    bar.update(len(b.rows))
        finally:
            runner.close()

    def _start_batch(self, rows) -> _Batch:
        """The batch of `rows` at t = 0: initial states, with a variation its models and sensor noise,
        for the servo robot its feedforward, and the records that start at t = 0."""
        from . import servo

        spec, h, L, d = self.spec, self.h, self.layout, self.draws
        b = _Batch(rows=rows, state=initial_states(self.M, self.theta_init[rows]), b0=int(rows[0]))
        if d is not None:
            b.state[:, L.ball_pos] = servo.ball_start(self.theta_init[rows], d.ball_radius[rows],
                                                      d.offset[rows], spec)
            b.models = servo.varied_models(self.M, d, rows)
            n_q, n_qd = d.noise(rows, self.n_max)
            # Measured = true + noise, so the law's ctrl shifts by -(n_q + KV / KP n_qd).
            b.noise_shift = -(n_q + (-self.bias[:, 2] / self.gain) * n_qd)
        if self.robot == "servo":  # feed-forward of the whole horizon, (B, n_max, 3)
            qs, vs, accs = servo.reference_steps(
                reference(self.theta_init[rows], self.weights[rows], spec, 0, self.n_max, h), h)
            ff = servo.feedforward(qs, vs, accs, spec)
            b.ff_ctrl = qs + (ff + (-self.bias[:, 2]) * vs) / self.gain
        if self.trajectories:
            self.traj_q[rows, :, 0] = self.theta_init[rows]
            self.traj_ball[rows, :, 0] = b.state[:, L.ball_pos]
        if self.clutter:
            until = arm_near_until(self.theta_init[rows], self.weights[rows], self.solids, spec, self.arm_margin)
            self.arm_end[rows] = np.where(until >= 0, np.minimum(np.ceil(until / h - STEP_ROUND_TOL), self.n_T), -1)
            if self.trajectories:
                self.traj_path[rows, :, 0] = b.state[:, L.ball_pos]
        return b

    def _advance(self, b: _Batch, runner, datas) -> int:
        """Simulate one chunk of `b`, record it, and drop the motions that are done from `b`.
        Returns how many left."""
        c = self._step_chunk(b, runner, datas)
        bad = self._unstable_rows(c)
        if c.step == 0:
            self._check_start(c)
        if self.clutter:
            fin, upto, done_j, drop = self._end_of_flight_cluttered(c, bad)
        else:
            fin, upto, done_j = self._end_of_flight(c, bad)
            drop = np.zeros(len(c.rows), dtype=bool)
        # Steps [0, upto) of the chunk belong to the motion; the ball's flight from its end is exact.
        within = np.arange(c.ms)[None, :] < upto[:, None]
        self._record_contacts(c, within)
        self._record_torques(c, within)
        self._record_tracking(c, within)
        self._record_release(c)
        if self.trajectories:
            self._record_samples(c, upto)
        self._record_done(c, fin & ~bad, done_j)
        self.unstable[c.rows[bad]] = True
        # Rows stay while their ball flies or (with solids) their arm may still touch a solid.
        self.flying[c.rows] = c.live & ~fin & ~drop
        keep = ~bad & (self.flying[c.rows] | (c.idx[-1] < self.arm_end[c.rows]))
        b.state = np.ascontiguousarray(c.st[keep, -1])
        b.rows = b.rows[keep]
        b.step += c.ms
        return int((~keep).sum())

    def _step_chunk(self, b: _Batch, runner, datas) -> _Chunk:
        """Run the next chunk of `b` (controls from the reference), counting steps and warnings."""
        M, h, step = self.M, self.h, b.step
        ms = min(CHUNK, self.n_max - step)
        if step < self.n_post:  # a chunk ends at T + POST_T (with solids, the held balls drop out there)
            ms = min(ms, self.n_post - step)
        rows, k, steps = b.rows, b.rows - b.b0, slice(step, step + ms)
        qref = reference(self.theta_init[rows], self.weights[rows], self.spec, step, step + ms, h)
        ctrl = controls(qref, h) if b.ff_ctrl is None else b.ff_ctrl[k, steps]
        if b.noise_shift is not None:
            ctrl = ctrl + b.noise_shift[k, steps]
        ctrl = np.ascontiguousarray(ctrl)
        models = M.model if b.models is None else [b.models[i] for i in k]
        st, sd = runner.rollout(models, datas, b.state, ctrl)
        self.total_steps += len(rows) * ms
        for d in datas:
            self.warnings += [wn.number for wn in d.warning]
            for wn in d.warning:
                wn.number = 0
        return _Chunk(rows=rows, step=step, ms=ms, idx=step + 1 + np.arange(ms), start=b.state, st=st, sd=sd,
                      qref=qref, ctrl=ctrl, bowl=sd[:, :, M.sensor_bowl] > 0, arm=sd[:, :, M.sensor_arm] > 0,
                      live=self.flying[rows])

    # ------------------------------------------------------------ reading a chunk
    def _ball4(self, s):
        """The ball's (x, z, vx, vz) at the step times from states (..., nstate) -> (..., 4): the
        leapfrog's velocity is half a step old, gravity adds - g h / 2 to it."""
        L = self.layout
        return np.stack([s[..., L.ball_pos[0]], s[..., L.ball_pos[1]], s[..., L.ball_vel[0]],
                         s[..., L.ball_vel[1]] - self.g * self.h / 2], axis=-1)

    def _unstable_rows(self, c: _Chunk):
        """(B,) bool: non-finite states, a MuJoCo reset or a blown-up ball speed in the chunk."""
        L, h = self.layout, self.h
        bad = ~np.isfinite(c.st).all(axis=(1, 2))
        # MuJoCo resets the data (time back to 0) on a bad qacc: a time more than half a step off.
        bad |= np.abs(c.st[:, :, L.time] - c.idx * h).max(axis=1) > h / 2
        fast = np.hypot(c.st[:, :, L.ball_vel[0]], c.st[:, :, L.ball_vel[1]]) > MAX_SPEED
        fast &= c.live[:, None]  # after its flight (with solids), a ball the arm knocks about is no blow-up
        return bad | fast.any(axis=1)

    def _check_start(self, c: _Chunk):
        """The ball starts touching at zero distance; it must be pressed into the bowl (a contact)
        at t = dt, the first sample after the start."""
        self.start_ok[c.rows] = c.bowl[:, self.stride - 1]

    def _out_of_reach(self, c: _Chunk):
        """(B, ms) bool: the ball is outside the disc the arm can reach and touches no arm geom."""
        L = self.layout
        dist = np.hypot(c.st[:, :, L.ball_pos[0]], c.st[:, :, L.ball_pos[1]] - self.spec.shoulder_height)
        return (dist > self.r_clear) & ~c.arm

    def _had_bowl(self, c: _Chunk):
        """(B,) bool: the ball has been in the bowl (a contact) by the chunk's end."""
        return (self.last_bowl[c.rows] >= 0) | c.bowl.any(axis=1)

    def _look_ahead(self, c: _Chunk, fin, cand):
        """Mark finished (in `fin`) the candidates `cand` (positions in the chunk) whose free ball at
        the chunk's end cannot touch the arm again (:func:`may_touch`)."""
        if len(cand):
            rows = c.rows[cand]
            clear = ~may_touch(self.theta_init[rows], self.weights[rows], c.idx[-1] * self.h,
                               self._ball4(c.st[cand, -1]), self.spec)
            fin[cand[clear]] = True

    def _end_of_flight(self, c: _Chunk, bad):
        """Without solids: which balls are done in the chunk, out of the arm's reach or (at the chunk's
        end) free and clear of the arm for the rest of their flight. Returns fin (B,), upto (B,: steps
        [0, upto) belong to the motion) and done_j (B,: index into [start, st...] of the state the exact
        flight starts from)."""
        out_of_reach = self._out_of_reach(c)
        fin = out_of_reach.any(axis=1)
        first = np.where(fin, np.argmax(out_of_reach, axis=1), c.ms - 1)
        self._look_ahead(c, fin, np.where(~fin & ~bad & self._had_bowl(c) & ~c.arm[:, -1])[0])
        return fin, np.where(fin, first, c.ms), first + 1

    def _end_of_flight_cluttered(self, c: _Chunk, bad):
        """With solids: which balls are done in the chunk: out of reach with a parabola clear of every
        solid, landed on the floor, or clear by the look-ahead; and which drop out without a throw
        (still the arm's at T + POST_T, never in the bowl, at rest on a solid). Records the ball's and
        the arm's contacts with the solids. Returns fin, upto, done_j (as :meth:`_end_of_flight`) and
        drop (B,)."""
        M, spec, st = self.M, self.spec, c.st
        b_solid = c.sd[:, :, M.sensor_ball_solid] > 0
        clear_s = ~b_solid & ~flight_may_hit(self._ball4(st), self.solids, spec)
        landed = (st[:, :, self.layout.ball_pos[1]] < spec.ball_radius) & ~c.bowl & ~c.arm
        ev = (self._out_of_reach(c) & clear_s) | landed
        fin = ev.any(axis=1)
        first = np.where(fin, np.argmax(ev, axis=1), c.ms - 1)
        on_floor = fin & landed[np.arange(len(c.rows)), first]
        # A landed ball's flight starts from the step before it touched the floor.
        done_j = np.where(on_floor, first, first + 1)
        had_bowl = self._had_bowl(c)
        self._look_ahead(c, fin, np.where(~fin & ~bad & had_bowl & ~c.arm[:, -1] & clear_s[:, -1] & c.live)[0])
        fin &= c.live
        drop = np.zeros(len(c.rows), dtype=bool)
        if c.step + c.ms == self.n_post:  # still the arm's (or never in the bowl): no throw
            held = np.maximum(_last_step(c.bowl, c.idx, self.last_bowl[c.rows]),
                              _last_step(c.arm, c.idx, self.last_arm[c.rows]))
            drop = c.live & ~fin & ((held >= self.n_post - self.n_held) | ~had_bowl)
        # A ball come to rest on a solid (the ball's rolling friction holds it on a box's
        # top, even on its edge) stays there: its part ends without a landing.
        pos = st[:, :, self.layout.ball_pos]
        still = (np.abs(pos - pos[:, -1:]).max(axis=(1, 2)) < REST_MOVE) & b_solid[:, -1]
        drop |= c.live & ~fin & still & ~c.bowl.any(axis=1) & ~c.arm.any(axis=1)
        upto = np.where(c.live, np.where(fin, first, c.ms), 0)
        self._record_solid_contacts(c, b_solid, upto)
        return fin, upto, done_j, drop

    # ------------------------------------------------------------ recording a chunk
    def _record_solid_contacts(self, c: _Chunk, b_solid, upto):
        """The ball's contacts with the solids up to the end of its part, the arm's up to T."""
        jj = np.arange(c.ms)[None, :]
        # A step's sensors report the state it starts from (sd[j]: the state before
        # st[j]): the ball's states up to the last one of its part are sd[0 .. upto].
        self.ball_hit[c.rows] |= (b_solid & (jj <= upto[:, None]) & c.live[:, None]).any(axis=1)
        arm_solid = c.sd[:, :, self.M.sensor_arm_solid] > 0
        self.arm_steps[c.rows] += (arm_solid & (c.idx - 1 <= self.n_T)[None, :]).sum(axis=1)

    def _record_contacts(self, c: _Chunk, within):
        """The last steps with a ball-bowl and a ball-arm contact within the motion."""
        rows = c.rows
        self.last_bowl[rows] = _last_step(c.bowl & within, c.idx, self.last_bowl[rows])
        self.last_arm[rows] = _last_step(c.arm & within, c.idx, self.last_arm[rows])

    def _record_torques(self, c: _Chunk, within):
        """Torques: applied (sensor, after the limit) and asked for (the law before it); the law acts
        at the step's start state: the previous step's end."""
        L, rows = self.layout, c.rows
        tq = np.where(within[:, :, None], np.abs(c.sd[:, :, self.M.sensor_torque]), 0.0)
        prev = np.concatenate([c.start[:, None], c.st[:, :-1]], axis=1)
        bias = self.bias
        dem = self.gain * c.ctrl + bias[:, 0] + bias[:, 1] * prev[:, :, L.arm_q] + bias[:, 2] * prev[:, :, L.arm_qd]
        dem = np.where(within[:, :, None], np.abs(dem), 0.0)
        self.torque_peak[rows] = np.maximum(self.torque_peak[rows], tq.max(axis=1))
        self.demand_peak[rows] = np.maximum(self.demand_peak[rows], dem.max(axis=1))
        self.sat_steps[rows] += (tq >= self.limit * (1 - SATURATION_TOL)).sum(axis=1)

    def _record_tracking(self, c: _Chunk, within):
        """|q - q_ref| of the arm over the motion's steps."""
        rows = c.rows
        err = np.abs(c.st[:, :, self.layout.arm_q] - c.qref[:, :, 2:].transpose(0, 2, 1))
        err = np.where(within[:, :, None], err, 0.0)
        self.sq_err[rows] += (err**2).sum(axis=1)
        self.max_err[rows] = np.maximum(self.max_err[rows], err.max(axis=1))
        self.n_err[rows] += within.sum(axis=1)

    def _record_release(self, c: _Chunk):
        """Release state: the ball at the first step after the last bowl contact, if in this chunk."""
        rel_j = self.last_bowl[c.rows] + 1 - (c.step + 1)
        i = np.where((rel_j >= 0) & (rel_j < c.ms) & c.live)[0]
        if len(i):
            self.rel_state[c.rows[i]] = self._ball4(c.st[i, rel_j[i]])

    def _record_samples(self, c: _Chunk, upto):
        """The arm and the ball at the spec's sample times within the motion; with solids also the
        simulated ball path, up to the state its parabola starts from."""
        L, rows = self.layout, c.rows
        for j in np.where(c.idx % self.stride == 0)[0]:
            k = c.idx[j] // self.stride
            if self.clutter:
                ok = c.live & (j <= upto)
                self.traj_path[rows[ok], :, k] = c.st[ok, j][:, L.ball_pos]
            if k < self.spec.n_samples:
                live = j < upto
                self.traj_q[rows[live], :, k] = c.st[live, j][:, L.arm_q]
                self.traj_ball[rows[live], :, k] = c.st[live, j][:, L.ball_pos]

    def _record_done(self, c: _Chunk, done, done_j):
        """Hand the balls that are done (B,) to the exact parabola: the step and ball state it starts from."""
        f = np.where(done)[0]
        if len(f):
            ext = np.concatenate([c.start[f, None], c.st[f]], axis=1)  # states at step + 0 .. ms
            self.done_step[c.rows[f]] = c.step + done_j[f]
            self.done_state[c.rows[f]] = self._ball4(ext[np.arange(len(f)), done_j[f]])

    # ------------------------------------------------------------ the result
    def result(self) -> dict:
        """:func:`simulate`'s dict from the records."""
        spec, h, g = self.spec, self.h, self.g
        theta_init, weights, unstable = self.theta_init, self.weights, self.unstable
        last_bowl, done_step, done_state = self.last_bowl, self.done_step, self.done_state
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
        rel_idx = np.where(released, np.ceil(np.nan_to_num(release_time) / spec.dt - STEP_ROUND_TOL), -1)
        out = {
            "released": released,
            "release_index": rel_idx.astype(np.int64),
            "release_time": release_time,
            "release_pos": self.rel_state[:, :2] * nan[:, None],
            "release_vel": self.rel_state[:, 2:] * nan[:, None],
            "landing_x": landing_x * nan,
            "flight_time": (done_step * h + tf) * nan - release_time,
            "contact_at_start": (start_margin >= 0) & self.start_ok,
            "within_limits": within,
            "unstable": unstable,
            "track_rms": np.sqrt(self.sq_err / np.maximum(self.n_err, 1)[:, None]),
            "track_max": self.max_err,
            "landing_x_z0": landing_z0 * nan,
            "arm_contact_after_release": released & (self.last_arm > last_bowl),
            "clear_time": done_step * h * nan,
            "clear_state": done_state * nan[:, None],
            "torque_peak": self.torque_peak,
            "torque_demand_peak": self.demand_peak,
            "saturated_steps": self.sat_steps,
            "saturated": (self.sat_steps > 0).any(axis=1),
        }
        out["arm_obstacle_contacts"] = self.arm_steps
        out["ball_obstacle_contact"] = self.ball_hit
        if self.draws is not None:
            out.update({"trial_" + k: v for k, v in self.draws.as_dict().items()})
        out["valid"] = analytic.is_valid(out["landing_x"], out["contact_at_start"], within, spec) & ~unstable
        out["mj_warnings"] = self.warnings
        out["mj_steps"] = np.array(self.total_steps)
        if self.trajectories:
            out.update(_finish_trajectories(theta_init, weights, spec, out, self.traj_q, self.traj_ball,
                                            done_step, done_state, h, self.stride))
            if self.clutter:
                out["ball_path"] = self.traj_path
        return out


def _last_step(contact, idx, before):
    """The last step index (idx (ms,)) with `contact` (B, ms) in a chunk, else `before` (B,)."""
    return np.where(contact.any(axis=1), idx[len(idx) - 1 - np.argmax(contact[:, ::-1], axis=1)], before)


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

