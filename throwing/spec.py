"""The task specification: the single source of truth for geometry, limits and timing.

Every part of the project (simulators, MJCF model, objectives, dataset generator,
`throwing config --json`) reads :data:`DEFAULT_SPEC` or a :class:`TaskSpec` passed in.
No number of the task is typed anywhere else.

Conventions (fixed): planar, x forward (the throwing direction), z up; shoulder at
(0, shoulder_height); theta_0 is measured from +x towards +z, theta_1 and theta_2 are
relative to the previous link; the bowl centre is the tip of link 3; the bowl's opening
normal n_e is the direction of link 3 rotated by ``bowl_normal_offset`` (CCW positive).
The floor is z = 0, which is also the landing plane of the analytic simulator.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

#: Bumped whenever a field is added/removed or a meaning changes; files record it.
SPEC_VERSION = 1
#: Bounds of a TaskSpec's sizes (beyond them the simulators' arrays would not fit in memory).
MAX_DURATION = 60.0
MAX_PRIMITIVES = 1000
MAX_SAMPLES = 100_000
#: Most convex segments of the MuJoCo bowl (a few are plenty; each is a geom).
MAX_BOWL_SEGMENTS = 1000


def _deg(values):
    return tuple(math.radians(v) for v in values)


@dataclass(frozen=True)
class TaskSpec:
    """Geometry, limits and timing of the throwing task (SI units, radians)."""

    link_lengths: tuple[float, float, float] = (0.30, 0.30, 0.18)
    """Length of links 1-3 [m]; the sum (0.78 m) is the paper's reach."""
    shoulder_height: float = 0.9
    """Height of the shoulder joint above the floor / landing plane z = 0 [m]."""
    gravity: float = 9.81
    """Magnitude of gravity, acting along -z [m/s^2]."""
    duration: float = 1.0
    """Length T of every motion [s] (paper: 1.0 s)."""
    n_primitives: int = 10
    """Number J of S-curve primitives per joint (paper: 10)."""
    dt: float = 0.005
    """Sampling interval of the analytic simulator and the objectives [s]."""
    joint_min: tuple[float, float, float] = _deg((-45.0, -45.0, -90.0))
    """Lower joint-angle limits [rad] (paper Table I)."""
    joint_max: tuple[float, float, float] = _deg((105.0, 105.0, 90.0))
    """Upper joint-angle limits [rad] (paper Table I)."""
    velocity_min: tuple[float, float, float] = _deg((-120.0, -180.0, -180.0))
    """Lower joint-velocity limits [rad/s] (paper Table I)."""
    velocity_max: tuple[float, float, float] = _deg((120.0, 180.0, 180.0))
    """Upper joint-velocity limits [rad/s] (paper Table I)."""
    bowl_normal_offset: float = -math.pi / 2
    """Angle from the direction of link 3 to the bowl's opening normal n_e [rad, CCW+]."""
    target_range: tuple[float, float] = (0.8, 1.4)
    """Range of flying distances that count as a valid throw [m] (paper)."""
    weight_range: tuple[float, float] = (-0.6, 0.6)
    """Uniform range of primitive weights for dataset sampling [rad] (paper: [-2, 2))."""
    ball_radius: float = 0.02
    """Radius of the ball [m] (used by the MuJoCo model and renders)."""
    ball_mass: float = 0.02
    """Mass of the ball [kg] (MuJoCo model)."""
    bowl_radius: float = 0.1
    """Radius of curvature of the bowl's inner surface [m] (MuJoCo model and renders): a
    shallow dish; see docs/simulators.md, "MuJoCo backend" for why it is not a deep cup."""
    # ---------------------------------------------- MuJoCo model (models/, throwing.model)
    mj_timestep: float = 0.0025
    """MuJoCo integration step [s]; dt must be a whole multiple of it."""
    bowl_segments: int = 3
    """Convex box segments along the bowl's half-circle cross-section (MuJoCo model)."""
    bowl_wall: float = 0.004
    """Wall thickness of the bowl's segments [m] (MuJoCo model and renders)."""
    bowl_arc: float = 0.3
    """Half-angle of the bowl's circular arc [rad] (pi/2 would be a half circle)."""
    ball_spin: bool = True
    """Whether the MuJoCo ball may spin (a hinge about -y); rolling friction then holds it."""
    link_radius: float = 0.015
    """Radius of the links' capsules [m] (MuJoCo model, renders and the clutter terms: the arm may
    not touch a situation's boxes, :mod:`throwing.geometry`)."""
    basket_wall: float = 0.01
    """Thickness of a situation's basket walls [m] (objective, MuJoCo geoms, renders)."""
    contact_solref: tuple[float, float] = (0.005, 1.0)
    """MuJoCo solref of the ball's contacts: (time constant [s], damping ratio)."""
    contact_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    """MuJoCo solimp of the ball's contacts: (d0, dwidth, width [m])."""
    contact_friction: tuple[float, float, float] = (20.0, 0.1, 0.5)
    """Ball contacts' friction: (sliding [1], torsional [m], rolling [m]); condim 1 / 3 / 6
    when all are 0 / only sliding is non-zero / otherwise."""

    # ------------------------------------- servo robot (`--robot servo`, throwing.servo)
    # A physical stand-in for the paper's ToroboArm; each value's reason is in
    # docs/robot.md, "Model and controller". The `ideal` robot (throwing.model) ignores them.
    servo_link_mass: tuple[float, float, float] = (2.5, 1.5, 0.6)
    """Mass of links 1-3 [kg]; link 1 and 2 carry the next joint's drive, link 3 the bowl."""
    servo_link_com: tuple[float, float, float] = (0.5, 0.5, 0.6)
    """Centre of mass of each link along it, as a fraction of its length [1]; the link's
    inertia about its centre of mass is the slender rod's m L^2 / 12."""
    servo_armature: tuple[float, float, float] = (0.15, 0.10, 0.03)
    """Reflected rotor inertia of each joint's drive (rotor inertia x gear ratio^2) [kg m^2]."""
    servo_damping: tuple[float, float, float] = (1.0, 0.8, 0.3)
    """Viscous joint damping [N m s / rad]."""
    servo_friction: tuple[float, float, float] = (2.0, 1.5, 0.5)
    """Coulomb joint friction (MuJoCo frictionloss) [N m]."""
    servo_torque_limit: tuple[float, float, float] = (60.0, 30.0, 8.0)
    """Peak torque of each joint's drive; the actuator force is clipped to +-limit [N m]."""
    servo_bandwidth: float = 40.0
    """PD feedback bandwidth w [rad/s]: KP = I w^2, KV = 2 I w with I the joint's nominal
    inertia (armature + the distal links, arm stretched), critically damped."""
    servo_friction_vel: float = 0.05
    """Velocity scale of the feed-forward's friction compensation f tanh(qd* / v) [rad/s]."""
    # Trial-to-trial variation (`--trials K`): half-widths of uniform ranges, std of noise.
    trial_ball_mass: float = 0.10
    """Relative half-width of the ball's mass range [1] (0.1: mass x U[0.9, 1.1])."""
    trial_ball_radius: float = 0.05
    """Relative half-width of the ball's radius range [1]."""
    trial_friction: float = 0.30
    """Relative half-width of the ball-bowl friction range (sliding and rolling) [1]."""
    trial_ball_offset: float = 0.003
    """Half-width of the ball's initial offset along the bowl's surface [m]."""
    trial_noise_q: float = 1e-4
    """Std of the joint-angle sensor noise in the feedback [rad]."""
    trial_noise_qd: float = 0.02
    """Std of the joint-velocity sensor noise in the feedback [rad/s]."""

    # ------------------------------------------------------------------ derived
    @property
    def n_joints(self) -> int:
        return len(self.link_lengths)

    @property
    def n_samples(self) -> int:
        """Number of sample times t_k = k dt, k = 0 .. T/dt (inclusive)."""
        return int(round(self.duration / self.dt)) + 1

    @property
    def times(self) -> np.ndarray:
        """Sample times t_k, shape (n_samples,) [s]."""
        return np.arange(self.n_samples) * self.dt

    @property
    def reach(self) -> float:
        return float(sum(self.link_lengths))

    @property
    def motion_dim(self) -> int:
        """Length of a flattened motion (theta_init, weights): 3 + 3 J = 33."""
        return self.n_joints * (1 + self.n_primitives)

    def array(self, name: str) -> np.ndarray:
        """A tuple field as a float64 array."""
        return np.asarray(getattr(self, name), dtype=np.float64)

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}
        d["spec_version"] = SPEC_VERSION
        return d

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(), **kw)

    @classmethod
    def from_dict(cls, d: dict) -> "TaskSpec":
        d = dict(d)
        version = d.pop("spec_version", None)
        if version != SPEC_VERSION:
            raise ValueError(f"spec version {version} does not match this code's version {SPEC_VERSION}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown spec fields: {sorted(unknown)}")
        d = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**d)

    def fingerprint(self) -> str:
        """Short hash of the task fields (:data:`TASK_FIELDS`); stored in every file the
        project writes. MuJoCo model details (contact parameters, bowl shape) are left out,
        so tuning the model does not invalidate datasets and generators."""
        d = self.to_dict()
        task = {k: d[k] for k in TASK_FIELDS}
        task["spec_version"] = SPEC_VERSION
        return hashlib.sha256(json.dumps(task, sort_keys=True).encode()).hexdigest()[:16]

    def replace(self, **changes) -> "TaskSpec":
        return dataclasses.replace(self, **changes)

    def __post_init__(self):
        from .errors import UserError, check_target_range

        def numbers(name, n):
            """The tuple field `name`: n finite numbers (a list is taken as its tuple)."""
            v = getattr(self, name)
            if hasattr(v, "tolist") and getattr(v, "ndim", None) == 1:  # a numpy array: its numbers
                v = v.tolist()
            if not isinstance(v, (tuple, list)) or len(v) != n or any(_real(x) is None for x in v):
                raise UserError(f"TaskSpec.{name} must be {n} finite numbers, got {_shown(v)}")
            object.__setattr__(self, name, tuple(float(x) if not isinstance(x, int) else x for x in v))

        def positive(name, hi):
            v = getattr(self, name)
            x = _real(v)
            if x is None or not 0 < x <= hi:
                raise UserError(f"TaskSpec.{name} must be in (0, {hi:g}], got {_shown(v)}")
            object.__setattr__(self, name, x)  # a plain float (a numpy scalar would not write as JSON)

        def within(name, lo, hi):
            v = getattr(self, name)
            x = _real(v)
            if x is None or not lo <= x <= hi:
                raise UserError(f"TaskSpec.{name} must be in [{lo:g}, {hi:g}], got {_shown(v)}")
            object.__setattr__(self, name, x)

        def count(name, hi):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
                raise UserError(f"TaskSpec.{name} must be an integer in [1, {hi}], got {_shown(v)}")

        for name, n in TUPLE_FIELDS.items():
            numbers(name, n)
        if not all(0 < x <= 10.0 for x in self.link_lengths):
            raise UserError(f"TaskSpec.link_lengths must be in (0, 10] m each, got {_shown(self.link_lengths)}")
        for name, hi in (("shoulder_height", 20.0), ("gravity", 1e3), ("duration", MAX_DURATION),
                         ("dt", 1.0), ("ball_radius", 1.0), ("ball_mass", 1e3), ("bowl_radius", 1.0),
                         ("mj_timestep", 1.0), ("link_radius", 1.0), ("basket_wall", 1.0), ("bowl_wall", 1.0),
                         ("bowl_arc", math.pi / 2), ("servo_bandwidth", 1e4), ("servo_friction_vel", 100.0)):
            positive(name, hi)
        for name, hi in (("trial_ball_mass", 0.99), ("trial_ball_radius", 0.99), ("trial_friction", 0.99),
                         ("trial_ball_offset", 1.0), ("trial_noise_q", 1.0), ("trial_noise_qd", 100.0)):
            within(name, 0.0, hi)  # a trial's variation: 0 is none; a relative half-width below 1 keeps it positive
        within("bowl_normal_offset", -2 * math.pi, 2 * math.pi)
        if not isinstance(self.ball_spin, bool):
            raise UserError(f"TaskSpec.ball_spin must be true or false, got {_shown(self.ball_spin)}")
        count("n_primitives", MAX_PRIMITIVES)
        count("bowl_segments", MAX_BOWL_SEGMENTS)
        if self.duration < self.dt:  # no sample step at all: both simulators would answer NaN
            raise UserError(f"TaskSpec.duration must be at least one dt ({self.dt:g} s), got {self.duration:g}")
        for name in ("ball_radius", "bowl_radius", "link_radius"):
            if getattr(self, name) < MIN_SIZE:  # MuJoCo refuses bodies that small (mass and inertia)
                raise UserError(f"TaskSpec.{name} must be at least {MIN_SIZE:g} m, got {getattr(self, name):g}")
        shortest = max(MIN_LINK_LENGTH, 4 * self.link_radius)  # shorter: MuJoCo's inertia rules refuse the model
        if min(self.link_lengths) < shortest:
            raise UserError(f"TaskSpec.link_lengths must be at least {shortest:g} m each ({MIN_LINK_LENGTH:g} m, and 4 "
                            f"link radii), got {_shown(self.link_lengths)}")
        if not MIN_SUBSTEPS <= self.dt / self.mj_timestep <= MAX_SUBSTEPS + 1e-9:
            raise UserError(f"TaskSpec.mj_timestep must give 1-{MAX_SUBSTEPS} MuJoCo steps per dt "
                            f"({self.dt:g} s), got {self.mj_timestep:g}")
        if self.ball_radius >= self.bowl_radius:
            raise UserError(f"TaskSpec.ball_radius ({self.ball_radius:g} m) must be smaller than bowl_radius "
                            f"({self.bowl_radius:g} m): the ball sits in the bowl")
        for name, lo, lo_open, hi in SERVO_BOUNDS:
            if not all((lo < x if lo_open else lo <= x) and x <= hi for x in getattr(self, name)):
                raise UserError(f"TaskSpec.{name} must be {'>' if lo_open else '>='} {lo:g} and <= {hi:g} for every "
                                f"joint, got {_shown(getattr(self, name))}")
        if self.duration / self.dt > MAX_SAMPLES:
            raise UserError(f"TaskSpec: duration / dt = {self.duration / self.dt:.3g} samples, more than {MAX_SAMPLES:,}")
        for lo_name, hi_name in (("joint_min", "joint_max"), ("velocity_min", "velocity_max")):
            if not all(a < b for a, b in zip(getattr(self, lo_name), getattr(self, hi_name))):
                raise UserError(f"TaskSpec.{lo_name} must lie below {hi_name} for every joint, got "
                                f"{_shown(getattr(self, lo_name))} and {_shown(getattr(self, hi_name))}")
        if not self.weight_range[0] < self.weight_range[1]:
            raise UserError(f"TaskSpec.weight_range must be two finite increasing numbers, got "
                            f"{_shown(self.weight_range)}")
        check_target_range(self.target_range, "TaskSpec.target_range")
        if self.shoulder_height <= self.reach:
            # The analytic landing solve assumes the tip never goes below the floor.
            raise UserError("TaskSpec.shoulder_height must exceed the arm's reach")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-9:
            raise UserError("TaskSpec.duration must be a whole number of dt")
        sub = self.dt / self.mj_timestep
        if abs(sub - round(sub)) > 1e-9:
            raise UserError("TaskSpec.dt must be a whole number of mj_timestep")


def _real(x):
    """x as a finite float, or None (not a real number, a bool, NaN, infinite or beyond the floats);
    numpy's real scalars count."""
    import numbers

    if isinstance(x, bool) or not isinstance(x, numbers.Real) or type(x).__name__ == "bool_":
        return None
    try:
        x = float(x)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _shown(v) -> str:
    """A value as an error message quotes it: its repr, at most 80 characters."""
    try:
        text = repr(v)
    except ValueError:  # an integer of more than 4,300 digits
        text = "an integer too long to print"
    return text if len(text) <= 80 else text[:77] + "..."


#: Smallest ball, bowl and link radius [m].
MIN_SIZE = 1e-3
#: Shortest link [m] (and at least 4 link radii): MuJoCo's inertia rules refuse shorter ones (0.05 m did).
MIN_LINK_LENGTH = 0.06
#: MuJoCo steps per sample dt: at least one, at most what one of the backend's chunks holds.
MIN_SUBSTEPS, MAX_SUBSTEPS = 1, 50
#: The servo robot's per-joint numbers: (field, lower bound, whether it is open, upper bound).
SERVO_BOUNDS = (("servo_link_mass", 0.0, True, 1e3), ("servo_link_com", 0.0, True, 1.0),
                ("servo_armature", 0.0, False, 1e3), ("servo_damping", 0.0, False, 1e4),
                ("servo_friction", 0.0, False, 1e4), ("servo_torque_limit", 0.0, True, 1e5))

#: The tuple fields of a TaskSpec and their lengths (each entry a finite number; a list is taken as its tuple).
TUPLE_FIELDS = {"link_lengths": 3, "joint_min": 3, "joint_max": 3, "velocity_min": 3, "velocity_max": 3,
                "target_range": 2, "weight_range": 2, "contact_solref": 2, "contact_solimp": 3, "contact_friction": 3,
                "servo_link_mass": 3, "servo_link_com": 3, "servo_armature": 3, "servo_damping": 3,
                "servo_friction": 3, "servo_torque_limit": 3}

#: The fields that define the task (the analytic simulator, datasets, objectives).
TASK_FIELDS = ("link_lengths", "shoulder_height", "gravity", "duration", "n_primitives", "dt",
               "joint_min", "joint_max", "velocity_min", "velocity_max", "bowl_normal_offset",
               "target_range", "weight_range")

DEFAULT_SPEC = TaskSpec()
"""The project's task specification; see docs/task.md for how it was chosen."""

PAPER_WEIGHT_RANGE = (-2.0, 2.0)
"""The paper's weight range [-2, 2), selectable as a dataset recipe."""
