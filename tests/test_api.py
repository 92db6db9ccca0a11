"""The Python API checks its arguments like the command line: every public function and constructor
(`analytic` and MuJoCo `simulate`, `search`, the generators and their registry, `TaskSpec`,
`Situation`, the Gymnasium environments) raises a one-line UserError naming the argument
(`conftest.refused`), no other exception type, no numpy warning (every test here runs with warnings
as errors), sizes bounded before anything is allocated."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import refused
from throwing import analytic
from throwing import situation as S
from throwing.errors import UserError, check_real_array
from throwing.spec import TaskSpec

pytestmark = pytest.mark.usefixtures("no_warnings")

TH = np.array([[0.5, 0.5, 0.5]])
W = np.zeros((1, 3, 10))
HUGE = 10**9  # rows of a broadcast view: nothing allocated until someone copies it


# ---------------------------------------------------------------- the shared array check
@pytest.mark.parametrize("value, words", [
    ([[0], [0, 0], []], "real numbers"),          # ragged: numpy's own ValueError before
    ([[0.5, 0.5], [0.5]], "real numbers"),
    (None, "None"),
    (np.zeros(3) + 1j, "complex"),
    (np.ones(3, bool), "bool"),
    (["a", "b"], "text"),
    ({"a": 1}, "real numbers"),
    (np.array([[1, 2, "3"]], dtype=object), "text"),  # numpy would make 3.0 of '3' (it was simulated)
    (np.array([1.0, b"2"], dtype=object), "text"),
    (np.array([1.0, True], dtype=object), "bool"),
])
def test_check_real_array_refuses_what_is_not_real_numbers(value, words):
    refused(lambda: check_real_array(value, "weights"), "weights", words)


def test_check_real_array_shapes_bounds_and_rows():
    assert check_real_array([[1, 2, 3]], "x", (None, 3)).dtype == np.float64
    refused(lambda: check_real_array(np.zeros(3), "x", (None, 3)), "x must have shape (N, 3), got (3,)")
    refused(lambda: check_real_array([np.inf], "x", finite=True), "x must be finite")
    refused(lambda: check_real_array([2.0], "x", within=(-1, 1)), "x must lie in [-1, 1], got 2")
    seen = []
    check_real_array(np.zeros((4, 3)), "x", (None, 3), rows=seen.append)
    assert seen == [4]


# ---------------------------------------------------------------- simulate, search, generate
def test_the_python_api_checks_its_arguments():
    import numpy as np

    from search import engine
    from throwing import analytic
    from training.generators import load_generator

    for a, b, words in [(np.zeros(3), np.zeros((1, 3, 10)), "shape"), (None, None, "real numbers"),
                        (np.zeros((2, 3)), np.zeros((1, 3, 10)), "2 and 1"),
                        (np.zeros((1, 3)) + 0j, np.zeros((1, 3, 10)), "real numbers")]:
        with pytest.raises(UserError, match=words):
            analytic.simulate(a, b)
    with pytest.raises(UserError, match="situation"):
        engine.search(3, 1.0, space="action")
    for bad in (float("inf"), float("nan")):
        with pytest.raises(UserError, match="max_updates"):
            engine.search("l1", 1.0, space="action", max_updates=bad)
    g = load_generator("cgan")
    with pytest.raises(UserError, match="finite"):
        g.generate(np.full((1, g.latent_dim), np.nan), 1.0)
    for t in (float("nan"), 100.0):
        with pytest.raises(UserError, match="target"):
            g.generate(np.zeros((1, g.latent_dim)), t)
    with pytest.raises(UserError, match="refine_steps"):
        load_generator("cgan", refine_steps=10**9)


@pytest.mark.parametrize("kw, words", [
    ({"threads": "4"}, ("threads", "integer")),
    ({"threads": 0}, ("threads", "positive")),
    ({"threads": -1}, ("threads", "positive")),
    ({"threads": 10**9}, ("threads", "<=")),
    ({"threads": 2.0}, ("threads", "integer")),
    ({"spec": None}, ("spec", "TaskSpec")),
])
def test_analytic_simulate_checks_threads_and_spec(kw, words):
    refused(lambda: analytic.simulate(TH, W, **kw), *words)
    assert analytic.simulate(TH, W, threads=1)["valid"].shape == (1,)


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
@pytest.mark.parametrize("th, w, words", [
    (np.full((1, 3), np.inf), W, ("theta_init", "finite")),
    (np.full((1, 3), np.nan), W, ("theta_init", "finite")),
    (np.zeros(3), W, ("theta_init", "shape")),
    (TH, np.zeros((3, 10)), ("weights", "shape")),
    (None, W, ("theta_init", "real numbers")),
    (TH, None, ("weights", "real numbers")),
    (np.zeros((2, 3)), W, ("2 and 1",)),
    (TH + 0j, W, ("theta_init", "complex")),
    (TH, W + 0j, ("weights", "complex")),
    (TH > 0, W, ("theta_init", "bool")),
    ([[0.5, 0.5, 0.5]], [[0], [0, 0], []], ("weights", "real numbers")),
    (np.broadcast_to(TH[0], (HUGE, 3)), np.broadcast_to(W[0], (HUGE, 3, 10)), ("1,000,000,000 motions", "memory")),
])
def test_simulate_checks_its_arrays_on_both_backends(backend, th, w, words):
    if backend == "mujoco":
        pytest.importorskip("mujoco")
    from throwing.backends import get_backend

    refused(lambda: get_backend(backend)(th, w), *words)


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_large_finite_motions_simulate_quietly(backend):
    """Finite, however far outside the joint limits (up to 1e308): no valid throw, and no numpy warning."""
    if backend == "mujoco":
        pytest.importorskip("mujoco")
    from throwing.backends import get_backend

    rng = np.random.default_rng(0)
    for v in (1e6, 1e100, 1e308):
        th, w = v * rng.uniform(-1, 1, (4, 3)), v * rng.uniform(-1, 1, (4, 3, 10))
        r = get_backend(backend)(th, w, trajectories=True)
        assert not r["valid"].any()


def test_mujoco_simulate_checks_threads():
    pytest.importorskip("mujoco")
    from throwing import mujoco_backend

    for bad in (0, "2", 10**9):
        refused(lambda: mujoco_backend.simulate(TH, W, threads=bad), "threads")


def test_mujoco_variation_must_be_a_variation():
    pytest.importorskip("mujoco")
    from throwing import mujoco_backend

    refused(lambda: mujoco_backend.simulate(TH, W, variation="x"), "variation", "Variation")


def test_tensors_that_require_grad_are_taken_as_their_values():
    torch = pytest.importorskip("torch")
    from throwing import analytic

    th = torch.zeros(2, 3, requires_grad=True)
    w = torch.zeros(2, 3, 10, requires_grad=True)
    r = analytic.simulate(th, w)
    ref = analytic.simulate(np.zeros((2, 3)), np.zeros((2, 3, 10)))
    np.testing.assert_array_equal(r["valid"], ref["valid"])


@pytest.mark.parametrize("target, words", [
    (np.array([1.0, 1.1]), "number"), ("1.0", "number"), (None, "number"), (float("nan"), "finite"),
])
def test_search_target_is_one_number(target, words):
    from search import engine

    refused(lambda: engine.search("l1", target, space="action", max_updates=1, popsize=4), "target", words)


@pytest.mark.parametrize("kw, words", [
    ({"generator": "x"}, ("generator",)),
    ({"generator": 5}, ("generator",)),
    ({"spec": "x", "space": "action"}, ("spec", "TaskSpec")),
    ({"progress": 5, "space": "action"}, ("progress", "callable")),
    ({"deadline": "x", "space": "action"}, ("deadline", "number")),
    ({"deadline": float("nan"), "space": "action"}, ("deadline", "finite")),
    ({"space": ["action"]}, ("space",)),
    ({"method": None}, ("method",)),
])
def test_search_names_its_bad_argument(kw, words):
    from search import engine

    refused(lambda: engine.search("l1", 1.0, max_updates=1, popsize=4, **kw), *words)


# ---------------------------------------------------------------- generators and their registry
@pytest.fixture(scope="module")
def gen():
    from training.generators import load_generator

    return load_generator("cgan")


def test_generate_checks_batch_size_z_and_target(gen):
    z = np.zeros((2, gen.latent_dim))
    for bad, words in ((-1, "positive"), (0, "positive"), (1.5, "integer"), ("8", "integer")):
        refused(lambda: gen.generate(z, 1.0, batch_size=bad), "batch_size", words)
    refused(lambda: gen.generate(z + 0j, 1.0), "z", "complex")
    refused(lambda: gen.generate(np.full((1, gen.latent_dim), 50.0), 1.0), "z must lie in [-1, 1]")
    refused(lambda: gen.generate(-z - 1.5, 1.0), "z must lie in [-1, 1]")
    refused(lambda: gen.generate(np.broadcast_to(z[0], (HUGE, gen.latent_dim)), 1.0), "1,000,000,000", "memory")
    refused(lambda: gen.generate(None, 1.0), "z", "real numbers")
    refused(lambda: gen.generate(z, 1.0 + 0j), "target", "complex")
    refused(lambda: gen.generate(z, [1.0, 1.1, 1.2]), "target", "(2,)")
    th, w = gen.generate(np.ones((3, gen.latent_dim)), 1.0, batch_size=1)  # the bounds themselves are fine
    assert th.shape == (3, 3) and w.shape == (3, 3, 10)


def test_generator_replace_checks_its_options(gen):
    for bad in (None, "", 5, "a\nb"):
        refused(lambda: gen.replace(name=bad), "name")
    refused(lambda: gen.replace(bogus=1), "unknown options", "bogus")
    assert gen.replace(name="other").name == "other"


@pytest.fixture
def families(monkeypatch):
    from training import generators

    copy = dict(generators.FAMILIES)  # the registry's own and the name it is imported under
    monkeypatch.setattr(generators.registry, "FAMILIES", copy)
    monkeypatch.setattr(generators, "FAMILIES", copy)
    return generators


@pytest.mark.parametrize("family, entry, words", [
    ("x", None, ("entry point", "module:function")),
    ("x", 5, ("entry point", "module:function")),
    ("x", " : ", ("entry point", "module:function")),
    ("x", "a b:c", ("entry point", "module:function")),
    ("x", "a:b.c", ("entry point", "module:function")),
    ("x", "1a:b", ("entry point", "module:function")),
    ("", "a:b", ("family",)),
    (5, "a:b", ("family",)),
    (None, "a:b", ("family",)),
    ("a/b", "a:b", ("family",)),
    ("x" * 65, "a:b", ("family",)),
])
def test_register_family_checks_both_arguments(families, family, entry, words):
    msg = refused(lambda: families.register_family(family, entry), *words)
    if words == ("family",):
        assert "entry point" not in msg
    assert family not in families.FAMILIES if isinstance(family, str) else True
    with pytest.raises(ValueError):  # a ValueError too, as Python's own bad arguments
        families.register_family(family, entry)


def test_a_registered_family_that_does_not_load_names_it(families):
    families.register_family("gone", "no_such_module_here.loader:from_checkpoint")
    families.register_family("noattr", "training.flow:no_such_loader")
    families.register_family("notcallable", "training.generators:DEFAULT_NAME")
    families.register_family("dotted", "training.flow:from_checkpoint")
    assert families.family_loader("dotted") is families.family_loader("flow")
    obj = families.load_checkpoint_dict(families.resolve_checkpoint("flow"))
    for fam, words in (("gone", "no_such_module_here"), ("noattr", "no_such_loader"), ("notcallable", "callable")):
        refused(lambda: families.family_loader(fam), fam, words)
        refused(lambda: families.from_dict({**obj, "family": fam}, "p"), fam, words)
    refused(lambda: families.family_loader(["flow"]), "unknown generator family")


def test_from_dict_checks_what_it_is_given(families):
    obj = families.load_checkpoint_dict(families.resolve_checkpoint("flow"))
    for bad in ([1, 2], None, "x"):
        refused(lambda: families.from_dict(bad, "p"), "checkpoint p", "not a throwing generator checkpoint")
    refused(lambda: families.from_dict({**obj, "kind": "throwing-motions"}, "p"), "checkpoint p", "kind")
    refused(lambda: families.from_dict({**obj, "target_range": [2.0, 1.0]}, "p"), "target_range")
    refused(lambda: families.from_dict({**obj, "family": ["flow"]}, "p"), "unknown family")
    refused(lambda: families.from_dict(obj, "p", spec="x"), "spec", "TaskSpec")
    refused(lambda: families.from_dict(obj, "p", families=5), "families")
    refused(lambda: families.from_dict(obj, "p", families="cwgan-gp"), "allowed here: cwgan-gp")
    assert families.from_dict(obj, "p", families="flow").family == "flow"  # a str is one family
    refused(lambda: families.from_dict(obj, "p", name=""), "name")


@pytest.mark.parametrize("kw, words", [({"spec": "x"}, ("spec", "TaskSpec")), ({"families": 5}, ("families",)),
                                       ({"checkpoint": 5}, ("checkpoint",)), ({"families": [1]}, ("families",))])
def test_load_generator_names_its_bad_argument(kw, words):
    from training.generators import load_generator

    refused(lambda: load_generator(**kw), *words)


def test_load_generator_takes_one_family_as_a_string():
    from training.generators import load_generator

    assert load_generator("flow", families="flow").family == "flow"
    refused(lambda: load_generator("flow", families="cwgan-gp"), "allowed here: cwgan-gp")


def test_a_checkpoint_name_too_long_is_one_line():
    from training.generators import load_generator

    with pytest.raises(UserError, match="too long"):
        load_generator("a" * 5000)


# ---------------------------------------------------------------- constructors: TaskSpec and Situation
@pytest.mark.parametrize("kw, words", [({"dt": 0}, "dt"), ({"dt": -0.005}, "dt"), ({"duration": 1e9}, "duration"),
                                       ({"n_primitives": 0}, "n_primitives"), ({"gravity": 0.0}, "gravity"),
                                       ({"gravity": float("nan")}, "gravity"), ({"link_lengths": (0.3, -0.3, 0.18)}, "link")])
def test_a_task_spec_is_checked(kw, words):
    with pytest.raises(UserError, match=words):
        TaskSpec(**kw)


@pytest.mark.parametrize("kw, words", [
    ({"bowl_segments": 0}, "bowl_segments"), ({"bowl_segments": -2}, "bowl_segments"),
    ({"bowl_segments": 2.5}, "bowl_segments"), ({"target_range": (1.0,)}, "target_range"),
    ({"target_range": (1.4, 0.8)}, "target_range"), ({"joint_min": (2, 2, 2)}, "joint_min must lie below joint_max"),
    ({"joint_max": (1.0, 1.0)}, "joint_max must be 3"), ({"velocity_min": (5.0, 5.0, 5.0)}, "velocity_min"),
    ({"weight_range": (0.6, -0.6)}, "weight_range"), ({"weight_range": 0.6}, "weight_range"),
    ({"gravity": 10 ** 400}, "gravity"), ({"joint_min": (10 ** 5000, 0, 0)}, "joint_min"),
    ({"contact_solref": (0.005,)}, "contact_solref"),
])
def test_a_task_spec_refuses_what_the_simulators_cannot_take(kw, words):
    """Accepted before, these failed later (ZeroDivisionError in the MuJoCo bowl, "not enough values to
    unpack", an empty joint range) or raised a raw OverflowError: now one line naming the field."""
    with pytest.raises(UserError, match=words) as e:
        TaskSpec(**kw)
    assert "\n" not in str(e.value) and len(str(e.value)) < 300
    assert TaskSpec(joint_min=[-0.5, -0.5, -1.0]).joint_min == (-0.5, -0.5, -1.0)  # a list is its tuple


def test_a_situation_built_directly_is_checked():
    for kw, words in (({"name": "../../etc"}, "name"), ({"landing_tolerance": -5}, "landing_tolerance"),
                      ({"joint_angle_weight": -1.0}, "joint_angle_weight"), ({"velocity_max": (1.0, 0.0, 1.0)}, "velocity"),
                      ({"target_role": "maybe"}, "target_role"), ({"floor_min_height": float("nan")}, "finite"),
                      ({"box": ((0.5, 0.4, 0.0, 1.0),)}, "at least"), ({"name": 3}, "string")):
        with pytest.raises(UserError, match=words):
            S.Situation(**kw)
    with pytest.raises(UserError, match="box"):
        S.Box(0.0, 1.0, 0.0, math.inf)
    with pytest.raises(UserError, match="basket"):
        S.Basket(1.0, 1.0, 0.1)
    assert S.Situation(box=(S.Box(0.5, 0.6, 0.0, 0.5),)).box[0].x1 == 0.6


@pytest.mark.parametrize("kw, words", [
    ({"box": "abc"}, "key 'box'"), ({"box": ("abc",)}, r"box\[0\]"), ({"basket": "abc"}, "key 'basket'"),
    ({"targets": (5.0,)}, "target range"), ({"targets": ()}, "targets"), ({"ceiling_z": 0.0}, "not above the shoulder"),
    ({"ceiling_z": 10 ** 5000}, "ceiling_z"), ({"description": "\ud800"}, "description"),
    ({"box": ({"x": [-0.1, 0.1], "z": [0.5, 1.0]},)}, "contains the shoulder"),
    ({"box": (S.Box(0.5, 0.6, -0.5, -0.1),)}, "below the floor"), ({"basket": S.Basket(1.05, 1.07, 0.2)}, "no room"),
    ({"basket": {"x": [1.0, 1.2], "height": 0.1}, "landing_tolerance": 0.03}, "replaces landing_tolerance"),
    ({"target_role": "condition", "landing_tolerance": 0.03}, "has no landing window"),
])
def test_a_situation_built_directly_keeps_the_file_readers_rules(kw, words):
    """The constructor applies the rules of from_dict (one check, :func:`throwing.situation._check`): what
    it accepts, its own TOML reads back; what it refuses is one line naming the field, also through
    from_dict (each was accepted, or a raw TypeError, before)."""
    with pytest.raises(UserError, match=words) as e:
        S.Situation(**kw)
    assert "\n" not in str(e.value)
    if not any(isinstance(v, (S.Box, S.Basket)) or isinstance(v, tuple) and v and isinstance(v[0], S.Box)
               for v in kw.values()):  # the same keys as a file's: refused there too, naming the key
        body = {k: list(v) if isinstance(v, tuple) else v for k, v in kw.items()}
        with pytest.raises(UserError, match=sorted(kw)[0]) as e:
            S.from_dict(body, where="t")
        assert str(e.value).startswith("t")


def test_what_a_situation_accepts_its_toml_reads_back():
    """Every shape the constructor takes (lists, tables, 4 numbers, ints) is stored as from_dict stores it."""
    basket = S.Situation(name="b", description="ünïcode ✓", basket={"x": [1.0, 1.12], "height": 0.1},
                         ceiling_z=2, targets=[1.0, 1.1], box=[(0.3, 0.4, 0.0, 0.2)], velocity_max=[3, 3, 3])
    for s in (basket, S.Situation(landing_tolerance=0.05, floor_min_height=0.1), S.load("l1"), S.load("l2")):
        assert S.from_dict(S.parse_toml(s.to_toml())) == s == S.Situation(**s.to_dict())
    assert basket.box == (S.Box(0.3, 0.4, 0.0, 0.2),) and basket.targets == (1.0, 1.1) and basket.ceiling_z == 2.0
    # one [box] table, as a file may hold it (a raw error before)
    assert S.Situation(box={"x": [0.3, 0.4], "z": [0, 0.2]}).box == basket.box


# ---------------------------------------------------------------- Gymnasium environments
@pytest.fixture(scope="module")
def env():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    e = gym.make("throwing/Throw-v0")
    yield e
    e.close()


def test_the_env_checks_actions_and_sizes():
    import gymnasium as gym
    import numpy as np

    import throwing.envs  # noqa: F401

    env = gym.make("throwing/Throw-v0")
    env.reset(seed=0)
    for a, words in [(np.zeros((2, 33)), "shape"), (np.full(33, np.nan), "finite"), (np.zeros(33) + 0j, "real")]:
        with pytest.raises(UserError, match=words):
            env.step(a)
    with pytest.raises(UserError, match="num_envs"):
        gym.make_vec("throwing/Throw-v0", num_envs=10**12, vectorization_mode="vector_entry_point")
    env.close()


@pytest.mark.parametrize("options, words", [
    ({"target": "x"}, ("target", "number")),
    ({"target": [1, 1.1]}, ("target", "number")),
    ({"target": None}, ("target", "number")),
    ({"target": float("inf")}, ("target", "finite")),
    ({"target": 5.0}, ("target", "outside")),
    ([1], ("options", "dict")),
    ("target", ("options", "dict")),
])
def test_env_reset_checks_its_options(env, options, words):
    refused(lambda: env.reset(seed=0, options=options), *words)
    obs, _ = env.reset(seed=0, options={"target": np.float32(1.0)})
    assert obs[0] == 1.0


def test_env_refuses_a_bool_action(env):
    env.reset(seed=0)
    refused(lambda: env.step(np.zeros(33, dtype=bool)), "action", "bool")


def test_vector_env_reset_checks_its_targets():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    v = gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point")
    try:
        refused(lambda: v.reset(seed=0, options={"target": "x"}), "target")
        refused(lambda: v.reset(seed=0, options={"target": [1.0, 1.1, 1.2]}), "target", "1 or 2")
        refused(lambda: v.reset(seed=0, options=[1]), "options")
        obs, _ = v.reset(seed=0, options={"target": [1.0, 1.2]})
        assert obs[:, 0].tolist() == pytest.approx([1.0, 1.2])
        refused(lambda: v.step(np.zeros((2, 33), dtype=bool)), "actions", "bool")
    finally:
        v.close()


@pytest.mark.parametrize("kw, words", [
    ({"situations": 5}, ("situations",)),
    ({"situations": ["l1", 3]}, ("situations",)),
    ({"target_range": "ab"}, ("target_range",)),
    ({"target_range": (1.0,)}, ("target_range",)),
    ({"target_range": (1.2, 0.9)}, ("target_range",)),
    ({"width": "x"}, ("width", "integer")),
    ({"render_mode": "rgb_array", "width": 0}, ("width", "positive")),
    ({"render_mode": "rgb_array", "width": -5}, ("width", "positive")),
    ({"render_mode": "rgb_array", "height": 0}, ("height", "positive")),
    ({"render_mode": "rgb_array", "width": 10**6}, ("width", "<=")),
])
def test_env_construction_names_the_bad_argument(kw, words):
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    refused(lambda: gym.make("throwing/Throw-v0", **kw), *words)


def test_env_takes_an_array_target_range_and_a_dict_situation():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    e = gym.make("throwing/Throw-v0", target_range=np.array([0.9, 1.2]), situations={"name": "c", "front_x_max": 2.0})
    assert e.unwrapped.task.target_range == (0.9, 1.2) and e.unwrapped.task.table[0].name == "c"


@pytest.mark.parametrize("target_range", [(-1e308, 1e308), (1e39, 1e39), (-1.0, 1.0), (0.0, 1.0), (1.0, 1.0),
                                          (1.0, 10.0), (np.nan, 1.0), (True, 2.0), [1, "2"], np.zeros((2, 1))])
def test_env_target_range_is_two_increasing_distances_in_0_10(target_range):
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    refused(lambda: gym.make("throwing/Throw-v0", target_range=target_range), "target_range", "(0, 10) m")
    refused(lambda: gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point",
                                 target_range=target_range), "target_range")


def test_the_env_and_the_generators_share_one_target_range_rule():
    from throwing.errors import check_target_range

    assert check_target_range([0.5, 9.5]) == (0.5, 9.5)
    assert check_target_range(np.array([0.8, 1.4], np.float32)) == pytest.approx((0.8, 1.4))
    refused(lambda: check_target_range((2, 1), "checkpoint's target_range"), "checkpoint's target_range")


def test_env_seeds_take_numpy_integers_and_refuse_the_rest():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    e = gym.make("throwing/Throw-v0")
    v = gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point")
    try:
        assert e.reset(seed=np.int64(3))[0].tolist() == e.reset(seed=3)[0].tolist()
        a = v.reset(seed=np.int64(3))[0]
        np.testing.assert_array_equal(a, v.reset(seed=3)[0])
        np.testing.assert_array_equal(a, v.reset(seed=[np.int32(3), 4])[0])
        np.testing.assert_array_equal(a, v.reset(seed=np.array([3, 4]))[0])
        for bad, words in ((1.5, "integer"), ("3", "integer"), (-1, ">= 0"), (True, "integer")):
            refused(lambda: e.reset(seed=bad), "seed", words)
            refused(lambda: v.reset(seed=bad), "seed", words)
        refused(lambda: v.reset(seed=[1, 2.5]), "seed", "integer")
        refused(lambda: v.reset(seed=[1, 2, 3]), "2 seeds")
    finally:
        e.close()
        v.close()


def test_env_spec_must_be_a_task_spec():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    for bad in ("x", None, 5):
        refused(lambda: gym.make("throwing/Throw-v0", spec=bad), "spec", "TaskSpec")
        refused(lambda: gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point",
                                     spec=bad), "spec", "TaskSpec")
    refused(lambda: gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point",
                                 autoreset_mode="x"), "autoreset_mode")
