"""The MJCF model of the arm, bowl and ball, generated from the task specification.

``models/arm.xml`` (the robot) and ``models/scene.xml`` (floor, lights, camera, ball;
it includes the robot) are written by this module from a :class:`TaskSpec`, so no number
of the task is typed twice: ``python -m throwing.model`` rewrites them, and
``python -m throwing.model --check`` (and the tests) verify that the files on disk match
:data:`DEFAULT_SPEC`.

At run time :func:`build` composes the scene with ``dm_control.mjcf``: it loads the scene
(without its ``<include>``), attaches the robot from ``arm.xml`` (names gain the prefix
``arm/``), adds the backend's contact sensors and, when given, a situation's geoms: its flat limits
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

import io
import math
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
#: The robot variants (``--robot``): ``ideal`` replays the reference kinematically (huge
#: armature and gains, this module's constants); ``servo`` is a physical arm with
#: computed-torque control and torque limits (the spec's ``servo_*`` fields, throwing.servo).
ROBOTS = ("ideal", "servo")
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


def _v(*xs) -> str:
    return " ".join(_f(x) for x in xs)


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


def arm_xml(spec: TaskSpec = DEFAULT_SPEC, robot: str = "ideal") -> str:
    """The robot's MJCF text (Menagerie style) for `spec`.

    robot: 'ideal' (armature ARMATURE, gains KP / KV, link mass LINK_MASS) or 'servo'
    (masses, armature, damping, friction, gains and torque limits from the spec's
    ``servo_*`` fields and :func:`gains`; driven by :mod:`throwing.servo`).
    """
    check_robot(robot)
    servo = robot == "servo"
    if servo:
        kp, kv = gains(spec)
    L = spec.link_lengths
    lo, hi = spec.joint_min, spec.joint_max
    rl = spec.link_radius
    # Link 3's capsule ends 2 mm short of the seated ball (it would otherwise cut into it).
    # Link 3 is drawn from its joint to the underside of the bowl: the kinematic tip (the
    # seated ball's centre) lies on the joint-tip line, so a straight link would stand in
    # the ball's way on the bowl's surface. Bowl underside = tip - (ball + wall + link) n_e.
    o = spec.bowl_normal_offset
    d3 = spec.ball_radius + spec.bowl_wall + rl
    l3_end = (L[2] - d3 * math.cos(o), 0.0, -d3 * math.sin(o))
    w = io.StringIO()
    p = lambda s="": w.write(s + "\n")
    p(f'<!-- Generated by throwing.model from the task specification (fingerprint '
      f'{spec.fingerprint()}). -->')
    p('<!-- Do not edit: change throwing/spec.py and run `python -m throwing.model`. -->')
    p('<mujoco model="throwing_arm">')
    p('  <compiler angle="radian" autolimits="true"/>')
    p()
    p('  <default>')
    p('    <default class="arm">')
    if servo:  # per-joint values on the joints and actuators themselves
        p('      <joint axis="0 -1 0"/>')
        p('      <general gaintype="fixed" biastype="affine" forcelimited="true"/>')
    else:
        p(f'      <joint axis="0 -1 0" armature="{_f(ARMATURE)}" damping="0"/>')
        p(f'      <general gaintype="fixed" biastype="affine" gainprm="{_f(KP)}" '
          f'biasprm="0 {_f(-KP)} {_f(-KV)}"/>')
    p('      <default class="visual">')
    p('        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" '
      'material="link"/>')
    p('      </default>')
    p('      <default class="collision">')
    p(f'        <geom type="capsule" contype="{ARM_BITS[0]}" conaffinity="{ARM_BITS[1]}" '
      f'group="3" density="0"/>')
    p('        <default class="bowl">')
    p('          <!-- the bowl is drawn with its collision shape, which is what the ball feels -->')
    p('          <geom type="box" group="2" material="bowl"/>')
    p('        </default>')
    p('      </default>')
    p('    </default>')
    p('  </default>')
    p()
    p('  <asset>')
    p('    <material name="link" rgba="0.4 0.5 0.65 1"/>')
    p('    <material name="joint" rgba="0.25 0.25 0.3 1"/>')
    p('    <material name="bowl" rgba="0.2 0.45 0.8 1"/>')
    p('  </asset>')
    p()
    p('  <worldbody>')
    p('    <body name="base" childclass="arm">')
    p(f'      <geom name="pedestal" class="visual" fromto="0 0 0 0 0 {_f(spec.shoulder_height)}" '
      f'size="{_f(2 * rl)}" material="joint"/>')
    body_pos = ["0 0 " + _f(spec.shoulder_height), _v(L[0], 0, 0), _v(L[1], 0, 0)]
    indent = "      "
    for i in range(3):
        p(f'{indent}<body name="link{i + 1}" pos="{body_pos[i]}">')
        if servo:
            mass, com = spec.servo_link_mass[i], spec.servo_link_com[i] * L[i]
            p(f'{indent}  <joint name="joint{i + 1}" range="{_v(lo[i], hi[i])}" '
              f'armature="{_f(spec.servo_armature[i])}" damping="{_f(spec.servo_damping[i])}" '
              f'frictionloss="{_f(spec.servo_friction[i])}"/>')
        else:
            mass, com = LINK_MASS, L[i] / 2
            p(f'{indent}  <joint name="joint{i + 1}" range="{_v(lo[i], hi[i])}"/>')
        p(f'{indent}  <inertial pos="{_v(com, 0, 0)}" mass="{_f(mass)}" '
          f'diaginertia="{_v(1e-4, mass * L[i] ** 2 / 12, mass * L[i] ** 2 / 12)}"/>')
        p(f'{indent}  <geom name="joint{i + 1}" class="visual" type="cylinder" '
          f'fromto="0 -{_f(2 * rl)} 0 0 {_f(2 * rl)} 0" size="{_f(1.6 * rl)}" material="joint"/>')
        end = (L[i], 0, 0) if i < 2 else l3_end
        p(f'{indent}  <geom name="link{i + 1}" class="visual" fromto="{_v(0, 0, 0, *end)}" '
          f'size="{_f(rl)}"/>')
        p(f'{indent}  <geom name="link{i + 1}_collision" class="collision" '
          f'fromto="{_v(0, 0, 0, *end)}" size="{_f(rl)}"/>')
        indent += "  "
    p(f'{indent}<body name="bowl" pos="{_v(L[2], 0, 0)}" euler="{_v(0, bowl_euler(spec), 0)}">')
    p(f'{indent}  <site name="bowl_centre" size="{_f(spec.ball_radius / 4)}" group="4"/>')
    for k, (pos, eul, half) in enumerate(bowl_segments(spec)):
        p(f'{indent}  <geom name="bowl{k}" class="bowl" pos="{_v(*pos)}" euler="{_v(0, eul, 0)}" '
          f'size="{_v(*half)}"/>')
    p(f'{indent}</body>')
    for i in reversed(range(3)):
        indent = indent[:-2]
        p(f'{indent}</body>')
    p('    </body>')
    p('  </worldbody>')
    p()
    p('  <actuator>')
    for i in range(3):
        if servo:
            lim = spec.servo_torque_limit[i]
            p(f'    <general name="joint{i + 1}" class="arm" joint="joint{i + 1}" '
              f'gainprm="{_f(kp[i])}" biasprm="0 {_f(-kp[i])} {_f(-kv[i])}" '
              f'forcerange="{_v(-lim, lim)}"/>')
        else:
            p(f'    <general name="joint{i + 1}" class="arm" joint="joint{i + 1}"/>')
    p('  </actuator>')
    p('</mujoco>')
    return w.getvalue()


def scene_xml(spec: TaskSpec = DEFAULT_SPEC) -> str:
    """The scene's MJCF text for `spec`: includes arm.xml; floor, lights, camera, ball."""
    r = spec.ball_radius
    fr = spec.contact_friction
    condim = contact_condim(spec)
    solref = _v(*spec.contact_solref)
    solimp = _v(*spec.contact_solimp)
    cx = 0.6  # camera and light aim: between the shoulder and the far end of the targets
    w = io.StringIO()
    p = lambda s="": w.write(s + "\n")
    p(f'<!-- Generated by throwing.model from the task specification (fingerprint '
      f'{spec.fingerprint()}). -->')
    p('<!-- Do not edit: change throwing/spec.py and run `python -m throwing.model`. -->')
    p('<mujoco model="throwing_scene">')
    p(f'  <include file="{ARM_FILE}"/>')
    p()
    p('  <compiler angle="radian" autolimits="true"/>')
    noslip = f' noslip_iterations="{NOSLIP_ITERATIONS}"' if NOSLIP_ITERATIONS else ""
    p(f'  <option timestep="{_f(spec.mj_timestep)}" gravity="0 0 {_f(-spec.gravity)}" '
      f'integrator="Euler" cone="elliptic"{noslip}/>')
    p(f'  <statistic center="{_v(cx, 0, spec.shoulder_height / 2)}" extent="1.5"/>')
    p()
    p('  <visual>')
    p('    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>')
    p('    <global offwidth="1280" offheight="720"/>')
    p('  </visual>')
    p()
    p('  <default>')
    p('    <default class="scene">')
    p(f'      <geom contype="{BALL_BITS[0]}" conaffinity="1" condim="{condim}" '
      f'friction="{_v(*fr)}" solref="{solref}" solimp="{solimp}"/>')
    p('    </default>')
    p('  </default>')
    p()
    p('  <asset>')
    p('    <texture type="skybox" builtin="gradient" rgb1="0.9 0.93 0.97" rgb2="1 1 1" '
      'width="512" height="512"/>')
    p('    <texture type="2d" name="groundplane" builtin="checker" mark="edge" '
      'rgb1="0.85 0.87 0.9" rgb2="0.78 0.8 0.84" markrgb="0.6 0.6 0.6" width="300" height="300"/>')
    p('    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="10 10"/>')
    p('    <material name="ball" rgba="0.9 0.3 0.1 1"/>')
    p('  </asset>')
    p()
    p('  <worldbody>')
    p(f'    <light pos="{_v(cx, -2, 3)}" dir="0 0.55 -0.83" directional="true" castshadow="false"/>')
    p('    <geom name="floor" class="scene" type="plane" size="0 0 0.05" material="groundplane"/>')
    p(f'    <camera name="side" pos="{_v(cx - 0.05, -2.9, (spec.shoulder_height + spec.reach) / 2 + 0.15)}" '
      'xyaxes="1 0 0 0 0 1" fovy="42"/>')
    p('    <body name="ball">')
    p('      <joint name="ball_x" type="slide" axis="1 0 0"/>')
    p('      <joint name="ball_z" type="slide" axis="0 0 1"/>')
    if spec.ball_spin:
        p('      <joint name="ball_spin" type="hinge" axis="0 -1 0"/>')
    p(f'      <geom name="ball" class="scene" type="sphere" size="{_f(r)}" mass="{_f(spec.ball_mass)}" '
      f'conaffinity="{BALL_BITS[1]}" material="ball"/>')
    p('    </body>')
    p('  </worldbody>')
    p('</mujoco>')
    return w.getvalue()


def _model_texts(spec: TaskSpec):
    return ((ARM_FILE, arm_xml(spec)), (SERVO_ARM_FILE, arm_xml(spec, "servo")),
            (SCENE_FILE, scene_xml(spec)))


def write_model_files(spec: TaskSpec = DEFAULT_SPEC, model_dir=MODELS_DIR):
    """(Re)write arm.xml, arm_servo.xml and scene.xml in `model_dir` from `spec`."""
    from .fileio import atomic_write

    model_dir = Path(model_dir)
    model_dir.mkdir(parents=True, exist_ok=True)
    for name, text in _model_texts(spec):
        atomic_write(model_dir / name, lambda tmp, text=text: Path(tmp).write_text(text))


def check_model_files(spec: TaskSpec = DEFAULT_SPEC, model_dir=MODELS_DIR) -> list[str]:
    """Names of the model files in `model_dir` that differ from what `spec` generates."""
    bad = []
    for name, text in _model_texts(spec):
        path = Path(model_dir) / name
        if not path.exists() or path.read_text() != text:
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
    xml: str = ""


def _load_xml(path: Path, what: str):
    if not path.exists():
        raise UserError(f"MJCF {what} file {path} does not exist (regenerate with "
                        f"'python -m throwing.model')")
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
    """Compose and compile the scene with dm_control.mjcf.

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
    Returns: a :class:`Model`. Raises UserError for missing / broken / mismatched files.
    """
    import mujoco

    check_robot(robot)
    if model_dir is not None:
        model_dir = Path(model_dir)
        arm_root = _load_xml(model_dir / ROBOT_FILES[robot], "robot")
        scene_root = _load_xml(model_dir / SCENE_FILE, "scene")
        bad = check_model_files(spec, model_dir)
        arm_text = ET.tostring(arm_root, encoding="unicode")
        scene_el = scene_root
        if bad:
            raise UserError(f"MJCF file(s) {', '.join(bad)} do not match the task specification "
                            f"(regenerate with 'python -m throwing.model')")
    else:
        arm_text = arm_xml(spec, robot)
        scene_el = ET.fromstring(scene_xml(spec))
    for inc in scene_el.findall("include"):
        scene_el.remove(inc)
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
    situation = Situation.of(situation)
    _add_situation(scene, situation, spec)
    solids = _add_solids(scene, arm, situation, spec)
    xml = scene.to_xml_string()
    try:
        m = mujoco.MjModel.from_xml_string(xml, scene.get_assets())
    except Exception as e:
        raise UserError(f"MJCF does not compile: {str(e).strip().splitlines()[0]}") from None
    out = Model(model=m, spec=spec, xml=xml, robot=robot)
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


def _add_solids(scene, robot, s: Situation | None, spec: TaskSpec) -> list:
    """A situation's boxes (``obstacle0``, ...), basket walls (``basket_near``, ``basket_far``) and
    ceiling slab (``ceiling``, :func:`throwing.geometry.ceiling_box`) as world-fixed collision
    boxes in a static body ``solids``, SOLID_HALF_DEPTH deep across the plane.

    Contact pairs: the ball with each solid (the ball's contact parameters, as with the floor),
    and each arm collision geom with each solid the arm can reach (:func:`throwing.geometry.arm_can_reach`: the others never touch, and pairs cost step time; detection
    only: :data:`ARM_SOLID_GAP`). Contact
    sensors ``ball_solid`` (the ball touches any solid) and ``arm_solid`` (any arm geom touches any
    solid). Returns [(name, (x0, x1, z0, z1))]; [] (and nothing added) without clutter.
    """
    if s is None or not s.has_clutter:
        return []
    named = [(f"obstacle{k}", "obstacle", b) for k, b in enumerate(solid_boxes(s, spec, basket=False))]
    if s.basket is not None:
        near, far = basket_walls(s.basket, spec)
        named += [("basket_near", "basket", near), ("basket_far", "basket", far)]
    if s.ceiling_z is not None:
        named.append(("ceiling", "ceiling", ceiling_box(s.ceiling_z)))
    for mat in dict.fromkeys(kind for _, kind, _ in named):
        scene.asset.add("material", name=f"solid_{mat}", rgba=SOLID_RGBA[mat])
    body = scene.worldbody.add("body", name="solids")
    ball = scene.find("geom", "ball")
    arm_geoms = _arm_collision_geoms(robot)
    kw = _ball_contact(spec)
    geoms = []
    for name, kind, (x0, x1, z0, z1) in named:
        geoms.append(body.add("geom", name=name, type="box", contype=0, conaffinity=0, group=1,
                              material=f"solid_{kind}", pos=[(x0 + x1) / 2, 0, (z0 + z1) / 2],
                              size=[(x1 - x0) / 2, SOLID_HALF_DEPTH, (z1 - z0) / 2]))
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
    """Translucent visual slabs for a situation's walls and floor limit."""
    if s is None or not s.constraint_lines():
        return
    scene.asset.add("material", name="constraint", rgba="0.85 0.1 0.1 0.25")
    th, depth, top = 0.005, 0.3, spec.shoulder_height + spec.reach
    kw = dict(type="box", contype=0, conaffinity=0, group=1, material="constraint")
    if s.behind_x_min is not None:
        scene.worldbody.add("geom", name="wall_behind", pos=[s.behind_x_min - th, 0, top / 2],
                            size=[th, depth, top / 2], **kw)
    if s.front_x_max is not None:
        scene.worldbody.add("geom", name="wall_front", pos=[s.front_x_max + th, 0, top / 2],
                            size=[th, depth, top / 2], **kw)
    if s.floor_min_height is not None:
        x0 = -spec.reach if s.behind_x_min is None else s.behind_x_min
        x1 = spec.reach if s.front_x_max is None else s.front_x_max
        scene.worldbody.add("geom", name="floor_limit",
                            pos=[(x0 + x1) / 2, 0, s.floor_min_height / 2],
                            size=[(x1 - x0) / 2, depth, s.floor_min_height / 2], **kw)


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(prog="python -m throwing.model",
                                 description="Write (or --check) models/*.xml from the task spec.")
    ap.add_argument("--check", action="store_true", help="only check; exit 1 if they differ")
    ap.add_argument("--dir", default=str(MODELS_DIR))
    a = ap.parse_args(argv)
    if a.check:
        bad = check_model_files(DEFAULT_SPEC, a.dir)
        for b in bad:
            print(f"{b} differs from the task specification", file=sys.stderr)
        return 1 if bad else 0
    write_model_files(DEFAULT_SPEC, a.dir)
    print(f"wrote {a.dir}/{ARM_FILE}, {a.dir}/{SERVO_ARM_FILE} and {a.dir}/{SCENE_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
