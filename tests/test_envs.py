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
from search import engine, objective
from throwing.envs import throw as envs_throw
from throwing.errors import UserError
from throwing.situation import Situation, load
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


def test_check_env_latent():
    _check(gym.make("throwing/ThrowLatent-v0", render_mode="rgb_array", **SMALL))


def test_module_prefix_make():
    env = gym.make("throwing.envs:throwing/Throw-v0")
    assert env.observation_space.shape == (len(envs_throw.OBS_FIELDS),)
    assert env.action_space.shape == (DEFAULT_SPEC.motion_dim,)


@pytest.mark.parametrize("situation", ["l1", "l2", "compare"])
def test_reward_is_minus_objective(situation):
    env = gym.make("throwing/Throw-v0").unwrapped
    rng = np.random.default_rng(3)
    for _ in range(5):
        env.reset(seed=int(rng.integers(1000)), options={"situation": situation, "target": 1.05})
        a = rng.uniform(-0.3, 0.3, 33).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(a)
        th, w = env.decoder(a[None], None)
        sit = load(situation)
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
    for name in ("l1", "l2", "compare"):
        s = load(name)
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
    with pytest.raises(UserError, match="observation's bounds"):
        env.reset(options={"situation": Situation(front_x_max=50.0)})
    with pytest.raises(UserError, match="unknown backend"):
        gym.make("throwing/Throw-v0", backend="bullet")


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


def test_example_runs():
    """examples/gymnasium_envs.py: pycma through Throw-v0 solves l1; random actions through the vector env."""
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "gymnasium_envs.py"), "--num-envs", "64",
                           "--steps", "2", "--max-updates", "30"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "l1 solved after" in proc.stdout and "valid throw True" in proc.stdout
    assert "2 steps x 64 envs" in proc.stdout
