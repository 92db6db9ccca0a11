"""MuJoCo model, backend, cross-validation and rendering (fast: < 60 s)."""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # before mujoco is imported

import ctypes.util
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from throwing import analytic, kinematics, model, mujoco_backend as mb, samplers
from app.cli import main
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC as S

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def valid():
    th, w = samplers.sample_valid(40, seed=123)
    return th, w


@pytest.fixture(scope="module")
def motions_file(tmp_path_factory, valid):
    th, w = valid
    p = tmp_path_factory.mktemp("m") / "motions.npz"
    lx = analytic.simulate(th, w)["landing_x"]
    np.savez(p, theta_init=th, weights=w, landing_x=lx, target=lx)
    return p


def gl_missing():
    return os.environ.get("MUJOCO_GL") == "osmesa" and ctypes.util.find_library("OSMesa") is None


# ------------------------------------------------------------------ model vs spec
def test_model_files_match_spec():
    assert model.check_model_files(S) == []


def test_mjcf_numbers_are_the_specs():
    arm = ET.parse(model.MODELS_DIR / model.ARM_FILE).getroot()
    bodies = {b.get("name"): b for b in arm.iter("body")}
    assert float(bodies["link1"].get("pos").split()[2]) == S.shoulder_height
    assert float(bodies["link2"].get("pos").split()[0]) == S.link_lengths[0]
    assert float(bodies["link3"].get("pos").split()[0]) == S.link_lengths[1]
    assert float(bodies["bowl"].get("pos").split()[0]) == S.link_lengths[2]
    for i, j in enumerate(sorted((j for j in arm.iter("joint") if j.get("name")), key=lambda j: j.get("name"))):
        lo, hi = map(float, j.get("range").split())
        assert (lo, hi) == (S.joint_min[i], S.joint_max[i])
    scene = ET.parse(model.MODELS_DIR / model.SCENE_FILE).getroot()
    ball = [g for g in scene.iter("geom") if g.get("name") == "ball"][0]
    assert float(ball.get("size")) == S.ball_radius and float(ball.get("mass")) == S.ball_mass
    assert float(scene.find("option").get("timestep")) == S.mj_timestep


def test_kinematics_and_bowl_normal_agree():
    import mujoco

    M = model.build()
    d = mujoco.MjData(M.model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(S.joint_min, S.joint_max)
        d.qpos[M.arm_qpos] = q
        mujoco.mj_forward(M.model, d)
        tip = kinematics.points(q[None, :, None], S)[0, 2, :, 0]
        np.testing.assert_allclose(d.xpos[M.bowl_body][[0, 2]], tip, atol=1e-12)
        n = kinematics.bowl_normal(q[None, :, None], S)[0, :, 0]
        np.testing.assert_allclose(d.xmat[M.bowl_body].reshape(3, 3)[[0, 2], 2], n, atol=1e-12)


def test_generated_model_for_other_spec_compiles():
    M = model.build(S.replace(link_lengths=(0.3, 0.25, 0.2)), model_dir=None)
    assert M.model.nu == 3


# ------------------------------------------------------------------ bad MJCF
def test_missing_broken_mismatched_mjcf(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        model.build(S, model_dir=tmp_path)
    (tmp_path / "arm.xml").write_text("<mujoco><worldbody>")
    (tmp_path / "scene.xml").write_text((model.MODELS_DIR / "scene.xml").read_text())
    with pytest.raises(UserError, match="not valid XML"):
        model.build(S, model_dir=tmp_path)
    (tmp_path / "arm.xml").write_text(model.arm_xml(S).replace('range="', 'range="0.1 '))
    with pytest.raises(UserError, match="do not match"):
        model.build(S, model_dir=tmp_path)


# ------------------------------------------------------------------ physics
def test_ball_at_rest_stays_in_bowl():
    import mujoco

    # A pose whose bowl opening faces straight up: psi = sum(q) + offset = pi / 2.
    q = np.array([0.8, 1.0, math.pi / 2 - S.bowl_normal_offset - 1.8])
    assert S.joint_min[2] <= q[2] <= S.joint_max[2]
    M = model.build()
    m, d = M.model, mujoco.MjData(M.model)
    mujoco.mj_setState(m, d, mb.initial_states(M, q[None])[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d.ctrl[:] = q
    for _ in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    tip = d.xpos[M.bowl_body][[0, 2]]
    assert np.linalg.norm(d.qpos[M.ball_qpos] - tip) < 1e-3
    assert d.sensordata[M.sensor_bowl] > 0
    assert all(w.number == 0 for w in d.warning)


@pytest.mark.parametrize("robot, situation", [("ideal", None), ("servo", None),
                                              ("ideal", "wall")])
def test_state_layout_is_mujocos_full_physics_state(robot, situation):
    import mujoco
    from mujoco import rollout

    from throwing.situation import Box, Situation

    if situation == "wall":  # solids add geoms, pairs and sensors, not coordinates
        situation = Situation(name="wall", box=(Box(0.95, 1.0, 0.0, 0.5),), ceiling_z=1.95)
    M = mb.get_model(S, robot, situation)
    m, d = M.model, mujoco.MjData(M.model)
    L = mb.StateLayout.of(M)
    st = mujoco.mjtState
    full = st.mjSTATE_FULLPHYSICS
    # The full physics state holds its parts in mjtState's bit order: time, qpos and qvel (the lowest
    # bits) first, then the rest (act and, by MuJoCo's version, history, plastic and plugin state).
    first = st.mjSTATE_TIME | st.mjSTATE_QPOS | st.mjSTATE_QVEL
    assert int(full) & int(first) == int(first) and int(first) == 7
    assert L.size == mujoco.mj_stateSize(m, full)
    assert (L.time, L.qpos.start, L.qvel.start) == (0, 1, 1 + m.nq)
    assert (L.qpos.stop - L.qpos.start, L.qvel.stop - L.qvel.start) == (m.nq, m.nv)
    assert L.qvel.stop + mujoco.mj_stateSize(m, int(full) & ~int(first)) == L.size
    # Distinct values in the data land where the layout says (mj_getState writes what rollout returns).
    d.time = 7.25
    d.qpos[:] = 10 + np.arange(m.nq)
    d.qvel[:] = 100 + np.arange(m.nv)
    x = np.empty(L.size)
    mujoco.mj_getState(m, d, x, full)
    assert x[L.time] == d.time
    np.testing.assert_array_equal(x[L.qpos], d.qpos)
    np.testing.assert_array_equal(x[L.qvel], d.qvel)
    joint = lambda name: d.joint(name)  # noqa: E731 - named access, as dm_control's named.data
    np.testing.assert_array_equal(x[L.arm_q], [joint(f"{model.PREFIX}joint{i + 1}").qpos[0] for i in range(3)])
    np.testing.assert_array_equal(x[L.arm_qd], [joint(f"{model.PREFIX}joint{i + 1}").qvel[0] for i in range(3)])
    np.testing.assert_array_equal(x[L.ball_pos], [joint("ball_x").qpos[0], joint("ball_z").qpos[0]])
    np.testing.assert_array_equal(x[L.ball_vel], [joint("ball_x").qvel[0], joint("ball_z").qvel[0]])
    assert not L.ball_pos.flags.writeable
    # mujoco.rollout's states have the same length; its time is the layout's.
    s0 = mb.initial_states(M, np.array([[0.8, 1.0, -0.5]]))
    mujoco.mj_setState(m, d, s0[0], full)
    np.testing.assert_array_equal(d.qpos[M.arm_qpos], [0.8, 1.0, -0.5])
    runner = rollout.Rollout(nthread=0)
    try:
        out, _ = runner.rollout(m, d, s0, np.zeros((1, 3, m.nu)))
    finally:
        runner.close()
    assert out.shape == (1, 3, L.size)
    np.testing.assert_allclose(out[0, :, L.time], m.opt.timestep * np.arange(1, 4))


def test_simulate_fields_tracking_and_no_warnings(valid):
    th, w = valid
    r = mb.simulate(th, w)
    for key in analytic.RESULT_FIELDS + mb.EXTRA_FIELDS:
        assert key in r and len(r[key]) == len(th)
    assert r["mj_warnings"].sum() == 0
    assert not r["unstable"].any()
    assert r["track_rms"].max() < 1e-3 and r["track_max"].max() < 1e-3


def test_known_throws_land_where_analytic_says(valid):
    th, w = valid
    a = analytic.simulate(th, w)
    r = mb.simulate(th, w)
    both = a["released"] & r["released"]
    assert both.mean() > 0.9
    diff = np.abs(r["landing_x"] - a["landing_x"])[both]
    assert np.median(diff) < 0.02 and np.percentile(diff, 90) < 0.05
    # One known throw: the first motion of the fixture released by both.
    i = int(np.argmax(both))
    assert abs(r["landing_x"][i] - a["landing_x"][i]) < 0.03


def test_unstable_or_wild_motions_never_crash_the_batch(valid):
    th, w = valid
    wild = np.concatenate([w[:2], np.full((2, 3, S.n_primitives), 40.0)])
    r = mb.simulate(np.concatenate([th[:2], th[:2]]), wild)
    assert len(r["landing_x"]) == 4
    assert not r["valid"][2:].any() and not r["within_limits"][2:].any()
    assert r["within_limits"][:2].all()


# ------------------------------------------------------------------ rendering
@pytest.mark.skipif(gl_missing(), reason="libOSMesa not installed (apt-get install libosmesa6)")
def test_render_frame_not_blank():
    from throwing import render

    with render.Scene(width=320, height=180) as sc:
        img = sc.frame(np.array([0.5, 0.3, -0.4]), np.array([0.6, 1.3]))
    assert img.shape == (180, 320, 3) and img.std() > 5


@pytest.mark.skipif(gl_missing(), reason="libOSMesa not installed (apt-get install libosmesa6)")
def test_render_png_sheet(tmp_path, motions_file):
    from throwing import render

    out = tmp_path / "t.png"
    s = render.render(motions_file, out, index=0, backend="both", width=320, height=180,
                      situation={"front_x_max": 0.5, "floor_min_height": 0.2})
    import imageio.v3 as iio

    img = iio.imread(out)
    assert img.shape == (180, 640, 3) and img.std() > 5
    assert set(s["landing_x"]) == {"analytic", "mujoco"}


def test_render_bad_inputs_exit_2_nothing_written(tmp_path, motions_file, capsys):
    out = tmp_path / "x.png"
    assert main(["render", str(motions_file), "--index", "999", "--out", str(out)]) == 2
    assert "out of range" in capsys.readouterr().err
    assert main(["render", str(motions_file), "--out", str(tmp_path / "x.bmp")]) == 2
    assert main(["render", str(tmp_path / "none.npz"), "--out", str(out)]) == 2
    assert main(["render", str(motions_file), "--out", str(tmp_path / "no" / "x.png")]) == 2
    assert not any(tmp_path.iterdir())


def test_compare_cli_smoke(tmp_path, motions_file):
    d = tmp_path / "cmp"
    assert main(["compare", "--data", str(motions_file), "--n", "12", "--out-dir", str(d), "--json"]) == 0
    assert {p.name for p in d.iterdir()} == {"compare.json", "compare.png", "compare.npz"}
    assert main(["compare", "--n", "0", "--out-dir", str(tmp_path / "c2")]) == 2
    assert not (tmp_path / "c2").exists()


@pytest.mark.skipif(gl_missing(), reason="libOSMesa not installed (apt-get install libosmesa6)")
def test_render_cli_subprocess_gif(tmp_path, motions_file):
    out = tmp_path / "t.gif"
    env = dict(os.environ, MUJOCO_GL="osmesa")
    p = subprocess.run([sys.executable, "-m", "throwing", "render", str(motions_file), "--index", "1",
                        "--backend", "analytic", "--out", str(out)], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert out.stat().st_size > 1000
