"""throwing.model: the model files written from dm_control trees -- the same compiled models as the text
the module printed before (its copies in tests/models_as_text/) -- and build: the base scene composed by
dm_control once and kept (in memory and in the cache folder), a situation's geoms added with MuJoCo's
MjSpec -- the same compiled model as the former all-dm_control composition
(:func:`throwing.model._build_mjcf`), array by array, and bit-identical simulations."""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # before mujoco is imported

import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from throwing import model, mujoco_backend as mb, situation as situations
from throwing.situation import Basket, Box, Situation
from throwing.spec import DEFAULT_SPEC as S

mujoco = pytest.importorskip("mujoco")

#: Boxes, a basket and a ceiling together, and walls and a floor limit (visual slabs) on top.
MIX = Situation(name="mix", box=(Box(0.95, 1.0, 0.0, 0.5), Box(-0.45, -0.3, 1.2, 1.35)),
                basket=Basket(1.1, 1.3, 0.15), ceiling_z=1.95, behind_x_min=-0.3, front_x_max=1.6,
                floor_min_height=0.1)
SITUATIONS = [None, "clutter/fence_double", "clutter/basket_105_low", "clutter/ceiling_112",
              "clutter/gap_table_shelf", "l1", MIX]


def _situation(s):
    return situations.load(s) if isinstance(s, str) else s


def _id(s):
    return "plain" if s is None else (s if isinstance(s, str) else s.name)


def model_differences(a, b) -> list:
    """Names of the fields of the MjModels `a` and `b` that differ: every array (NaN equal to NaN),
    size, the names buffer and the opt / vis / stat structs, recursively."""
    out = []

    def compare(x, y, where, depth=0):
        for k in dir(x):
            if k.startswith("_"):
                continue
            try:
                u = getattr(x, k)
            except Exception:  # a field this build of MuJoCo cannot read
                continue
            if callable(u):
                continue
            v = getattr(y, k)
            if isinstance(u, np.ndarray):
                if u.shape != v.shape or not np.array_equal(u, v, equal_nan=u.dtype.kind in "fc"):
                    out.append(where + k)
            elif isinstance(u, (int, float, str, bytes)):
                if u != v:
                    out.append(where + k)
            elif depth < 2 and k in ("opt", "vis", "stat", "global_", "quality", "headlight", "map",
                                     "scale", "rgba"):
                compare(u, v, f"{where}{k}.", depth + 1)

    compare(a, b, "")
    return out


def _names(m, obj, n):
    return [mujoco.mj_id2name(m, obj, i) for i in range(n)]


def assert_same_scene(new, ref):
    """`new` and `ref` (:class:`throwing.model.Model`) are the same scene: the parts a reader checks
    first (with readable messages), then every field of the compiled models."""
    a, b = new.model, ref.model
    sizes = ("nbody", "ngeom", "npair", "nsensor", "nmat", "ntex", "njnt", "nu", "nsensordata", "nnames")
    assert {k: getattr(a, k) for k in sizes} == {k: getattr(b, k) for k in sizes}
    G = mujoco.mjtObj
    assert _names(a, G.mjOBJ_GEOM, a.ngeom) == _names(b, G.mjOBJ_GEOM, b.ngeom)
    assert _names(a, G.mjOBJ_BODY, a.nbody) == _names(b, G.mjOBJ_BODY, b.nbody)
    assert _names(a, G.mjOBJ_MATERIAL, a.nmat) == _names(b, G.mjOBJ_MATERIAL, b.nmat)
    assert _names(a, G.mjOBJ_SENSOR, a.nsensor) == _names(b, G.mjOBJ_SENSOR, b.nsensor)
    assert _names(a, G.mjOBJ_PAIR, a.npair) == _names(b, G.mjOBJ_PAIR, b.npair)
    for f in ("geom_size", "geom_pos", "geom_quat", "geom_type", "geom_bodyid", "geom_matid", "geom_group",
              "geom_contype", "geom_conaffinity", "mat_rgba"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    for f in ("pair_geom1", "pair_geom2", "pair_margin", "pair_gap", "pair_dim", "pair_solref", "pair_solimp",
              "pair_friction", "pair_solreffriction"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    for f in ("sensor_type", "sensor_objtype", "sensor_objid", "sensor_reftype", "sensor_refid", "sensor_intprm",
              "sensor_dim", "sensor_adr"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert model_differences(a, b) == []
    for f in ("arm_qpos", "arm_dof", "ball_qpos", "ball_dof", "sensor_torque"):
        np.testing.assert_array_equal(getattr(new, f), getattr(ref, f))
    for f in ("sensor_bowl", "sensor_arm", "sensor_ball_solid", "sensor_arm_solid", "solids", "robot",
              "bowl_body", "camera"):
        assert getattr(new, f) == getattr(ref, f), f


# ------------------------------------------------------------------ the files: trees, the models of the text
#: models/*.xml of the default spec as throwing.model printed them line by line, before it built trees.
TEXT_FILES = Path(__file__).parent / "models_as_text"
FILES = [model.ARM_FILE, model.SERVO_ARM_FILE, model.SCENE_FILE]


@pytest.mark.parametrize("name", FILES)
def test_the_files_compile_to_the_models_of_the_text(name):
    """Each file written from its dm_control tree compiles to the model of the former text: the
    sizes, bodies, joints, geoms, actuators and options a reader checks first, then every field."""
    old = mujoco.MjModel.from_xml_path(str(TEXT_FILES / name))
    new = mujoco.MjModel.from_xml_path(str(model.MODELS_DIR / name))
    sizes = ("nq", "nv", "nu", "nbody", "njnt", "ngeom", "nsite", "nmat", "ntex", "nnames")
    assert {k: getattr(new, k) for k in sizes} == {k: getattr(old, k) for k in sizes}
    for f in ("body_pos", "body_quat", "body_mass", "body_inertia", "body_ipos", "jnt_range", "jnt_axis",
              "dof_armature", "dof_damping", "dof_frictionloss", "geom_type", "geom_size", "geom_pos",
              "geom_quat", "geom_contype", "geom_conaffinity", "geom_friction", "geom_solref", "geom_solimp",
              "actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "actuator_forcelimited"):
        np.testing.assert_array_equal(getattr(new, f), getattr(old, f), err_msg=f)
    assert (new.opt.timestep, *new.opt.gravity) == (old.opt.timestep, *old.opt.gravity)
    assert model_differences(new, old) == []


def _composed(folder: Path, robot: str):
    """The base scene dm_control composes from the files in `folder` (unchecked), as a :class:`model.Model`."""
    arm = ET.tostring(ET.parse(folder / model.ROBOT_FILES[robot]).getroot(), encoding="unicode")
    scene = model._without_include(ET.parse(folder / model.SCENE_FILE).getroot())
    composed, _ = model._compose(S, arm, scene, folder)
    xml = composed.to_xml_string()
    return model._indexed(mujoco.MjModel.from_xml_string(xml), S, robot, xml, [])


@pytest.mark.parametrize("robot", model.ROBOTS)
def test_the_base_scene_of_the_files_is_that_of_the_text(robot):
    """dm_control composes the same base scene (its very XML text) from the new files as from the text."""
    new, old = _composed(model.MODELS_DIR, robot), _composed(TEXT_FILES, robot)
    assert new.xml == old.xml
    assert_same_scene(model.build(S, robot=robot), old)


def test_a_generated_spec_follows_the_spec():
    """Another spec (model_dir=None, generated in memory): the trees keep following the spec."""
    other = S.replace(link_lengths=(0.3, 0.25, 0.2), ball_spin=not S.ball_spin)
    M = model.build(other, model_dir=None)
    assert M.model.body_pos[M.bowl_body][0] == 0.2 and M.model.nq == model.build(S).model.nq - 1
    root = ET.fromstring(model.arm_xml(other, "servo"))
    joints = root.find("worldbody").iter("joint")
    assert [float(j.get("armature")) for j in joints] == list(other.servo_armature)


def test_simulations_of_the_files_and_the_text_are_identical(valid_motions, monkeypatch):
    th, w = valid_motions[0][:8], valid_motions[1][:8]
    out = {}
    for name, M in (("files", model.build(S)), ("text", _composed(TEXT_FILES, "ideal"))):
        monkeypatch.setattr(mb, "get_model", lambda *a, M=M, **k: M)
        out[name] = mb.simulate(th, w, S, threads=1)
    for k, v in out["text"].items():
        assert np.array_equal(out["files"][k], v, equal_nan=isinstance(v, np.ndarray) and v.dtype.kind == "f"), k


# ------------------------------------------------------------------ the same model as dm_control's
@pytest.mark.parametrize("s", SITUATIONS, ids=_id)
def test_build_is_the_dm_control_composition(s):
    s = _situation(s)
    assert_same_scene(model.build(S, situation=s), model._build_mjcf(S, situation=s))


def test_the_servo_arm_and_a_generated_spec_too():
    """The servo robot (arm_servo.xml) and a spec generated in memory (model_dir=None: other link
    lengths, so other reachable solids and pairs)."""
    assert_same_scene(model.build(S, situation=MIX, robot="servo"),
                      model._build_mjcf(S, situation=MIX, robot="servo"))
    other = S.replace(link_lengths=(0.3, 0.25, 0.2))
    for s in (None, MIX, situations.load("clutter/fence_double")):
        assert_same_scene(model.build(other, situation=s, model_dir=None),
                          model._build_mjcf(other, situation=s, model_dir=None))


def test_situation_parts_and_xml():
    """What the situation adds is there (solids, pairs, sensors, materials between the scene's and the
    robot's), and Model.xml compiles to the very model."""
    M = model.build(S, situation=MIX)
    m = M.model
    plain = model.build(S).model
    assert [n for n, _ in M.solids] == ["obstacle0", "obstacle1", "basket_near", "basket_far", "ceiling"]
    assert m.ngeom == plain.ngeom + 3 + 5 and m.nsensor == plain.nsensor + 2 and m.npair > plain.npair + 5
    mats = _names(m, mujoco.mjtObj.mjOBJ_MATERIAL, m.nmat)
    assert mats.index("constraint") < mats.index("solid_obstacle") < mats.index(f"{model.PREFIX}link")
    assert M.sensor_ball_solid >= 0 and M.sensor_arm_solid >= 0
    assert model_differences(mujoco.MjModel.from_xml_string(M.xml), m) == []
    assert model_differences(mujoco.MjModel.from_xml_string(model.build(S).xml), plain) == []


def test_models_are_the_callers_own():
    a, b = model.build(S), model.build(S)
    assert a.model is not b.model
    a.model.geom_size[0, 2] = 123.0
    assert model.build(S).model.geom_size[0, 2] != 123.0


def test_a_new_room_composes_nothing(monkeypatch):
    """Once the base scene is made, new situations are MjSpec edits: dm_control is not asked again."""
    model.build(S, situation=MIX)

    def no(*a, **k):
        raise AssertionError("composed again")

    monkeypatch.setattr(model, "_compose", no)
    for s in SITUATIONS[1:]:
        assert model.build(S, situation=_situation(s)).model.nbody >= model.build(S).model.nbody


# ------------------------------------------------------------------ bit-identical simulations
def test_simulations_are_bit_identical(valid_motions, monkeypatch):
    s = situations.load("clutter/fence_double")
    th, w = valid_motions
    th, w = th[:24], w[:24]
    new = model.build(S, situation=s, model_dir=model.model_dir_for(S))
    ref = model._build_mjcf(S, situation=s, model_dir=model.model_dir_for(S))
    out = {}
    for name, M in (("new", new), ("ref", ref)):
        monkeypatch.setattr(mb, "get_model", lambda *a, M=M, **k: M)
        out[name] = mb.simulate(th, w, S, situation=s, threads=1)
    assert out["new"].keys() == out["ref"].keys()
    for k, v in out["ref"].items():
        u = out["new"][k]
        if isinstance(v, np.ndarray):
            assert u.dtype == v.dtype and np.array_equal(u, v, equal_nan=v.dtype.kind == "f"), k
        else:
            assert u == v, k
    # the fences matter to these throws (else the check says little)
    assert out["ref"]["ball_obstacle_contact"].any()


# ------------------------------------------------------------------ the cache folder
@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache folder and no base scenes in memory."""
    monkeypatch.setenv("THROWING_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(model, "_BASES", {})
    return tmp_path / "cache"


def test_cache_file_written_read_and_repaired(cache, monkeypatch):
    ref = model.build(S, situation=MIX)
    files = list(cache.glob("mujoco-scene-*.xml"))
    assert len(files) == 1
    text = files[0].read_text()
    assert text.startswith("<!-- throwing base scene ") and "<mujoco" in text
    # read back without composing
    monkeypatch.setattr(model, "_BASES", {})
    real = model._compose
    monkeypatch.setattr(model, "_compose", lambda *a, **k: pytest.fail("composed despite the cache"))
    assert_same_scene(model.build(S, situation=MIX), ref)
    # a damaged file (a changed number, a cut-off text, rubbish) is composed again and rewritten
    monkeypatch.setattr(model, "_compose", real)
    for bad in (text.replace('mass="0.02"', 'mass="0.03"'), text[: len(text) // 2], "\0\xff rubbish"):
        files[0].write_text(bad)
        monkeypatch.setattr(model, "_BASES", {})
        assert_same_scene(model.build(S, situation=MIX), ref)
        assert files[0].read_text() == text


def test_unwritable_or_disabled_cache_is_skipped(tmp_path, monkeypatch):
    ref = model.build(S, situation=MIX)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    for value in (str(blocker / "cache"), "off"):
        monkeypatch.setenv("THROWING_CACHE", value)
        monkeypatch.setattr(model, "_BASES", {})
        assert_same_scene(model.build(S, situation=MIX), ref)
    assert blocker.read_text() == "not a folder" and list(tmp_path.iterdir()) == [blocker]


def test_key_follows_the_inputs(tmp_path, monkeypatch):
    """Other files, robot, spec or generator code: another key (another cache file: a base scene found
    under a key was composed from files that matched the spec, so build checks them only on a miss);
    the same: the same key."""
    d = tmp_path / "models"
    model.write_model_files(S, d)
    k = model._inputs(S, d, "ideal").key
    assert k == model._inputs(S, d, "ideal").key == model._inputs(S, model.MODELS_DIR, "ideal").key
    assert k != model._inputs(S, d, "servo").key
    assert k != model._inputs(S, None, "ideal").key
    assert model._inputs(S, None, "ideal").key != model._inputs(S.replace(ball_mass=0.03), None, "ideal").key
    monkeypatch.setattr(model, "_generator_version", lambda: "other code")
    assert k != model._inputs(S, d, "ideal").key


def test_cold_process_with_a_cache_does_not_import_dm_control(tmp_path):
    code = textwrap.dedent("""
        import sys
        from throwing import model, situation
        model.build()
        model.build(situation=situation.load("clutter/fence_double"))
        print("dm_control" in sys.modules)
    """)
    env = {**os.environ, "THROWING_CACHE": str(tmp_path), "MUJOCO_GL": "osmesa"}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
            for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], runs[0].stderr + runs[1].stderr
    assert [r.stdout.split()[-1] for r in runs] == ["True", "False"]  # composed once, then read
