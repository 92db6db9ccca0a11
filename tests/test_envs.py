"""The Gymnasium environments (throwing.envs): the checker, the reward, the vector env, seeding."""

import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode

import throwing.envs  # noqa: F401
from search import engine
from throwing import objective
from throwing import analytic
from throwing import objective as core_objective
from throwing.envs import throw as envs_throw
from throwing.errors import UserError
from throwing.situation import Situation, from_dict, load
from throwing.spec import DEFAULT_SPEC

ROOT = Path(__file__).resolve().parent.parent
SMALL = {"width": 96, "height": 64}


@pytest.fixture(scope="module")
def latent_generator():
    from training.generators import load_generator

    return load_generator(None)


def _check(env):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every checker warning fails the test
        check_env(env.unwrapped)


def test_check_env_throw():
    env = gym.make("throwing/Throw-v0", render_mode="rgb_array", **SMALL)
    _check(env)
    env.reset(seed=1)
    before = env.render()
    env.step(env.action_space.sample())
    after = env.render()
    assert before.shape == after.shape == (64, 96, 3) and before.dtype == np.uint8
    assert not np.array_equal(before, after)  # the sheet of the throw differs from the rest pose
    env.close()  # renderers are closed explicitly (an OpenGL context left to the exit cannot be)


def test_check_env_latent():
    env = gym.make("throwing/ThrowLatent-v0", render_mode="rgb_array", **SMALL)
    _check(env)
    env.close()


def test_module_prefix_make():
    env = gym.make("throwing.envs:throwing/Throw-v0")
    assert env.observation_space.shape == (len(envs_throw.OBS_FIELDS),)
    assert env.action_space.shape == (DEFAULT_SPEC.motion_dim,)


@pytest.mark.parametrize("situation", ["l1", "l2", "compare"])
def test_reward_is_minus_objective(situation):
    from throwing.cells import cell_situation

    env = gym.make("throwing/Throw-v0").unwrapped
    rng = np.random.default_rng(3)
    for _ in range(5):
        env.reset(seed=int(rng.integers(1000)), options={"situation": situation, "target": 1.05})
        a = rng.uniform(-0.3, 0.3, 33).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(a)
        th, w = env.decoder(a[None], None)
        sit = cell_situation(load(situation))  # an episode asks for its target: the cell's window
        ev = engine.Evaluator(sit, 1.05)
        total, terms, landing, valid, vterm = ev(th, w)
        direct, _ = objective.evaluate(th, w, sit, landing_x=landing, target=1.05)
        assert reward == pytest.approx(-total[0], rel=1e-12, abs=1e-12) == pytest.approx(-direct[0])
        assert terminated and not truncated
        assert info["valid"] == bool(valid[0]) and info["validity"] == pytest.approx(vterm[0])
        assert info["solved"] == (total[0] <= 0 and bool(valid[0]))
        assert sum(info["terms"].values()) == pytest.approx(info["objective"])
        if np.isfinite(landing[0]):
            assert info["landing_x"] == pytest.approx(landing[0]) and info["released"]


def test_action_map_and_observation_encoding():
    env = gym.make("throwing/Throw-v0").unwrapped
    th, w = env.decoder(np.stack([-np.ones(33), np.ones(33), 3 * np.ones(33)]), None)
    assert np.allclose(th[0], DEFAULT_SPEC.joint_min) and np.allclose(th[1], DEFAULT_SPEC.joint_max)
    assert np.allclose(th[2], th[1]) and np.allclose(w[2], w[1])  # clipped to the box
    assert np.allclose(w[0], DEFAULT_SPEC.weight_range[0]) and np.allclose(w[1], DEFAULT_SPEC.weight_range[1])
    assert np.allclose(env.decoder.encode(th[:2], w[:2]), [-np.ones(33), np.ones(33)])
    from throwing.cells import cell_situation

    for name in ("l1", "l2", "compare"):
        s = cell_situation(load(name))  # an episode asks for its target: the cell's window
        obs, _ = env.reset(options={"situation": name, "target": 0.9})
        t, back = envs_throw.decode_observation(obs)
        assert t == pytest.approx(0.9)
        for key in ("velocity_max", "floor_min_height", "behind_x_min", "front_x_max", "landing_tolerance"):
            a, b = getattr(s, key), getattr(back, key)
            assert (a is None) == (b is None), key
            if a is not None:
                assert np.allclose(a, b, atol=1e-6), key
        assert obs in env.observation_space


def test_bad_options_are_one_line_errors():
    env = gym.make("throwing/Throw-v0").unwrapped
    with pytest.raises(UserError, match="outside the target range"):
        env.reset(options={"target": 3.0})
    with pytest.raises(UserError, match="unknown reset option"):
        env.reset(options={"wall": 1})
    with pytest.raises(UserError, match="neither a built-in"):
        env.reset(options={"situation": "no_such"})
    with pytest.raises(UserError, match="outside the workspace"):  # the situation's own rule
        env.reset(options={"situation": Situation(front_x_max=50.0)})
    with pytest.raises(UserError, match="observation's bounds"):  # a well-formed situation the observation cannot hold
        env.reset(options={"situation": Situation(joint_angle_weight=1e4)})
    with pytest.raises(UserError, match="unknown backend"):
        gym.make("throwing/Throw-v0", backend="bullet")
    with pytest.raises(UserError, match="not a usable name or path"):  # too long for a path: not a raw OSError
        gym.make("throwing/Throw-v0", situations="x" * 5000)


def test_seeding_reproduces():
    def run(seed):
        env = gym.make("throwing/Throw-v0").unwrapped
        out = [env.reset(seed=seed)[0]]
        out += [env.reset()[0] for _ in range(5)]
        return np.array(out)

    assert np.array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))
    draws = run(11)
    assert len({float(o[0]) for o in draws}) == len(draws)  # the target is drawn
    v1 = gym.make_vec("throwing/Throw-v0", num_envs=8, vectorization_mode="vector_entry_point")
    v2 = gym.make_vec("throwing/Throw-v0", num_envs=8, vectorization_mode="vector_entry_point")
    a = v1.action_space.sample()
    assert data_equivalence(v1.reset(seed=3), v2.reset(seed=3), exact=True)
    assert data_equivalence(v1.step(a), v2.step(a), exact=True)


def _singles(env_id, n, seed, actions, steps, **kw):
    """Throw each action row through its own single env seeded seed + i (reset after each throw)."""
    out = []
    for i in range(n):
        env = gym.make(env_id, **kw).unwrapped
        obs, _ = env.reset(seed=seed + i)
        rows = []
        for s in range(steps):
            o, r, term, _, info = env.step(actions[s][i])
            nxt, _ = env.reset()
            rows.append((obs, o, r, term, info, nxt))
            obs = nxt
        out.append(rows)
    return out


@pytest.mark.parametrize("env_id", ["throwing/Throw-v0", "throwing/ThrowLatent-v0"])
def test_vector_equals_single_envs(env_id, latent_generator):
    n, seed, steps = 6, 40, 2
    latent = "Latent" in env_id
    kw = {"generator": latent_generator} if latent else {}
    # The action env is exact; the latent one up to the float rounding of the generator's batched
    # forward pass (one row at a time vs N rows at once; a hinge term near 0 may differ by ~1e-5).
    same = (lambda a, b: a == b) if not latent else (lambda a, b: a == pytest.approx(b, rel=1e-4, abs=1e-4))
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, (n,) + vec.single_action_space.shape).astype(np.float32) for _ in range(steps)]
    singles = _singles(env_id, n, seed, actions, steps, **kw)
    obs, _ = vec.reset(seed=seed)
    for s in range(steps):
        nxt, rewards, term, trunc, infos = vec.step(actions[s])
        final = infos["final_info"]
        for i in range(n):
            o0, o, r, t, info, o1 = singles[i][s]
            assert np.array_equal(obs[i], o0) and np.array_equal(infos["final_obs"][i], o)
            assert same(rewards[i], r) and term[i] and not trunc[i]
            for k in ("landing_x", "valid", "solved", "release_time", "objective", "validity", "target"):
                assert same(final[k][i], info[k]), k
            assert all(same(final["terms"][k][i], v) for k, v in info["terms"].items())
            assert np.array_equal(nxt[i], o1)
        obs = nxt
    if latent:
        return
    # ... and exactly what gymnasium's own SyncVectorEnv over the single envs returns
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kw)
    assert data_equivalence(vec.reset(seed=seed), sync.reset(seed=seed), exact=True)
    for s in range(steps):
        assert data_equivalence(vec.step(actions[s]), sync.step(actions[s]), exact=True)


def test_vector_next_step_autoreset():
    n = 4
    vec = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode="vector_entry_point",
                       autoreset_mode=AutoresetMode.NEXT_STEP)
    sync = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode="sync")
    a = vec.action_space.sample()
    assert data_equivalence(vec.reset(seed=2), sync.reset(seed=2), exact=True)
    for _ in range(3):  # throw, reset step (actions ignored), throw
        assert data_equivalence(vec.step(a), sync.step(a), exact=True)


def test_vector_reset_options_fix_contexts():
    n = 5
    vec = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode="vector_entry_point")
    t = np.linspace(0.85, 1.35, n)
    obs, info = vec.reset(seed=0, options={"target": t, "situation": ["l1", "l2", "l1", "compare", "l2"]})
    assert np.allclose(obs[:, 0], t) and list(info["situation"]) == ["l1", "l2", "l1", "compare", "l2"]
    with pytest.raises(UserError, match="needs 1 or 5"):
        vec.reset(options={"situation": ["l1", "l2"]})


def test_latent_env_throws_the_generators_motion(latent_generator):
    env = gym.make("throwing/ThrowLatent-v0", generator=latent_generator).unwrapped
    assert env.action_space.shape == (latent_generator.latent_dim,)
    env.reset(seed=0, options={"situation": "l1", "target": 1.1})
    z = np.random.default_rng(1).uniform(-1, 1, latent_generator.latent_dim).astype(np.float32)
    _, reward, _, _, info = env.step(z)
    th, w = latent_generator.generate(z[None].astype(np.float64), 1.1)
    total, *_ = engine.Evaluator(load("l1"), 1.1)(th, w)
    assert reward == pytest.approx(-total[0], rel=1e-12, abs=1e-12)


def test_mujoco_backend_step():
    env = gym.make("throwing/Throw-v0", backend="mujoco").unwrapped
    env.reset(seed=0, options={"situation": "compare", "target": 1.0})
    a = np.zeros(33, np.float32)
    _, reward, _, _, info = env.step(a)
    th, w = env.decoder(a[None], None)
    total, *_ = engine.Evaluator(load("compare"), 1.0, backend="mujoco")(th, w)
    assert reward == pytest.approx(-total[0])


# ---------------------------------------------------------------------------- clutter (issue 19)
#: Two boxes (one in the flight's way, one behind), a ceiling and a basket.
CLUTTER = {"name": "clutter2", "box": [{"x": [0.7, 0.8], "z": [0.0, 2.0]}, {"x": [-0.6, -0.4], "z": [0.0, 0.3]}],
           "ceiling_z": 1.4, "basket": {"x": [1.0, 1.3], "height": 0.2}}
#: Boxes and a ceiling, no basket (no landing term: the search's evaluator gives the same total).
BOXES = {"name": "boxes", "box": [{"x": [0.7, 0.8], "z": [0.0, 2.0]}], "ceiling_z": 1.6}


def _box_dict(i):
    return {"x": [0.5 + 0.3 * i, 0.6 + 0.3 * i], "z": [0.0, 0.2]}


def test_observation_layout_is_fixed():
    f = envs_throw.OBS_FIELDS
    assert envs_throw.OBS_BOXES == 4 and len(f) == 14 + 5 * envs_throw.OBS_BOXES + 6 == 40
    assert f[:2] == ("target", "joint_angle_weight") and f[13] == "landing_tolerance"  # layout 1 unchanged
    assert f[14:19] == ("has_box_0", "box_0_x0", "box_0_x1", "box_0_z0", "box_0_z1") and f[29] == "has_box_3"
    assert f[34:] == ("has_ceiling", "ceiling_z", "has_basket", "basket_x0", "basket_x1", "basket_height")
    env = gym.make("throwing/Throw-v0").unwrapped
    assert env.observation_space.shape == (40,)
    four = {"box": [_box_dict(i) for i in range(4)]}
    for sit in ("l1", "l2", "compare", "battery/box", CLUTTER, BOXES, four, {"ceiling_z": 2.0}):
        obs, _ = env.reset(seed=0, options={"situation": sit})
        assert obs.shape == (40,) and obs.dtype == np.float32 and obs in env.observation_space
    vec = gym.make_vec("throwing/Throw-v0", num_envs=3, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0, options={"situation": ["l1", CLUTTER, four]})
    assert obs.shape == (3, 40) and obs in vec.observation_space


def test_clutter_slots_hold_the_situation():
    at = envs_throw.OBS_INDEX
    env = gym.make("throwing/Throw-v0").unwrapped
    obs, _ = env.reset(options={"situation": CLUTTER, "target": 1.1})
    o = obs.astype(np.float64)
    assert o[at["has_box_0"]] == 1 and np.allclose(o[15:19], [0.7, 0.8, 0.0, 2.0])
    assert o[at["has_box_1"]] == 1 and np.allclose(o[20:24], [-0.6, -0.4, 0.0, 0.3])
    assert np.all(o[24:34] == 0)  # slots 2 and 3: flag off, values 0
    assert o[at["has_ceiling"]] == 1 and o[at["ceiling_z"]] == pytest.approx(1.4)
    assert o[at["has_basket"]] == 1 and np.allclose(o[37:40], [1.0, 1.3, 0.2])
    assert np.all(o[2:14:2] == 0) and o[1] == 10.0  # no flat limits; the default weight
    t, back = envs_throw.decode_observation(obs)
    sit = from_dict(CLUTTER)
    assert t == pytest.approx(1.1) and len(back.box) == 2
    assert np.allclose([b.as_tuple() for b in back.box], [b.as_tuple() for b in sit.box])
    assert back.ceiling_z == pytest.approx(1.4)
    assert np.allclose([back.basket.x0, back.basket.x1, back.basket.height], [1.0, 1.3, 0.2])
    obs, _ = env.reset(options={"situation": "l1"})  # no clutter: every clutter entry 0
    assert np.all(obs[14:] == 0)
    assert envs_throw.decode_observation(obs)[1].has_clutter is False
    assert np.array_equal(envs_throw.encode(1.1, CLUTTER), env.task.observe([1.1], [env.task.situation_index(CLUTTER)])[0])


def test_clutter_beyond_the_observation_is_refused():
    env = gym.make("throwing/Throw-v0").unwrapped
    with pytest.raises(UserError, match="has 5 boxes; .* at most OBS_BOXES = 4") as e:
        env.reset(options={"situation": {"box": [_box_dict(i) for i in range(5)]}})
    assert "\n" not in str(e.value)
    with pytest.raises(UserError, match="box.x0 = 20 m is outside the workspace"):
        gym.make("throwing/Throw-v0", situations=[{"name": "far", "box": [{"x": [20.0, 21.0], "z": [0.0, 1.0]}]}])
    with pytest.raises(UserError, match="ceiling_z' = 12 m is outside the workspace"):
        env.reset(options={"situation": {"ceiling_z": 12.0}})


def _direct(th, w, sit, target, sim):
    """objective.evaluate on a backend's result, no throw landing at x = 0 (the env's convention)."""
    rel = np.asarray(sim["released"], bool) & np.isfinite(sim["landing_x"])
    return core_objective.evaluate(th, w, sit, landing_x=np.where(rel, sim["landing_x"], 0.0), target=target,
                                   sim=sim)


def test_clutter_reward_is_minus_objective():
    sit, boxes = from_dict(CLUTTER), from_dict(BOXES)
    env = gym.make("throwing/Throw-v0", situations=[CLUTTER]).unwrapped  # drawn from the constructor's list
    rng = np.random.default_rng(5)
    hit = set()
    for i in range(12):
        obs, info = env.reset(seed=i)
        assert info["situation"] == "clutter2" and obs[envs_throw.OBS_INDEX["has_basket"]] == 1
        a = rng.uniform(-1, 1, 33).astype(np.float32)
        _, reward, _, _, info = env.step(a)
        th, w = env.decoder(a[None], None)
        total, terms = _direct(th, w, sit, float(obs[0]), analytic.simulate(th, w))
        assert np.isfinite(reward) and reward == pytest.approx(-total[0], rel=1e-12, abs=1e-12)
        assert set(terms) <= set(envs_throw.TERM_NAMES) and set(info["terms"]) == set(envs_throw.TERM_NAMES)
        for name, v in info["terms"].items():
            assert v == pytest.approx(terms[name][0] if name in terms else 0.0, rel=1e-12, abs=1e-12), name
        hit |= {k for k in ("box", "ball_box", "ceiling", "ball_ceiling", "basket") if info["terms"][k] > 0}
    assert {"box", "ball_box", "ceiling", "basket"} <= hit
    # ... and the search's evaluator gives the same total on a situation without a basket
    ev = engine.Evaluator(boxes, 1.0)
    for i in range(6):
        env.reset(options={"situation": BOXES, "target": 1.0})
        a = rng.uniform(-1, 1, 33).astype(np.float32)
        _, reward, _, _, info = env.step(a)
        total, terms, *_ = ev(*env.decoder(a[None], None))
        assert reward == pytest.approx(-total[0], rel=1e-12, abs=1e-12)
        assert all(info["terms"][k] == pytest.approx(v[0]) for k, v in terms.items())


def test_clutter_terms_use_the_backends_release_state():
    """The ball-flight terms come from the backend's own result (sim=), not a re-simulation."""
    sit = from_dict(BOXES)
    env = gym.make("throwing/Throw-v0", situations=[BOXES]).unwrapped

    def slower(th, w, spec):  # a "backend" whose ball leaves the bowl at 60 % of the speed
        sim = analytic.simulate(th, w, spec)
        sim["release_vel"] = 0.6 * sim["release_vel"]
        return sim

    env.task.simulate = slower
    rng = np.random.default_rng(2)
    differs = 0
    for _ in range(10):
        env.reset(seed=0, options={"target": 1.0})
        a = rng.uniform(-1, 1, 33).astype(np.float32)
        _, reward, _, _, info = env.step(a)
        th, w = env.decoder(a[None], None)
        total, terms = _direct(th, w, sit, 1.0, slower(th, w, DEFAULT_SPEC))
        plain, _ = _direct(th, w, sit, 1.0, analytic.simulate(th, w))
        assert reward == pytest.approx(-total[0], rel=1e-12, abs=1e-12)
        assert info["terms"]["ball_box"] == pytest.approx(terms["ball_box"][0])
        differs += total[0] != pytest.approx(plain[0])
    assert differs  # the perturbed release state did change some term


def test_vector_env_with_clutter_equals_single_envs():
    n, seed, steps = 5, 60, 2
    kw = {"situations": ["l1", CLUTTER, BOXES]}
    vec = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    rng = np.random.default_rng(1)
    actions = [rng.uniform(-1, 1, (n, 33)).astype(np.float32) for _ in range(steps)]
    singles = _singles("throwing/Throw-v0", n, seed, actions, steps, **kw)
    obs, _ = vec.reset(seed=seed)
    names = set()
    for s in range(steps):
        nxt, rewards, term, _, infos = vec.step(actions[s])
        final = infos["final_info"]
        assert set(final["terms"]) >= set(envs_throw.TERM_NAMES)
        names |= set(final["situation"])
        for i in range(n):
            o0, o, r, _, info, o1 = singles[i][s]
            assert np.array_equal(obs[i], o0) and rewards[i] == r and np.isfinite(r)
            assert all(final["terms"][k][i] == v for k, v in info["terms"].items())
        obs = nxt
    assert "clutter2" in names or "boxes" in names
    sync = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kw)
    assert data_equivalence(vec.reset(seed=seed), sync.reset(seed=seed), exact=True)
    assert data_equivalence(vec.step(actions[0]), sync.step(actions[0]), exact=True)


def test_mujoco_groups_clutter_situations(monkeypatch):
    """On MuJoCo each clutter situation is simulated with its solids (get_backend(situation=)) in a
    call of its own, the rest in one call; the results land in the right rows (a stand-in backend)."""
    calls = []

    def fake_get_backend(name, robot="ideal", situation=None):
        def simulate(th, w, spec):
            calls.append((None if situation is None else situation.name, len(th)))
            sim = analytic.simulate(th, w, spec)
            if situation is not None:  # as MuJoCo with geoms: contacts counted per motion
                sim["arm_obstacle_contacts"] = np.arange(len(th)) % 2
                sim["ball_obstacle_contact"] = np.zeros(len(th), bool)
            return sim
        return simulate

    n = 6
    kw = {"situations": ["l1", CLUTTER, BOXES]}
    ref = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    monkeypatch.setattr(envs_throw, "get_backend", fake_get_backend)
    vec = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    vec.unwrapped.task.backend = "mujoco"
    sits = ["boxes", "l1", "clutter2", "l2", "boxes", "l1"]
    opts = {"situation": [BOXES, "l1", CLUTTER, "l2", BOXES, "l1"], "target": 1.0}
    ref.reset(seed=0, options=opts)
    vec.reset(seed=0, options=opts)
    a = np.random.default_rng(4).uniform(-1, 1, (n, 33)).astype(np.float32)
    r0, r1 = ref.step(a)[1], vec.step(a)
    rewards, final = r1[1], r1[4]["final_info"]
    assert sorted(calls, key=str) == sorted([(None, 3), ("boxes", 2), ("clutter2", 1)], key=str)
    assert list(final["situation"]) == sits
    contacts = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0])  # rows 0 and 4 (boxes): 0, 1; row 2 (clutter2): 0
    assert np.array_equal(final["terms"]["contacts"], contacts)
    assert np.allclose(rewards, r0 - contacts, rtol=1e-12, atol=1e-12)


def test_check_env_clutter():
    _check(gym.make("throwing/Throw-v0", situations=[CLUTTER, "l2"]))


def test_mujoco_clutter_step():
    import inspect

    from throwing import mujoco_backend

    if "situation" not in inspect.signature(mujoco_backend.simulate).parameters:
        pytest.skip("the MuJoCo backend does not take a situation's solids yet")
    env = gym.make("throwing/Throw-v0", backend="mujoco").unwrapped
    env.reset(seed=0, options={"situation": BOXES, "target": 1.0})
    a = np.zeros(33, np.float32)
    _, reward, _, _, info = env.step(a)
    total, *_ = engine.Evaluator(from_dict(BOXES), 1.0, backend="mujoco")(*env.decoder(a[None], None))
    assert reward == pytest.approx(-total[0])


def test_example_runs():
    """examples/gymnasium_envs.py: pycma through Throw-v0 solves l1; random actions through the vector env."""
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "gymnasium_envs.py"), "--num-envs", "64",
                           "--steps", "2", "--max-updates", "30"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "l1 solved after" in proc.stdout and "valid throw True" in proc.stdout
    assert "2 steps x 64 envs" in proc.stdout
