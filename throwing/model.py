"""The MJCF model of the arm, bowl and ball, generated from the task specification.

``models/arm.xml`` (the robot) and ``models/scene.xml`` (floor, lights, camera, ball;
it includes the robot) are written by this module from a :class:`TaskSpec`, so no number
of the task is typed twice: ``throwing model`` (:mod:`app.commands.model`) rewrites them, and
``throwing model --check`` (and the tests) verify that the files on disk match :data:`DEFAULT_SPEC`.

The files are built as trees with ``dm_control.mjcf`` (:func:`arm_mjcf`, :func:`scene_mjcf`: the two
robots differ by the values put on the tree) and written out by :func:`_mjcf_text`. Why dm_control and
not MuJoCo's ``MjSpec``: ``MjSpec.to_xml`` (MuJoCo 4.2) writes numbers with 6 significant digits and
turns ``fromto`` into pos / quat, so its files would compile to another model; dm_control writes 17
digits, which read back as the same doubles (the files show each in its shortest such form), and the
compiled models are those of the text this module printed before, field by field
(tests/test_model_build.py, against its copies in tests/models_as_text/). The cost, measured on a
loaded 2-core machine: dm_control's import, 0.1-0.2 s after MuJoCo's, and ~0.07 s a file. This module
imports neither when it is imported (``throwing config`` and every ``--help`` import no MuJoCo),
:func:`_generated` makes each text once per process, and :func:`build` checks the files only where no
base scene of theirs is cached (:func:`_inputs`): a cold process with a cache imports no dm_control.

At run time :func:`build` makes the scene: ``dm_control.mjcf`` loads the scene (without its
``<include>``), attaches the robot from ``arm.xml`` (names gain the prefix ``arm/``) and adds the
backend's contact sensors -- the *base scene*, composed once per inputs and kept in memory and in
the cache folder (:func:`base_scene`) -- and MuJoCo's ``MjSpec`` adds to it, when given, a
situation's geoms (see :func:`build` for why and how it stays the same model): its flat limits
(walls, floor limit) as translucent visual slabs (they bind the arm only, never the ball's
flight), and its clutter -- boxes, basket walls, ceiling -- as world-fixed *collision* boxes
(:func:`_add_solids`): the ball collides with them as with the floor, and contact sensors
report, per step, whether the ball or the arm touches one (the arm's contacts are detected
only, they do not push it: see :data:`ARM_SOLID_GAP`).

Model (x-z plane, y is the hinge axis, see docs/simulators.md, "MuJoCo backend"):
- three hinges with axis (0, -1, 0), so a positive angle turns +x towards +z, as the spec's
  angle convention; ranges from ``joint_min`` / ``joint_max``;
- the bowl at the tip of link 3: ``bowl_segments`` boxes along a half circle whose centre
  is the tip, opening along n_e; its inner radius is ``bowl_radius``. The seated ball's
  centre is the tip (the analytic mass point);
- the ball: a sphere on planar joints (slide x, slide z, hinge about -y), qpos = (x, z, spin);
- each joint has a large armature ``ARMATURE`` and a ``general`` actuator implementing
  feedforward + PD: force = KP ctrl - KP q - KV qd, where the backend sets
  ctrl = q* + (ARMATURE a_ff + KV qd*) / KP. The arm is then a (nearly) kinematic driver:
  the 20 g ball changes its acceleration by ~1e-6 of the commanded one.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import math
import os
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from .backends import ROBOTS
from .errors import UserError
from .geometry import (arm_can_reach, basket_walls, bowl_euler, bowl_extent, bowl_half_width,  # noqa: F401
                       bowl_segments, ceiling_box, solid_boxes)
from .situation import Situation
from .spec import DEFAULT_SPEC, TaskSpec

# Off-screen rendering needs MUJOCO_GL before mujoco is first imported; OSMesa is the
# project's default (EGL: set MUJOCO_GL=egl). Simulation does not depend on it.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "osmesa"

#: The model files of a source checkout (the repository's top-level ``models/``).
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
ARM_FILE = "arm.xml"
SERVO_ARM_FILE = "arm_servo.xml"
SCENE_FILE = "scene.xml"
# The robot variants (``--robot``, :data:`throwing.backends.ROBOTS`): ``ideal`` replays the reference
# kinematically (huge armature and gains, this module's constants); ``servo`` is a physical arm with
# computed-torque control and torque limits (the spec's ``servo_*`` fields, throwing.servo).
#: Each robot's arm file.
ROBOT_FILES = {"ideal": ARM_FILE, "servo": SERVO_ARM_FILE}
PREFIX = "arm/"


def model_dir_for(spec: TaskSpec = DEFAULT_SPEC):
    """Where :func:`build` reads the MJCF of `spec` from: :data:`MODELS_DIR` for the default spec
    in a source checkout (the files there are checked against the spec), None -- generate it in
    memory from the spec -- for any other spec and for an installed package, which has no
    ``models/`` (the files are generated from the spec, so both give the same compiled model;
    tests/test_mujoco.py compares them array by array)."""
    if spec == DEFAULT_SPEC and (MODELS_DIR / ARM_FILE).exists() and (MODELS_DIR / SCENE_FILE).exists():
        return MODELS_DIR
    return None


#: Joint armature [kg m^2]: makes the arm insensitive to the ball's contact forces.
ARMATURE = 100.0
#: Feedback bandwidth of the joint PD [rad/s] (critically damped): KP = A w^2, KV = 2 A w.
PD_OMEGA = 60.0
KP = ARMATURE * PD_OMEGA**2
KV = 2.0 * ARMATURE * PD_OMEGA
#: Post-solve iterations of MuJoCo's no-slip solver (0: off). Not needed: with rolling
#: friction the held ball creeps < 0.2 mm over a throw (measured).
NOSLIP_ITERATIONS = 0
#: Mass of each link [kg] (irrelevant to the motion, which the actuators prescribe).
LINK_MASS = 0.2
#: Collision bits: the ball (1) collides with the arm (2) and the floor (1); the arm
#: collides with nothing else (no self-collision, and it never reaches the floor).
BALL_BITS, ARM_BITS = (1, 3), (2, 0)
#: Half-width across the plane (y) of a situation's solids in the scene [m] (the ball and the arm
#: move in y = 0; the bowl is a few cm wide).
SOLID_HALF_DEPTH = 0.1
#: Gap [m] of the contact pairs between the arm's collision geoms and the solids, whose margin is
#: minus it: MuJoCo detects a pair's contacts within margin + gap (here: touching, distance < 0)
#: and makes them active only within margin (a 10 m penetration: never). Every arm-solid contact is
#: thus *inactive*: detected and counted by the contact sensors, ignored by the solver, so no solid
#: pushes the arm -- the backend counts the steps it touches one (``arm_obstacle_contacts``) and the
#: motion stays the commanded one.
ARM_SOLID_GAP = 10.0
#: Materials of the situation's solids: boxes (wood), basket walls (green), ceiling (translucent).
SOLID_RGBA = {"obstacle": "0.62 0.45 0.28 1", "basket": "0.15 0.55 0.3 1", "ceiling": "0.45 0.5 0.6 0.35"}


def _f(x: float) -> str:
    """A number for MJCF: shortest repr that round-trips (exactly the spec's value)."""
    x = float(x)
    if x == 0:
        return "0"
    return repr(x)


def contact_condim(spec: TaskSpec = DEFAULT_SPEC) -> int:
    """MuJoCo condim of the ball's contacts: 1 frictionless, 3 sliding, 6 with rolling."""
    mu, tor, roll = spec.contact_friction
    return 1 if mu == 0 else (3 if tor == 0 and roll == 0 else 6)


def check_robot(robot: str) -> str:
    """`robot` if it is one of :data:`ROBOTS`, else UserError."""
    if robot not in ROBOTS:
        raise UserError(f"unknown robot '{robot}' (choose from {', '.join(ROBOTS)})")
    return robot


# ---------------------------------------------------------------------------- servo gains
# The servo arm's PD gains are part of its MJCF (throwing.servo drives them).
def nominal_inertia(spec: TaskSpec = DEFAULT_SPEC) -> np.ndarray:
    """Inertia about each joint of the arm stretched out, plus its armature [kg m^2], (3,).

    Joint i carries links i..3; link j (mass m_j, length L_j, centre of mass at c_j L_j)
    adds m_j L_j^2 / 12 + m_j d_ij^2, d_ij the distance from joint i to link j's centre.
    """
    L = spec.array("link_lengths")
    m = spec.array("servo_link_mass")
    c = spec.array("servo_link_com")
    start = np.concatenate([[0.0], np.cumsum(L)[:-1]])  # joint positions along the arm
    com = start + c * L
    out = spec.array("servo_armature").copy()
    for i in range(3):
        for j in range(i, 3):
            out[i] += m[j] * L[j] ** 2 / 12 + m[j] * (com[j] - start[i]) ** 2
    return out


def gains(spec: TaskSpec = DEFAULT_SPEC):
    """PD gains (KP [N m / rad], KV [N m s / rad]), each (3,): critically damped at the
    spec's ``servo_bandwidth`` on the nominal inertia."""
    inertia = nominal_inertia(spec)
    w = spec.servo_bandwidth
    return inertia * w**2, 2.0 * inertia * w


#: The robot's materials: (name, rgba).
ARM_MATERIALS = (("link", "0.4 0.5 0.65 1"), ("joint", "0.25 0.25 0.3 1"), ("bowl", "0.2 0.45 0.8 1"))
#: The two lines above the MJCF of every generated file.
_HEADER = ("<!-- Generated by throwing.model from the task specification (fingerprint {fingerprint}). -->\n"
           "<!-- Do not edit: change throwing/spec.py and run `throwing model`. -->\n")


def arm_mjcf(spec: TaskSpec = DEFAULT_SPEC, robot: str = "ideal"):
    """The robot for `spec` as a ``dm_control.mjcf`` tree (Menagerie style): defaults, materials,
    the chain base > link1 > link2 > link3 > bowl, one actuator per joint.

    robot: 'ideal' (armature ARMATURE, gains KP / KV, link mass LINK_MASS) or 'servo'
    (masses, armature, damping, friction, gains and torque limits from the spec's
    ``servo_*`` fields and :func:`gains`; driven by :mod:`throwing.servo`).
    """
    check_robot(robot)
    root = import_mjcf().RootElement(model="throwing_arm")
    root.compiler.angle, root.compiler.autolimits = "radian", True
    arm = _arm_defaults(root, robot)
    for name, rgba in ARM_MATERIALS:
        root.asset.add("material", name=name, rgba=rgba)
    _arm_chain(root, arm, spec, robot)
    _arm_actuators(root, arm, spec, robot)
    return root


def _arm_defaults(root, robot: str):
    """The default class ``arm`` (joints and actuators; with the ideal robot their armature and
    gains) and its geom classes ``visual``, ``collision`` and ``bowl`` (the bowl is drawn with its
    collision shape, which is what the ball feels). Returns ``arm``."""
    arm = root.default.add("default", dclass="arm")
    arm.joint.axis = "0 -1 0"
    arm.general.gaintype, arm.general.biastype = "fixed", "affine"
    if robot == "servo":  # per-joint values on the joints and actuators themselves
        arm.general.forcelimited = True
    else:
        arm.joint.armature, arm.joint.damping = ARMATURE, 0
        arm.general.gainprm, arm.general.biasprm = [KP], [0, -KP, -KV]
    visual = arm.add("default", dclass="visual")
    visual.geom.set_attributes(type="capsule", contype=0, conaffinity=0, group=2, density=0, material="link")
    collision = arm.add("default", dclass="collision")
    collision.geom.set_attributes(type="capsule", contype=ARM_BITS[0], conaffinity=ARM_BITS[1], group=3,
                                  density=0)
    collision.add("default", dclass="bowl").geom.set_attributes(type="box", group=2, material="bowl")
    return arm


def _arm_chain(root, arm, spec: TaskSpec, robot: str):
    """The bodies: ``base`` (the pedestal up to the shoulder), ``link1``-``link3`` (a joint, the
    inertia, a joint cylinder, a visual and a collision capsule each) and the ``bowl`` at the tip."""
    L, rl = spec.link_lengths, spec.link_radius
    body = root.worldbody.add("body", name="base", childclass=arm)
    body.add("geom", name="pedestal", dclass="visual", fromto=[0, 0, 0, 0, 0, spec.shoulder_height],
             size=[2 * rl], material="joint")
    body_pos = ([0, 0, spec.shoulder_height], [L[0], 0, 0], [L[1], 0, 0])
    for i in range(3):
        n = i + 1
        body = body.add("body", name=f"link{n}", pos=body_pos[i])
        body.add("joint", name=f"joint{n}", range=[spec.joint_min[i], spec.joint_max[i]],
                 **_joint_extras(spec, robot, i))
        mass, com = _link_mass(spec, robot, i)
        body.add("inertial", pos=[com, 0, 0], mass=mass,
                 diaginertia=[1e-4, mass * L[i] ** 2 / 12, mass * L[i] ** 2 / 12])
        body.add("geom", name=f"joint{n}", dclass="visual", type="cylinder", fromto=[0, -2 * rl, 0, 0, 2 * rl, 0],
                 size=[1.6 * rl], material="joint")
        end = [L[i], 0, 0] if i < 2 else _link3_end(spec)
        body.add("geom", name=f"link{n}", dclass="visual", fromto=[0, 0, 0, *end], size=[rl])
        body.add("geom", name=f"link{n}_collision", dclass="collision", fromto=[0, 0, 0, *end], size=[rl])
    bowl = body.add("body", name="bowl", pos=[L[2], 0, 0], euler=[0, bowl_euler(spec), 0])
    bowl.add("site", name="bowl_centre", size=[spec.ball_radius / 4], group=4)
    for k, (pos, eul, half) in enumerate(bowl_segments(spec)):
        bowl.add("geom", name=f"bowl{k}", dclass="bowl", pos=pos, euler=[0, eul, 0], size=half)


def _joint_extras(spec: TaskSpec, robot: str, i: int) -> dict:
    """Joint `i`'s own armature, damping and friction (the servo robot's; the ideal one's are its class's)."""
    if robot != "servo":
        return {}
    return dict(armature=spec.servo_armature[i], damping=spec.servo_damping[i], frictionloss=spec.servo_friction[i])


def _link_mass(spec: TaskSpec, robot: str, i: int):
    """(mass [kg], centre of mass along the link [m]) of link `i`."""
    L = spec.link_lengths[i]
    if robot == "servo":
        return spec.servo_link_mass[i], spec.servo_link_com[i] * L
    return LINK_MASS, L / 2


def _link3_end(spec: TaskSpec) -> list:
    """Where link 3's capsule ends, in its body's frame: 2 mm short of the seated ball, under the bowl.

    Link 3 is drawn from its joint to the underside of the bowl: the kinematic tip (the seated ball's
    centre) lies on the joint-tip line, so a straight link would stand in the ball's way on the bowl's
    surface (it would cut into it). Bowl underside = tip - (ball + wall + link) n_e.
    """
    o = spec.bowl_normal_offset
    d3 = spec.ball_radius + spec.bowl_wall + spec.link_radius
    return [spec.link_lengths[2] - d3 * math.cos(o), 0.0, -d3 * math.sin(o)]


def _arm_actuators(root, arm, spec: TaskSpec, robot: str):
    """One ``general`` actuator per joint, class ``arm``; the servo robot's with its own gains
    (:func:`gains`) and torque limits."""
    if robot == "servo":
        kp, kv = gains(spec)
    for i in range(3):
        extra = {}
        if robot == "servo":
            lim = spec.servo_torque_limit[i]
            extra = dict(gainprm=[kp[i]], biasprm=[0, -kp[i], -kv[i]], forcerange=[-lim, lim])
        root.actuator.add("general", name=f"joint{i + 1}", dclass=arm, joint=f"joint{i + 1}", **extra)


def arm_xml(spec: TaskSpec = DEFAULT_SPEC, robot: str = "ideal") -> str:
    """The robot's MJCF text for `spec`: :func:`arm_mjcf` written out (:func:`_mjcf_text`)."""
    return _mjcf_text(arm_mjcf(spec, robot), spec)


def _mjcf_text(root, spec: TaskSpec, include: str | None = None) -> str:
    """The file text of the dm_control tree `root`: the two header lines, then its MJCF with each real
    number as Python writes it (:func:`_write_floats`) and an ``<include file=...>`` first where
    `include` is given (dm_control resolves includes; it does not write them)."""
    from dm_control.mjcf import schema
    from lxml import etree

    el = _plain(root.to_xml())  # dm_control writes each number with 17 digits, which reads back exactly
    _write_floats(el, schema.MUJOCO)
    if include is not None:
        el.insert(0, etree.Element("include", file=include))
    etree.indent(el, space="  ")
    return _HEADER.format(fingerprint=spec.fingerprint()) + etree.tostring(el, encoding="unicode") + "\n"


def _plain(el):
    """dm_control's MJCF element `el` as a plain file writes it, the same model: without the wrapper
    ``<default class="/">`` of dm_control's root default class (it sets nothing; its classes move up
    to the top ``<default>``), the ``class="/"`` it gives every element, and the names it gives unnamed
    ones (``//unnamed_light_0``: they would name the compiled model's light). Returns `el`."""
    top = el.find("default")
    inner = None if top is None else top.find("default[@class='/']")
    if inner is not None:
        at = list(top).index(inner)
        top.remove(inner)
        top[at:at] = list(inner)
    for e in el.iter():
        if e.get("class") == "/":
            del e.attrib["class"]
        if e.get("name", "").startswith("//unnamed_"):
            del e.attrib["name"]
    return el


def _write_floats(el, schema_el):
    """Rewrite each real-valued attribute of the MJCF element `el` and its children (`schema_el`: its
    dm_control schema) from dm_control's 17 digits (``0.90000000000000002``) to Python's shortest form of
    the same double (:func:`_f`: ``0.9``, ``100.0``, a zero as ``0``)."""
    from dm_control.mjcf import attribute

    for name, value in el.attrib.items():
        a = schema_el.attributes.get(name)
        if a is not None and (a.type is attribute.Float or (
                a.type is attribute.Array and np.issubdtype(a.other_kwargs.get("dtype", str), np.floating))):
            el.set(name, " ".join(_f(float(x)) for x in value.split()))
    for child in el:
        if child.tag in schema_el.children:
            _write_floats(child, schema_el.children[child.tag])


def scene_mjcf(spec: TaskSpec = DEFAULT_SPEC):
    """The scene for `spec` without its robot as a ``dm_control.mjcf`` tree: compiler, physics options,
    the default class ``scene`` of the ball's contacts, the skybox and floor, light, camera, ball."""
    root = import_mjcf().RootElement(model="throwing_scene")
    root.compiler.angle, root.compiler.autolimits = "radian", True
    root.option.set_attributes(timestep=spec.mj_timestep, gravity=[0, 0, -spec.gravity], integrator="Euler",
                               cone="elliptic")
    if NOSLIP_ITERATIONS:
        root.option.noslip_iterations = NOSLIP_ITERATIONS
    root.statistic.set_attributes(center=[SCENE_AIM_X, 0, spec.shoulder_height / 2], extent=1.5)
    root.visual.headlight.set_attributes(diffuse=[0.6] * 3, ambient=[0.3] * 3, specular=[0] * 3)
    getattr(root.visual, "global").set_attributes(offwidth=1280, offheight=720)
    mu_tor_roll = spec.contact_friction
    root.default.add("default", dclass="scene").geom.set_attributes(
        contype=BALL_BITS[0], conaffinity=1, condim=contact_condim(spec), friction=mu_tor_roll,
        solref=spec.contact_solref, solimp=spec.contact_solimp)
    _scene_assets(root)
    _scene_world(root, spec)
    return root


#: Where the camera and the light aim along x [m]: between the shoulder and the far end of the targets.
SCENE_AIM_X = 0.6


def _scene_assets(root):
    """The skybox's and the floor's textures, the floor's and the ball's materials."""
    root.asset.add("texture", type="skybox", builtin="gradient", rgb1="0.9 0.93 0.97", rgb2="1 1 1",
                   width=512, height=512)
    root.asset.add("texture", type="2d", name="groundplane", builtin="checker", mark="edge",
                   rgb1="0.85 0.87 0.9", rgb2="0.78 0.8 0.84", markrgb="0.6 0.6 0.6", width=300, height=300)
    root.asset.add("material", name="groundplane", texture="groundplane", texuniform=True, texrepeat=[10, 10])
    root.asset.add("material", name="ball", rgba="0.9 0.3 0.1 1")


def _scene_world(root, spec: TaskSpec):
    """The light, the floor, the camera ``side`` and the ball on its planar joints (x, z and, with
    ``ball_spin``, the spin about -y)."""
    cx = SCENE_AIM_X
    world = root.worldbody
    world.add("light", pos=[cx, -2, 3], dir="0 0.55 -0.83", directional=True, castshadow=False)
    world.add("geom", name="floor", dclass="scene", type="plane", size=[0, 0, 0.05], material="groundplane")
    world.add("camera", name="side", pos=[cx - 0.05, -2.9, (spec.shoulder_height + spec.reach) / 2 + 0.15],
              xyaxes="1 0 0 0 0 1", fovy=42)
    ball = world.add("body", name="ball")
    ball.add("joint", name="ball_x", type="slide", axis="1 0 0")
    ball.add("joint", name="ball_z", type="slide", axis="0 0 1")
    if spec.ball_spin:
        ball.add("joint", name="ball_spin", type="hinge", axis="0 -1 0")
    ball.add("geom", name="ball", dclass="scene", type="sphere", size=[spec.ball_radius], mass=spec.ball_mass,
             conaffinity=BALL_BITS[1], material="ball")


def scene_xml(spec: TaskSpec = DEFAULT_SPEC) -> str:
    """The scene's MJCF text for `spec`: :func:`scene_mjcf` written out, including arm.xml."""
    return _mjcf_text(scene_mjcf(spec), spec, include=ARM_FILE)


@functools.lru_cache(maxsize=16)
def _generated(spec: TaskSpec, name: str) -> str:
    """The text of the model file `name` (:data:`ARM_FILE`, ...) for `spec`, generated once per process
    (dm_control takes ~0.1 s a file)."""
    if name == SCENE_FILE:
        return scene_xml(spec)
    return arm_xml(spec, "servo" if name == SERVO_ARM_FILE else "ideal")


def _model_texts(spec: TaskSpec):
    return tuple((name, _generated(spec, name)) for name in (ARM_FILE, SERVO_ARM_FILE, SCENE_FILE))


def write_model_files(spec: TaskSpec = DEFAULT_SPEC, model_dir=MODELS_DIR):
    """(Re)write arm.xml, arm_servo.xml and scene.xml in `model_dir` from `spec`."""
    from . import fileio

    texts = _model_texts(spec)
    model_dir = fileio.check_output_dir(model_dir, what="--dir", names=[name for name, _ in texts])
    model_dir.mkdir(parents=True, exist_ok=True)
    with fileio.outputs_together():  # the three files are one model: all of them or none
        for name, text in texts:
            fileio.save_text(model_dir / name, text)


def check_model_files(spec: TaskSpec = DEFAULT_SPEC, model_dir=MODELS_DIR) -> list[str]:
    """Names of the model files in `model_dir` that differ from what `spec` generates (one that is
    absent differs; one that is not a regular file, a FIFO or a folder, is a UserError)."""
    import os

    from .fileio import read_regular

    bad = []
    for name, text in _model_texts(spec):
        path = Path(model_dir) / name
        if not os.path.lexists(path) or read_regular(path, "model file", 64 * 1024 * 1024) != text.encode():
            bad.append(str(path))
    return bad


# ---------------------------------------------------------------------------- building
@dataclass
class Model:
    """A compiled scene and the indices the backend and renderer need."""

    model: object  # mujoco.MjModel
    spec: TaskSpec
    arm_qpos: np.ndarray = field(default=None)  # (3,) qpos addresses of the joints
    arm_dof: np.ndarray = field(default=None)  # (3,) dof addresses
    ball_qpos: np.ndarray = field(default=None)  # (2,) x, z
    ball_dof: np.ndarray = field(default=None)
    sensor_bowl: int = -1  # sensordata address: contacts ball-bowl (count)
    sensor_arm: int = -1  # contacts ball-any arm geom (count)
    sensor_torque: np.ndarray = field(default=None)  # (3,) sensordata of the actuator forces [N m]
    sensor_ball_solid: int = -1  # contacts ball-any solid of the situation (count; -1: no solids)
    sensor_arm_solid: int = -1  # contacts any arm collision geom-any solid (count; -1: no solids)
    solids: tuple = ()  # the solids as geoms: ((name, (x0, x1, z0, z1)), ...), ceiling last
    robot: str = "ideal"
    bowl_body: int = -1
    camera: int = -1
    #: the MJCF text of the scene, or a function making it (:attr:`xml` calls it on first use)
    xml_source: object = field(default="", repr=False)

    @property
    def xml(self) -> str:
        """The scene's MJCF text, dm_control's (one file, no includes: it compiles to :attr:`model`
        exactly). A scene with a situation composes it on first use (~0.2 s with dm_control's
        import: nothing that simulates or renders reads it)."""
        if callable(self.xml_source):
            self.xml_source = self.xml_source()
        return self.xml_source


def _load_xml(path: Path, what: str):
    if not path.exists():
        raise UserError(f"MJCF {what} file {path} does not exist (regenerate with "
                        f"'throwing model')")
    try:
        return ET.fromstring(path.read_text())
    except ET.ParseError as e:
        raise UserError(f"MJCF {what} file {path} is not valid XML ({e})") from None


def import_mjcf():
    """dm_control.mjcf, imported quietly: under MUJOCO_GL=glfw without a display dm_control's import
    tries GLFW and warns; rendering reports that itself in one line (throwing.render.Scene)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from dm_control import mjcf
    return mjcf


def _mjcf_from_text(text: str, model_dir, what: str):
    mjcf = import_mjcf()

    try:
        return mjcf.from_xml_string(text, model_dir=str(model_dir) if model_dir else None)
    except Exception as e:  # dm_control raises many types on schema violations
        msg = str(e).strip().splitlines()[0] if str(e).strip() else e.__class__.__name__
        raise UserError(f"MJCF {what} is invalid: {msg}") from None


def build(spec: TaskSpec = DEFAULT_SPEC, situation=None, model_dir=MODELS_DIR, robot: str = "ideal") -> Model:
    """Compile the scene: the base scene (:func:`base_scene`: arm, floor, ball, sensors; composed by
    dm_control.mjcf once and kept) plus, when given, a situation's geoms added with MuJoCo's MjSpec.

    Args:
        spec: the task specification. With ``model_dir`` given, the files there are used
            and must match `spec` (UserError otherwise); with ``model_dir=None`` the MJCF
            is generated in memory from `spec` (for specs other than the default).
        situation: optional :class:`throwing.situation.Situation` (or anything
            :meth:`Situation.of` takes: a name, a TOML path, a flat dict); its walls and floor
            limit [m] are drawn as translucent visual geoms, its boxes, basket and ceiling become
            collision geoms (:func:`_add_solids`). Without clutter the compiled model is the
            one without a situation plus visual geoms.
        robot: 'ideal' (arm.xml) or 'servo' (arm_servo.xml), see :data:`ROBOTS`.
    Returns: a :class:`Model` (its ``model`` is the caller's own copy). Raises UserError for
    missing / broken / mismatched files.

    Why in two steps (measured on a loaded 2-core machine): composing with dm_control.mjcf costs
    its import (~0.2 s after MuJoCo's, ~1.3 s with it in a cold process) and 0.15-0.5 s per scene,
    and every new room (situation) paid it again. The part that does not depend on the situation
    -- the robot attached to the scene, the ball's explicit pairs, the five sensors -- is composed
    once per inputs and kept as its XML text, in this process and in the cache folder
    (:func:`base_scene`), with its compiled model (a scene without geoms of a situation is a copy of
    it). A situation's materials, geoms, pairs and sensors are added to a copy of an ``MjSpec`` of
    that text (:func:`_spec_add_situation`, :func:`_spec_add_solids`): the same elements, names,
    values and order as :func:`_add_situation` / :func:`_add_solids` add through dm_control, so
    the compiled model is the same array by array and simulations are bit-identical
    (tests/test_model_build.py compares every array with :func:`_build_mjcf`, the dm_control
    composition, and simulates both). Compiling the skybox's builtin gradient would be most of a
    compile (~30 ms): the copied MjSpec holds the base model's compiled pixels instead
    (:meth:`_Base.template`). A new room then builds in ~20-40 ms, a plain scene in ~10 ms, and a
    cold process whose base scene is in the cache folder does not import dm_control.
    """
    check_robot(robot)
    base = _base(spec, model_dir, robot)
    situation = Situation.of(situation)
    if situation is None or not (situation.constraint_lines() or situation.has_clutter):
        return _indexed(copy.copy(base.plain()), spec, robot, base.xml, [])
    try:
        ms, solids = base.scene_spec(situation, spec)
        m = ms.compile()
    except UserError:
        raise
    except Exception as e:
        raise UserError(f"MJCF does not compile: {str(e).strip().splitlines()[0]}") from None
    # Model.xml: the text dm_control writes for the whole scene, as before (it compiles to this very
    # model: MjSpec.to_xml rounds numbers to fewer digits), composed on first use only.
    return _indexed(m, spec, robot, lambda: _build_mjcf(spec, situation, model_dir, robot).xml, solids)


def _indexed(m, spec: TaskSpec, robot: str, xml, solids) -> Model:
    """The :class:`Model` of the compiled scene `m`: its joint, sensor, body and camera indices."""
    import mujoco

    out = Model(model=m, spec=spec, xml_source=xml, robot=robot)
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{PREFIX}joint{i + 1}") for i in range(3)]
    bid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ("ball_x", "ball_z")]
    if min(jid + bid) < 0:
        raise UserError("MJCF is missing a joint (joint1-3, ball_x, ball_z)")
    out.arm_qpos = m.jnt_qposadr[jid].copy()
    out.arm_dof = m.jnt_dofadr[jid].copy()
    out.ball_qpos = m.jnt_qposadr[bid].copy()
    out.ball_dof = m.jnt_dofadr[bid].copy()
    sb = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "ball_bowl")
    sa = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "ball_arm")
    out.sensor_bowl, out.sensor_arm = int(m.sensor_adr[sb]), int(m.sensor_adr[sa])
    st = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"torque{i + 1}") for i in range(3)]
    out.sensor_torque = m.sensor_adr[st].copy()
    if solids:
        sb = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "ball_solid")
        sa = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "arm_solid")
        out.sensor_ball_solid, out.sensor_arm_solid = int(m.sensor_adr[sb]), int(m.sensor_adr[sa])
        out.solids = tuple(solids)
    out.bowl_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{PREFIX}bowl")
    out.camera = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "side")
    if m.nu != 3:
        raise UserError(f"MJCF must have 3 actuators, has {m.nu}")
    return out


# ---------------------------------------------------------------------------- the base scene
#: Version of the base scene's composition (:func:`_compose`) and of its cache file; a file of
#: another version is not read (its key differs).
BASE_FORMAT = 1
#: The base scenes of this process: key (:func:`_inputs`) -> :class:`_Base`, the most recently used
#: last; at most _MAX_BASES (each holds ~10 MB: two copies of the skybox's pixels).
_BASES: dict = {}
_MAX_BASES = 8
_BASES_LOCK = threading.Lock()


class _Base:
    """A composed base scene (its MJCF text and assets) and what :func:`build` derives from it, made
    once on first use: its compiled model, and the MjSpec a situation's scene starts from."""

    def __init__(self, xml: str, assets: dict):
        self.xml, self.assets = xml, assets
        self._lock = threading.Lock()  # the planning service builds from threads
        self._plain = self._template = None

    def plain(self):
        """The compiled base scene (share it: :func:`build` returns copies)."""
        import mujoco

        with self._lock:
            if self._plain is None:
                try:
                    self._plain = mujoco.MjModel.from_xml_string(self.xml, self.assets)
                except Exception as e:
                    raise UserError(f"MJCF does not compile: {str(e).strip().splitlines()[0]}") from None
            return self._plain

    def _parse(self):
        """A fresh MjSpec of the base scene without the robot's materials, and those materials
        (:func:`_detach_materials`: a situation's materials go between the scene's and the robot's,
        where dm_control puts them)."""
        import mujoco

        ms = mujoco.MjSpec.from_string(self.xml, assets=self.assets or None)
        return ms, _detach_materials(ms, PREFIX)

    def template(self):
        """(MjSpec, robot's materials) a situation's scene starts from: a copy of :meth:`_parse`'s,
        its builtin textures replaced by their pixels in :meth:`plain` (MuJoCo computes the 512 x
        512 x 6 gradient skybox in ~30 ms of every compile; copying the spec with the pixels and
        compiling them is ~10 ms less than that). The compiled textures are the same -- checked
        here once, else the builtin textures are kept."""
        base = self.plain()
        with self._lock:
            if self._template is None:
                ms, tail = self._parse()
                if _bake_textures(ms, base):
                    baked = ms.copy()
                    _restore_materials(baked, tail)
                    try:
                        same = _same_textures(baked.compile(), base)
                    except Exception:  # a MuJoCo that takes no such pixels
                        same = False
                    if not same:
                        ms, tail = self._parse()
                self._template = ms, tail
            ms, tail = self._template
            return ms.copy(), tail

    def scene_spec(self, s: Situation, spec: TaskSpec):
        """(MjSpec of the scene with the situation `s`, its solids as :func:`_add_solids` returns
        them): :meth:`template`'s with :func:`_spec_add_situation` and :func:`_spec_add_solids`."""
        ms, tail = self.template()
        _spec_add_situation(ms, s, spec)
        solids = _spec_add_solids(ms, s, spec)
        _restore_materials(ms, tail)
        return ms, solids


def _bake_textures(ms, m) -> bool:
    """Replace the builtin textures of the MjSpec `ms` by their pixels in the compiled model `m`;
    whether any was."""
    import mujoco

    done = False
    for t in ms.textures:
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, t.name) if t.name else -1
        if t.builtin == mujoco.mjtBuiltin.mjBUILTIN_NONE or i < 0:
            continue
        w, h, nc, adr = (int(x) for x in (m.tex_width[i], m.tex_height[i], m.tex_nchannel[i], m.tex_adr[i]))
        t.builtin = mujoco.mjtBuiltin.mjBUILTIN_NONE
        t.width, t.height, t.nchannel = w, h, nc
        t.data = m.tex_data[adr:adr + w * h * nc].tobytes()
        done = True
    return done


def _same_textures(a, b) -> bool:
    """Whether the compiled models `a` and `b` have the same textures."""
    names = ("tex_type", "tex_colorspace", "tex_height", "tex_width", "tex_nchannel", "tex_adr",
             "tex_pathadr", "tex_data")
    return a.ntex == b.ntex and all(np.array_equal(getattr(a, n), getattr(b, n)) for n in names)


class _Inputs(NamedTuple):
    """A build's inputs: the base scene's cache key, and `read` -- () -> (robot MJCF text, scene element
    without its include), which checks the files against the spec (UserError where they differ)."""

    key: str
    read: Callable


def _inputs(spec: TaskSpec, model_dir, robot: str) -> _Inputs:
    """The :class:`_Inputs` of a build. Missing files and files that are not XML raise UserError here;
    files that do not match `spec` raise it in ``read()``.

    The key holds the files' bytes (none with ``model_dir=None``: the texts are then the spec's), the
    spec, the versions of the composer and of the generator (:func:`_generator_version`): a base scene
    found under it was composed from files that matched, so the check -- generating the MJCF with
    dm_control, ~0.3 s and its import in a cold process -- is needed only where none is found."""
    if model_dir is not None:
        model_dir = Path(model_dir)
        arm_path, scene_path = model_dir / ROBOT_FILES[robot], model_dir / SCENE_FILE
        arm_root = _load_xml(arm_path, "robot")
        scene_el = _load_xml(scene_path, "scene")
        raw = [arm_path.read_bytes(), scene_path.read_bytes()]
        read = functools.partial(_checked_files, spec, model_dir, arm_root, scene_el)
    else:
        raw = []
        read = functools.partial(_generated_inputs, spec, robot)
    head = f"throwing base scene {BASE_FORMAT} {robot} files={model_dir is not None} {PREFIX}"
    key = hashlib.sha256(b"\0".join([head.encode(), spec.fingerprint().encode(), repr(spec).encode(),
                                     _composer_version().encode(), _generator_version().encode(),
                                     *raw])).hexdigest()[:32]
    return _Inputs(key, read)


def _checked_files(spec: TaskSpec, model_dir: Path, arm_root, scene_el):
    """(robot text, scene element without include) of the files, UserError where they do not match `spec`."""
    bad = check_model_files(spec, model_dir)
    if bad:
        raise UserError(f"MJCF file(s) {', '.join(bad)} do not match the task specification "
                        f"(regenerate with 'throwing model')")
    return ET.tostring(arm_root, encoding="unicode"), _without_include(scene_el)


def _generated_inputs(spec: TaskSpec, robot: str):
    """(robot text, scene element without include) generated from `spec`."""
    scene_el = ET.fromstring(_generated(spec, SCENE_FILE))
    return _generated(spec, ROBOT_FILES[robot]), _without_include(scene_el)


def _without_include(scene_el):
    for inc in scene_el.findall("include"):
        scene_el.remove(inc)
    return scene_el


@functools.lru_cache(maxsize=1)
def _generator_version() -> str:
    """The sha256 of the code the model files are generated by (this module, the bowl's geometry, the
    spec): a cached base scene of other code is composed (and its files checked) again."""
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in ("model.py", "geometry.py", "spec.py"):
        h.update((here / name).read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _composer_version() -> str:
    """dm_control's and MuJoCo's versions (a composition cached by others is composed again)."""
    import mujoco

    try:
        import importlib.metadata

        dm = importlib.metadata.version("dm_control")
    except Exception:  # not installed (composing then fails with one line), or odd metadata
        dm = ""
    return f"dm_control {dm} mujoco {mujoco.__version__}"


def base_scene(spec: TaskSpec = DEFAULT_SPEC, model_dir=MODELS_DIR, robot: str = "ideal"):
    """The base scene of (`spec`, `model_dir`, `robot`) as (MJCF text, assets): the scene with the
    robot attached, the ball's explicit contact pairs and the five sensors (:func:`_compose`), what
    :func:`build` compiles without a situation. Raises UserError as :func:`build`."""
    b = _base(spec, model_dir, robot)
    return b.xml, b.assets


def _base(spec: TaskSpec, model_dir, robot: str) -> _Base:
    """The :class:`_Base` of the inputs, composed by dm_control once and kept: in this process, and
    in the cache folder (``THROWING_CACHE``, :func:`throwing.environment.cache_dir`) as
    ``mujoco-scene-KEY.xml``, KEY the sha256 of the input MJCF files' bytes (the generated texts
    with ``model_dir=None``), the spec, the robot, dm_control's and MuJoCo's versions and
    :data:`BASE_FORMAT`. A damaged cache file (its first line holds the key and the sha256 of the
    text) is composed again and rewritten; a cache that cannot be read or written is skipped."""
    check_robot(robot)
    key, read = _inputs(spec, model_dir, robot)
    with _BASES_LOCK:
        hit = _BASES.pop(key, None)
        if hit is not None:
            _BASES[key] = hit  # now the most recently used
            return hit
    path = _cache_path(key)
    xml = _read_cached(path, key) if path is not None else None
    assets = {}
    if xml is None:
        scene, _ = _compose(spec, *read(), model_dir)
        xml, assets = scene.to_xml_string(), scene.get_assets()
        if path is not None and not assets:  # (the generated files have builtin textures only)
            _write_cached(path, key, xml)
    with _BASES_LOCK:
        base = _BASES.setdefault(key, _Base(xml, assets))
        while len(_BASES) > _MAX_BASES:
            del _BASES[next(iter(_BASES))]
    return base


#: First line of a cache file: its key and the sha256 of the XML text after the line.
_CACHE_HEAD = "<!-- throwing base scene {key} {digest} -->\n"


def _cache_path(key: str):
    from .environment import cache_dir

    try:
        folder = cache_dir()
    except UserError:
        return None  # a bad THROWING_CACHE is the commands' one-line error (check_all); here: no cache
    return None if folder is None else folder / f"mujoco-scene-{key}.xml"


def _read_cached(path: Path, key: str):
    """The XML text of the cache file `path` where it is whole and of `key`, else None."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            text = f.read()
    except (OSError, UnicodeError, ValueError):
        return None
    head, sep, xml = text.partition("\n")
    if not sep or head + sep != _CACHE_HEAD.format(key=key, digest=_digest(xml)):
        return None
    return xml


def _write_cached(path: Path, key: str, xml: str):
    from .fileio import save_text

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_text(path, _CACHE_HEAD.format(key=key, digest=_digest(xml)) + xml)
    except (UserError, OSError):
        pass  # a read-only home: no cache, the model is the same


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _compose(spec: TaskSpec, arm_text: str, scene_el, model_dir):
    """(scene, robot): the base scene composed with dm_control.mjcf -- the scene (without its
    ``<include>``) with the robot of `arm_text` attached (names gain the prefix ``arm/``), the
    ball's explicit contact pairs (:func:`_explicit_pairs`) and the sensors ``ball_bowl``,
    ``ball_arm`` and ``torque1``-``torque3``."""
    arm = _mjcf_from_text(arm_text, model_dir, "robot")
    scene = _mjcf_from_text(ET.tostring(scene_el, encoding="unicode"), model_dir, "scene")
    arm.model = PREFIX.rstrip("/")
    scene.attach(arm)
    ball = scene.find("body", "ball")
    bowl = arm.find("body", "bowl")
    base = arm.find("body", "base")
    if ball is None or bowl is None or base is None:
        raise UserError("MJCF is missing the 'ball', 'bowl' or 'base' body")
    _explicit_pairs(scene, arm, spec)
    scene.sensor.add("contact", name="ball_bowl", body1=ball, subtree2=bowl, data="found",
                     reduce="mindist", num=1)
    scene.sensor.add("contact", name="ball_arm", body1=ball, subtree2=base, data="found",
                     reduce="mindist", num=1)
    for i in range(3):
        scene.sensor.add("actuatorfrc", name=f"torque{i + 1}",
                         actuator=arm.find("actuator", f"joint{i + 1}"))
    return scene, arm


def _build_mjcf(spec: TaskSpec = DEFAULT_SPEC, situation=None, model_dir=MODELS_DIR,
                robot: str = "ideal") -> Model:
    """:func:`build` the former way, all with dm_control.mjcf and afresh, situation included: the
    reference tests/test_model_build.py compares :func:`build` with (not used otherwise)."""
    import mujoco

    check_robot(robot)
    scene, arm = _compose(spec, *_inputs(spec, model_dir, robot).read(), model_dir)
    situation = Situation.of(situation)
    _add_situation(scene, situation, spec)
    solids = _add_solids(scene, arm, situation, spec)
    xml = scene.to_xml_string()
    try:
        m = mujoco.MjModel.from_xml_string(xml, scene.get_assets())
    except Exception as e:
        raise UserError(f"MJCF does not compile: {str(e).strip().splitlines()[0]}") from None
    return _indexed(m, spec, robot, xml, solids)


def _explicit_pairs(scene, robot, spec: TaskSpec):
    """Replace the collision bitmasks by the equivalent explicit contact pairs.

    The bitmasks in the files (ball: 1/3, arm: 2/0, floor: 1/1) let the ball touch the
    floor and every arm collision geom, nothing else. Listing exactly those pairs skips
    MuJoCo's broad phase, which is a third of a step's cost in this tiny model.
    """
    kw = _ball_contact(spec)
    ball = scene.find("geom", "ball")
    others = [scene.find("geom", "floor")] + _arm_collision_geoms(robot)
    for g in [ball] + others:
        g.contype, g.conaffinity = 0, 0
    for g in others:
        scene.contact.add("pair", geom1=ball, geom2=g, **kw)


def _ball_contact(spec: TaskSpec) -> dict:
    """The contact parameters of every pair of the ball (floor, arm, solids)."""
    mu, tor, roll = spec.contact_friction
    return dict(condim=contact_condim(spec), friction=[mu, mu, tor, roll, roll],
                solref=list(spec.contact_solref), solimp=list(spec.contact_solimp))


def _arm_collision_geoms(robot) -> list:
    """The robot's collision geoms (links and bowl), in file order."""
    out = []
    for g in robot.find_all("geom"):
        cls = g.dclass.dclass if g.dclass is not None else ""
        if cls in ("collision", "bowl"):
            out.append(g)
    return out


# ---------------------------------------------------------------------------- a situation's geoms
def _solid_boxes(s: Situation | None, spec: TaskSpec) -> list:
    """A situation's solids as [(geom name, material kind, (x0, x1, z0, z1))]; [] without clutter."""
    if s is None or not s.has_clutter:
        return []
    named = [(f"obstacle{k}", "obstacle", b) for k, b in enumerate(solid_boxes(s, spec, basket=False))]
    if s.basket is not None:
        near, far = basket_walls(s.basket, spec)
        named += [("basket_near", "basket", near), ("basket_far", "basket", far)]
    if s.ceiling_z is not None:
        named.append(("ceiling", "ceiling", ceiling_box(s.ceiling_z)))
    return named


def _box_geom(box) -> dict:
    """pos and size of the solid `box` (x0, x1, z0, z1), SOLID_HALF_DEPTH deep across the plane."""
    x0, x1, z0, z1 = box
    return dict(pos=[(x0 + x1) / 2, 0, (z0 + z1) / 2], size=[(x1 - x0) / 2, SOLID_HALF_DEPTH, (z1 - z0) / 2])


def _slabs(s: Situation | None, spec: TaskSpec) -> list:
    """A situation's walls and floor limit as visual slabs: [(geom name, pos, size)]."""
    if s is None or not s.constraint_lines():
        return []
    th, depth, top = 0.005, 0.3, spec.shoulder_height + spec.reach
    out = []
    if s.behind_x_min is not None:
        out.append(("wall_behind", [s.behind_x_min - th, 0, top / 2], [th, depth, top / 2]))
    if s.front_x_max is not None:
        out.append(("wall_front", [s.front_x_max + th, 0, top / 2], [th, depth, top / 2]))
    if s.floor_min_height is not None:
        x0 = -spec.reach if s.behind_x_min is None else s.behind_x_min
        x1 = spec.reach if s.front_x_max is None else s.front_x_max
        h = s.floor_min_height  # a slab from the ground up (or down, for a limit below the ground) to h
        out.append(("floor_limit", [(x0 + x1) / 2, 0, h / 2], [(x1 - x0) / 2, depth, max(abs(h) / 2, th)]))
    return out


#: Material of the visual slabs of a situation's walls and floor limit.
CONSTRAINT_RGBA = "0.85 0.1 0.1 0.25"


def _add_solids(scene, robot, s: Situation | None, spec: TaskSpec) -> list:
    """A situation's boxes (``obstacle0``, ...), basket walls (``basket_near``, ``basket_far``) and
    ceiling slab (``ceiling``, :func:`throwing.geometry.ceiling_box`) as world-fixed collision
    boxes in a static body ``solids``, SOLID_HALF_DEPTH deep across the plane.

    Contact pairs: the ball with each solid (the ball's contact parameters, as with the floor),
    and each arm collision geom with each solid the arm can reach (:func:`throwing.geometry.arm_can_reach`: the others never touch, and pairs cost step time; detection
    only: :data:`ARM_SOLID_GAP`). Contact
    sensors ``ball_solid`` (the ball touches any solid) and ``arm_solid`` (any arm geom touches any
    solid). Returns [(name, (x0, x1, z0, z1))]; [] (and nothing added) without clutter.

    This is the dm_control.mjcf form (of :func:`_build_mjcf`); :func:`build` adds the same with
    :func:`_spec_add_solids`.
    """
    named = _solid_boxes(s, spec)
    if not named:
        return []
    for mat in dict.fromkeys(kind for _, kind, _ in named):
        scene.asset.add("material", name=f"solid_{mat}", rgba=SOLID_RGBA[mat])
    body = scene.worldbody.add("body", name="solids")
    ball = scene.find("geom", "ball")
    arm_geoms = _arm_collision_geoms(robot)
    kw = _ball_contact(spec)
    geoms = []
    for name, kind, box in named:
        geoms.append(body.add("geom", name=name, type="box", contype=0, conaffinity=0, group=1,
                              material=f"solid_{kind}", **_box_geom(box)))
    for g in geoms:
        scene.contact.add("pair", geom1=ball, geom2=g, **kw)
    for g, (_, _, box) in zip(geoms, named):
        if arm_can_reach(box, spec):
            for a in arm_geoms:
                scene.contact.add("pair", geom1=a, geom2=g, condim=1, margin=-ARM_SOLID_GAP, gap=ARM_SOLID_GAP)
    base = robot.find("body", "base")
    scene.sensor.add("contact", name="ball_solid", body1=scene.find("body", "ball"), body2=body,
                     data="found", reduce="mindist", num=1)
    scene.sensor.add("contact", name="arm_solid", subtree1=base, body2=body, data="found",
                     reduce="mindist", num=1)
    return [(name, box) for name, _, box in named]


def _add_situation(scene, s: Situation | None, spec: TaskSpec):
    """Translucent visual slabs for a situation's walls and floor limit (dm_control.mjcf form, of
    :func:`_build_mjcf`; :func:`build` adds the same with :func:`_spec_add_situation`)."""
    slabs = _slabs(s, spec)
    if not slabs:
        return
    scene.asset.add("material", name="constraint", rgba=CONSTRAINT_RGBA)
    kw = dict(type="box", contype=0, conaffinity=0, group=1, material="constraint")
    for name, pos, size in slabs:
        scene.worldbody.add("geom", name=name, pos=pos, size=size, **kw)


# ------------------------------------------------------------------ ... added with MuJoCo's MjSpec
# The same elements as _add_situation / _add_solids add through dm_control, in the same order and
# with the same values, so that the compiled model is the same array by array. What dm_control's
# XML shows and these reproduce: the elements it adds to the scene take the scene's default class
# "/" (which sets nothing); an unnamed pair is named "//unnamed_contact_K", K counting the pairs;
# the robot's names carry the prefix "arm/" and its assets come after all of the scene's (hence
# _detach_materials / _restore_materials around the additions: material ids are kept too).

def _rgba(text: str) -> list:
    return [float(x) for x in text.split()]


def _top_default(ms):
    """The scene's own default class "/" (dm_control's name for it), else the top one."""
    d = ms.find_default("/")
    return ms.default if d is None else d


def _spec_add_situation(ms, s: Situation | None, spec: TaskSpec):
    """:func:`_add_situation` on the MjSpec `ms`."""
    import mujoco

    slabs = _slabs(s, spec)
    if not slabs:
        return
    top = _top_default(ms)
    ms.add_material(default=top, name="constraint", rgba=_rgba(CONSTRAINT_RGBA))
    for name, pos, size in slabs:
        ms.worldbody.add_geom(default=top, name=name, type=mujoco.mjtGeom.mjGEOM_BOX, contype=0,
                              conaffinity=0, group=1, material="constraint", pos=pos, size=size)


def _spec_add_solids(ms, s: Situation | None, spec: TaskSpec) -> list:
    """:func:`_add_solids` on the MjSpec `ms` (the base scene's): same geoms, pairs, sensors."""
    import mujoco

    named = _solid_boxes(s, spec)
    if not named:
        return []
    top = _top_default(ms)
    for mat in dict.fromkeys(kind for _, kind, _ in named):
        ms.add_material(default=top, name=f"solid_{mat}", rgba=_rgba(SOLID_RGBA[mat]))
    body = ms.worldbody.add_body(name="solids")
    for name, kind, box in named:
        body.add_geom(default=top, name=name, type=mujoco.mjtGeom.mjGEOM_BOX, contype=0, conaffinity=0,
                      group=1, material=f"solid_{kind}", **_box_geom(box))
    arm_geoms = _spec_arm_collision_geoms(ms)
    k = len(ms.pairs)
    kw = _ball_contact(spec)

    def pair(g1, g2, **kw):
        nonlocal k
        _set(ms.add_pair(default=top, name=f"//unnamed_contact_{k}", geomname1=g1, geomname2=g2), **kw)
        k += 1

    for name, _, _ in named:
        pair("ball", name, **kw)
    for name, _, box in named:
        if arm_can_reach(box, spec):
            for a in arm_geoms:
                pair(a, name, condim=1, margin=-ARM_SOLID_GAP, gap=ARM_SOLID_GAP)
    found = dict(type=mujoco.mjtSensor.mjSENS_CONTACT, intprm=_CONTACT_FOUND_MINDIST_1)
    ms.add_sensor(name="ball_solid", objtype=mujoco.mjtObj.mjOBJ_BODY, objname="ball",  # body1=ball
                  reftype=mujoco.mjtObj.mjOBJ_BODY, refname="solids", **found)  # body2=solids
    ms.add_sensor(name="arm_solid", objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=f"{PREFIX}base",  # subtree1
                  reftype=mujoco.mjtObj.mjOBJ_BODY, refname="solids", **found)
    return [(name, box) for name, _, box in named]


def _set(el, **kw):
    """Set the fields of the MjSpec element `el` as the MJCF attributes `kw`: a shorter list than the
    field sets its first values, the others keep their defaults (as the XML parser reads
    ``solimp="0.95 0.99 0.001"`` of a 5-number solimp)."""
    for k, v in kw.items():
        cur = getattr(el, k)
        if isinstance(cur, np.ndarray):
            new = cur.copy()
            new[:len(v)] = v
            v = new
        setattr(el, k, v)


#: A contact sensor's intprm for data="found" reduce="mindist" num="1": (data bits, reduce, num).
_CONTACT_FOUND_MINDIST_1 = [1, 1, 1]


def _spec_arm_collision_geoms(ms) -> list:
    """Names of the robot's collision geoms (links and bowl) in the MjSpec `ms`, in file order."""
    cls = {f"{PREFIX}collision", f"{PREFIX}bowl"}
    return [g.name for g in ms.geoms if g.classname is not None and g.classname.name in cls]


#: The settable fields of a material copied by _detach_materials (all but its identity).
_MATERIAL_SKIP = ("id", "signature", "compiler", "classname", "info")


def _detach_materials(ms, prefix: str) -> list:
    """Remove the materials whose names start with `prefix` from `ms`; returns them as
    [(default class name, {field: value})] for :func:`_restore_materials` (geoms name their material,
    resolved at compile time, so they may be missing meanwhile)."""
    out = []
    for mat in [m for m in ms.materials if m.name.startswith(prefix)]:
        fields = {}
        for a in dir(mat):
            if a.startswith("_") or a in _MATERIAL_SKIP:
                continue
            v = getattr(mat, a)
            if callable(v):
                continue
            fields[a] = list(v) if a == "textures" else (v.copy() if isinstance(v, np.ndarray) else v)
        out.append((mat.classname.name if mat.classname is not None else "", fields))
        ms.delete(mat)
    return out


def _restore_materials(ms, detached: list):
    """Add the materials of :func:`_detach_materials` back to `ms` (it, or a copy of it), after all
    others."""
    for cls, fields in detached:
        default = ms.find_default(cls) if cls else None
        mat = ms.add_material(default=ms.default if default is None else default)
        for a, v in fields.items():
            setattr(mat, a, v)
