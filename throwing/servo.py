"""The `servo` robot: computed-torque control of a physical arm, and trial-to-trial variation.

The paper's ToroboArm follows angle, angular-velocity and angular-acceleration commands.
Here each joint's drive (``models/arm_servo.xml``, written by :mod:`throwing.model` from
the spec's ``servo_*`` fields) applies

    tau = clip(tau_ff + KP (q* - q_m) + KV (qd* - qd_m), -limit, +limit)

at every MuJoCo step (the servo rate is 1 / mj_timestep): tau_ff is MuJoCo's inverse
dynamics (``mj_inverse``) of the reference (q*, qd*, qdd*) on the controller's model of
the arm (links, armature, viscous damping; no ball: the payload is the unmodelled
"end-effector" of the paper), plus a smoothed Coulomb-friction compensation; q_m, qd_m are
the measured joint angles and velocities (true values plus sensor noise in trials).

The actuator is MuJoCo's ``general`` actuator with affine bias, force = KP ctrl - KP q - KV qd,
clipped by its forcerange, so the whole law is an open-loop ctrl sequence
ctrl = q* + (tau_ff + KV qd*) / KP - n_q - (KV / KP) n_qd and runs in ``mujoco.rollout``
(batched, C threads) like the `ideal` robot; the noises n_q, n_qd enter the same way.

Discretisation: MuJoCo's Euler step is semi-implicit (q_{n+1} = q_n + h v_{n+1}), so the
reference is used at the steps t_n = n h with qd* the backward difference and qdd* the
second difference of q*, and the inverse model enables ``invdiscrete`` (MuJoCo's
discrete-time inverse for Euler with implicit damping): with exact model and no ball, the
arm then lands on q*(t_{n+1}) at every step.

Trial variation (:class:`Variation`): each simulated row draws its own ball mass and radius,
ball-bowl friction, initial ball offset along the bowl's bottom face and joint-sensor noise
from the spec's ``trial_*`` ranges, from one seeded stream.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import numpy as np

from .model import arm_xml, gains, nominal_inertia  # noqa: F401 (the servo arm's gains: throwing.model)
from .spec import DEFAULT_SPEC, TaskSpec


# ---------------------------------------------------------------------------- feedforward
@functools.lru_cache(maxsize=4)
def inverse_model(spec: TaskSpec = DEFAULT_SPEC):
    """The controller's model: the servo arm alone (no ball), constraints off, Euler,
    discrete-time inverse (``invdiscrete``). Returns (MjModel, MjData)."""
    import mujoco

    from .model import import_mjcf

    arm = import_mjcf().from_xml_string(arm_xml(spec, "servo"))
    arm.option.timestep = spec.mj_timestep
    arm.option.gravity = [0, 0, -spec.gravity]
    arm.option.integrator = "Euler"
    m = mujoco.MjModel.from_xml_string(arm.to_xml_string(), arm.get_assets())
    # Friction is compensated separately (smoothly); limits and contacts never act here.
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_INVDISCRETE)
    return m, mujoco.MjData(m)


def feedforward(q, qd, qdd, spec: TaskSpec = DEFAULT_SPEC) -> np.ndarray:
    """Feed-forward torques of reference samples [N m].

    Args: q, qd, qdd: (N, S, 3) joint angles [rad], velocities [rad/s], accelerations [rad/s^2].
    Returns (N, S, 3): ``mj_inverse`` on :func:`inverse_model` (links, armature, damping,
    gravity) plus f tanh(qd / servo_friction_vel) (Coulomb friction, f = servo_friction).
    One ``mj_inverse`` call per sample (a loop in Python around MuJoCo's C; a few
    microseconds each, see ``throwing robot --json`` ``seconds_feedforward``).
    """
    import mujoco

    m, d = inverse_model(spec)
    q, qd, qdd = (np.asarray(a, dtype=np.float64) for a in (q, qd, qdd))
    flat = [a.reshape(-1, 3) for a in (q, qd, qdd)]
    out = np.empty_like(flat[0])
    for k in range(len(out)):
        d.qpos[:] = flat[0][k]
        d.qvel[:] = flat[1][k]
        d.qacc[:] = flat[2][k]
        mujoco.mj_inverse(m, d)
        out[k] = d.qfrc_inverse
    out += spec.array("servo_friction") * np.tanh(flat[1] / spec.servo_friction_vel)
    return out.reshape(q.shape)


def reference_steps(qref, h):
    """Reference at the steps from q(t_{n-1}) .. q(t_{n1}) (N, 3, m + 2):
    q*, qd* (backward difference), qdd* (second difference), each (N, m, 3)."""
    qm, q0, qp = qref[..., :-2], qref[..., 1:-1], qref[..., 2:]
    acc = (qp - 2.0 * q0 + qm) / h**2
    vel = (q0 - qm) / h
    return tuple(np.ascontiguousarray(a.transpose(0, 2, 1)) for a in (q0, vel, acc))


# ---------------------------------------------------------------------------- variation
@dataclass(frozen=True)
class Variation:
    """Trial-to-trial randomisation of a batch: every row draws its own values from the
    spec's ``trial_*`` ranges: the ball, friction and offset from one stream
    ``numpy.random.default_rng(seed)``, the sensor noise of row i from its own stream
    ``default_rng([seed, i])`` (drawn batch by batch; same seed, same draws).
    ``scale`` multiplies every range (0: no variation, for tests of the spread)."""

    seed: int = 0
    scale: float = 1.0


@dataclass
class Draws:
    """One batch's draws, rows aligned with the motions. Shapes (N,) unless noted."""

    ball_mass: np.ndarray  # [kg]
    ball_radius: np.ndarray  # [m]
    slide_friction: np.ndarray  # [1]
    roll_friction: np.ndarray  # [m]
    offset: np.ndarray  # along the bowl's bottom face [m]
    seed: int
    scale: float
    noise_q_std: float  # [rad]
    noise_qd_std: float  # [rad/s]

    def noise(self, rows, n_steps: int):
        """Sensor noise of `rows` over `n_steps` steps: (n_q [rad], n_qd [rad/s]), each
        (len(rows), n_steps, 3); row i's noise comes from its own stream (batch-independent)."""
        q = np.empty((len(rows), n_steps, 3))
        qd = np.empty_like(q)
        for k, r in enumerate(rows):
            rng = np.random.default_rng([int(self.seed), int(r)])
            q[k] = self.noise_q_std * rng.standard_normal((n_steps, 3))
            qd[k] = self.noise_qd_std * rng.standard_normal((n_steps, 3))
        return q, qd

    def as_dict(self):
        return {"ball_mass": self.ball_mass, "ball_radius": self.ball_radius,
                "slide_friction": self.slide_friction, "roll_friction": self.roll_friction,
                "ball_offset": self.offset}


def draw(variation: Variation, n: int, spec: TaskSpec = DEFAULT_SPEC) -> Draws:
    """The draws of `n` rows (the sensor noise on demand, :meth:`Draws.noise`)."""
    rng = np.random.default_rng(int(variation.seed))
    s = float(variation.scale)
    u = lambda: rng.uniform(-1.0, 1.0, n)  # noqa: E731
    mu, _, roll = spec.contact_friction
    return Draws(
        ball_mass=spec.ball_mass * (1 + s * spec.trial_ball_mass * u()),
        ball_radius=spec.ball_radius * (1 + s * spec.trial_ball_radius * u()),
        slide_friction=mu * (1 + s * spec.trial_friction * u()),
        roll_friction=roll * (1 + s * spec.trial_friction * u()),
        offset=s * spec.trial_ball_offset * u(),
        seed=int(variation.seed), scale=s,
        noise_q_std=s * spec.trial_noise_q, noise_qd_std=s * spec.trial_noise_qd,
    )


def varied_models(M, d: Draws, rows):
    """One MjModel per row of `rows` with that row's ball mass, radius and ball-bowl friction."""
    import mujoco

    m0 = M.model
    ball_geom = mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_GEOM, "ball")
    ball_body = int(m0.geom_bodyid[ball_geom])
    bowl = {g for g in range(m0.ngeom) if m0.geom_bodyid[g] == M.bowl_body}
    pairs = [p for p in range(m0.npair)
             if {int(m0.pair_geom1[p]), int(m0.pair_geom2[p])} & bowl]
    out = []
    data = mujoco.MjData(m0)
    for i in rows:
        m = copy.copy(m0)
        r, mass = d.ball_radius[i], d.ball_mass[i]
        m.geom_size[ball_geom, 0] = r
        m.geom_rbound[ball_geom] = r
        m.body_mass[ball_body] = mass
        m.body_inertia[ball_body] = 0.4 * mass * r * r
        for p in pairs:
            m.pair_friction[p, :2] = d.slide_friction[i]
            m.pair_friction[p, 3:] = d.roll_friction[i]
        mujoco.mj_setConst(m, data)
        out.append(m)
    return out


def ball_start(theta_init, radius, offset, spec: TaskSpec = DEFAULT_SPEC):
    """Initial ball centres (N, 2) [m]: seated on the bowl's bottom face (a radius (N,) [m]
    other than the spec's moves the centre by the difference along n_e), shifted along the
    face by offset (N,) [m]."""
    from . import kinematics

    tip = kinematics.points(theta_init[:, :, None], spec)[:, 2, :, 0]
    psi = theta_init.sum(axis=1) + spec.bowl_normal_offset
    n = np.stack([np.cos(psi), np.sin(psi)], axis=1)
    t = np.stack([-np.sin(psi), np.cos(psi)], axis=1)
    return tip + (radius - spec.ball_radius)[:, None] * n + offset[:, None] * t
