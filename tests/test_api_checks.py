"""The Python API and the planning service check their arguments like the command line: a one-line
UserError naming the argument (422 naming the field over HTTP), no other exception type, no numpy
warning, sizes bounded before anything is allocated."""

from __future__ import annotations

import inspect
import socket
import warnings

import numpy as np
import pytest

from conftest import bad_cli
from throwing import analytic
from throwing.errors import UserError, check_real_array

TH = np.array([[0.5, 0.5, 0.5]])
W = np.zeros((1, 3, 10))
HUGE = 10**9  # rows of a broadcast view: nothing allocated until someone copies it


@pytest.fixture(autouse=True)
def no_warnings():
    """Every check here runs with numpy's (and every) warning as an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _refused(call, *words):
    with pytest.raises(UserError) as e:
        call()
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg
    return msg


# ---------------------------------------------------------------- the shared array check
@pytest.mark.parametrize("value, words", [
    ([[0], [0, 0], []], "real numbers"),          # ragged: numpy's own ValueError before
    ([[0.5, 0.5], [0.5]], "real numbers"),
    (None, "None"),
    (np.zeros(3) + 1j, "complex"),
    (np.ones(3, bool), "bool"),
    (["a", "b"], "text"),
    ({"a": 1}, "real numbers"),
])
def test_check_real_array_refuses_what_is_not_real_numbers(value, words):
    _refused(lambda: check_real_array(value, "weights"), "weights", words)


def test_check_real_array_shapes_bounds_and_rows():
    assert check_real_array([[1, 2, 3]], "x", (None, 3)).dtype == np.float64
    _refused(lambda: check_real_array(np.zeros(3), "x", (None, 3)), "x must have shape (N, 3), got (3,)")
    _refused(lambda: check_real_array([np.inf], "x", finite=True), "x must be finite")
    _refused(lambda: check_real_array([2.0], "x", within=(-1, 1)), "x must lie in [-1, 1], got 2")
    seen = []
    check_real_array(np.zeros((4, 3)), "x", (None, 3), rows=seen.append)
    assert seen == [4]


# ---------------------------------------------------------------- analytic.simulate
@pytest.mark.parametrize("kw, words", [
    ({"threads": "4"}, ("threads", "integer")),
    ({"threads": 0}, ("threads", "positive")),
    ({"threads": -1}, ("threads", "positive")),
    ({"threads": 10**9}, ("threads", "<=")),
    ({"threads": 2.0}, ("threads", "integer")),
    ({"spec": None}, ("spec", "TaskSpec")),
])
def test_analytic_simulate_checks_threads_and_spec(kw, words):
    _refused(lambda: analytic.simulate(TH, W, **kw), *words)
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

    _refused(lambda: get_backend(backend)(th, w), *words)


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


def test_a_long_flight_draws_a_bounded_trajectory():
    """A motion far outside the limits may fly for minutes: the service draws MAX_DRAWN_SECONDS of it."""
    pytest.importorskip("fastapi")
    from app import service

    rng = np.random.default_rng(1)
    th, w = rng.uniform(-1, 1, (2000, 3)), rng.uniform(-1e4, 1e4, (2000, 3, 10))
    i = int(np.nan_to_num(analytic.simulate(th, w)["flight_time"]).argmax())
    tr = service.trajectory(th[i], w[i])
    assert tr["t_land"] > 60 and len(tr["times"]) <= service.MAX_DRAWN_SECONDS * service.FPS + 1


def test_mujoco_simulate_checks_threads():
    pytest.importorskip("mujoco")
    from throwing import mujoco_backend

    for bad in (0, "2", 10**9):
        _refused(lambda: mujoco_backend.simulate(TH, W, threads=bad), "threads")


# ---------------------------------------------------------------- search
@pytest.mark.parametrize("target, words", [
    (np.array([1.0, 1.1]), "number"), ("1.0", "number"), (None, "number"), (float("nan"), "finite"),
])
def test_search_target_is_one_number(target, words):
    from search import engine

    _refused(lambda: engine.search("l1", target, space="action", max_updates=1, popsize=4), "target", words)


# ---------------------------------------------------------------- Generator.generate
@pytest.fixture(scope="module")
def gen():
    from training.generators import load_generator

    return load_generator("default")


def test_generate_checks_batch_size_z_and_target(gen):
    z = np.zeros((2, gen.latent_dim))
    for bad, words in ((-1, "positive"), (0, "positive"), (1.5, "integer"), ("8", "integer")):
        _refused(lambda: gen.generate(z, 1.0, batch_size=bad), "batch_size", words)
    _refused(lambda: gen.generate(z + 0j, 1.0), "z", "complex")
    _refused(lambda: gen.generate(np.full((1, gen.latent_dim), 50.0), 1.0), "z must lie in [-1, 1]")
    _refused(lambda: gen.generate(-z - 1.5, 1.0), "z must lie in [-1, 1]")
    _refused(lambda: gen.generate(np.broadcast_to(z[0], (HUGE, gen.latent_dim)), 1.0), "1,000,000,000", "memory")
    _refused(lambda: gen.generate(None, 1.0), "z", "real numbers")
    _refused(lambda: gen.generate(z, 1.0 + 0j), "target", "complex")
    _refused(lambda: gen.generate(z, [1.0, 1.1, 1.2]), "target", "(2,)")
    th, w = gen.generate(np.ones((3, gen.latent_dim)), 1.0, batch_size=1)  # the bounds themselves are fine
    assert th.shape == (3, 3) and w.shape == (3, 3, 10)


# ---------------------------------------------------------------- Gymnasium environments
@pytest.fixture(scope="module")
def env():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    e = gym.make("throwing/Throw-v0")
    yield e
    e.close()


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
    _refused(lambda: env.reset(seed=0, options=options), *words)
    obs, _ = env.reset(seed=0, options={"target": np.float32(1.0)})
    assert obs[0] == 1.0


def test_env_refuses_a_bool_action(env):
    env.reset(seed=0)
    _refused(lambda: env.step(np.zeros(33, dtype=bool)), "action", "bool")


def test_vector_env_reset_checks_its_targets():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    v = gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point")
    try:
        _refused(lambda: v.reset(seed=0, options={"target": "x"}), "target")
        _refused(lambda: v.reset(seed=0, options={"target": [1.0, 1.1, 1.2]}), "target", "1 or 2")
        _refused(lambda: v.reset(seed=0, options=[1]), "options")
        obs, _ = v.reset(seed=0, options={"target": [1.0, 1.2]})
        assert obs[:, 0].tolist() == pytest.approx([1.0, 1.2])
        _refused(lambda: v.step(np.zeros((2, 33), dtype=bool)), "actions", "bool")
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

    _refused(lambda: gym.make("throwing/Throw-v0", **kw), *words)


def test_env_takes_an_array_target_range_and_a_dict_situation():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    e = gym.make("throwing/Throw-v0", target_range=np.array([0.9, 1.2]), situations={"name": "c", "front_x_max": 2.0})
    assert e.unwrapped.task.target_range == (0.9, 1.2) and e.unwrapped.task.table[0].name == "c"


# ---------------------------------------------------------------- the planning service
@pytest.fixture(scope="module")
def client():
    pytest.importorskip("fastapi", reason="the optional package fastapi is not installed")
    from fastapi.testclient import TestClient

    from app import service

    with warnings.catch_warnings():  # the planner's warm-up, outside the autouse filter
        planner = service.Planner(workers=1, queue=2, time_limit=20.0)
    with TestClient(service.create_app(planner=planner)) as c:
        yield c
    planner.close()


MOTION = {"theta_init": [0.5, 0.5, 0.5], "weights": [[0.0] * 10] * 3, "trajectories": False}


@pytest.mark.parametrize("body, field, words", [
    ({"theta_init": [0.5, 0.5, 0.5], "weights": [[0], [0, 0], []]}, "weights", "real numbers"),
    ({**MOTION, "theta_init": [True, False, True]}, "theta_init", "bool"),
    ({**MOTION, "backend": "analytic", "robot": "servo"}, "robot", "mujoco"),
])
def test_bad_simulate_bodies_are_422_naming_the_field(client, body, field, words):
    r = client.post("/simulate", json=body)
    assert r.status_code == 422, r.text
    d = r.json()["detail"]
    assert any(field in e["loc"] for e in d) and any(words in e["msg"] for e in d), d
    assert client.post("/simulate", json=MOTION).status_code == 200


@pytest.mark.parametrize("content", [
    b'{"theta_init": "\xff\xfe"}',                          # not UTF-8
    b"[" * 20000 + b"]" * 20000,                            # past the recursion limit
    b'{"target": ' + b"9" * 5000 + b"}",                    # past int's digit limit
    b"{not json",                                           # FastAPI's own 422, kept
])
def test_bodies_that_are_not_json_are_422(client, content):
    for path in ("/plan", "/simulate"):
        r = client.post(path, content=content, headers={"Content-Type": "application/json"})
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["type"] == "json_invalid"
    assert client.get("/health").status_code == 200
    assert client.get("/no/such/page").status_code == 404  # other HTTP errors answer as before


def test_import_situation_runs_off_the_event_loop(client):
    from app import service

    app = client.app
    route = next(r for r in app.routes if getattr(r, "path", None) == "/import/situation")
    assert not inspect.iscoroutinefunction(route.endpoint)
    r = client.post("/import/situation", json={"toml": 'name = "x"\nfront_x_max = 2.0\n'})
    assert r.status_code == 200 and r.json()["situation"]["front_x_max"] == 2.0
    assert service.situation_from_toml  # the parse itself is unchanged


def test_serve_checks_host_and_port_before_starting():
    pytest.importorskip("fastapi")
    pytest.importorskip("uvicorn")
    err = bad_cli(["serve", "--host", "garbage.invalid"])
    assert err.startswith("throwing serve: error: --host") and "resolve" in err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        err = bad_cli(["serve", "--port", str(port)])
    assert err.startswith(f"throwing serve: error: --port {port}") and "in use" in err


def test_bind_socket_binds_a_free_port():
    pytest.importorskip("fastapi")
    from app import service

    s = service.bind_socket("127.0.0.1", 0)
    try:
        assert s.getsockname()[1] > 0
    finally:
        s.close()


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_a_finite_motion_far_outside_the_limits_is_answered_quietly(client, backend):
    """1e308 is a number: /simulate answers it (no valid throw) without a warning in the log. (Its
    drawing on MuJoCo is a 422: the model goes unstable, there is nothing to draw.)"""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = client.post("/simulate", json={**MOTION, "theta_init": [1e308, 0.5, 0.5], "backend": backend,
                                           "trajectories": backend == "analytic"})
        assert r.status_code == 200, r.text
        assert r.json()["valid"] is False
        if backend == "mujoco":
            r = client.post("/simulate", json={**MOTION, "theta_init": [1e308, 0.5, 0.5], "backend": backend,
                                               "trajectories": True})
            # the simulation is answered; its drawing is not (nothing to draw), and the answer says why
            assert r.status_code == 200 and r.json()["trajectory"] is None, r.text
            assert "unstable" in r.json()["trajectory_problem"], r.text


# ---------------------------------------------------------------- action_sigma: one bound, three ways in
def test_action_sigma_is_bounded_on_the_command_line_the_service_and_the_api(client):
    from search import engine
    from search.requests import SearchRequest

    hi = engine.MAX_ACTION_SIGMA
    assert SearchRequest.params()["action_sigma"][0].hi == hi  # the one declaration
    err = bad_cli(["search", "--space", "action", "--method", "cma", "--action-sigma", "1e308",
                   "--max-evaluations", "64", "--situation", "l1", "--target", "1"])
    assert "--action-sigma" in err and f"<= {hi:g}" in err
    body = {"situation": "l1", "target": 1.0, "space": "action", "method": "cma", "popsize": 4, "max_updates": 1,
            "trajectories": False}
    for bad in (1e308, hi * 1.5, 0.0, -1.0):
        r = client.post("/plan", json={**body, "action_sigma": bad})
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["loc"] == ["body", "action_sigma"], r.text
    assert client.post("/plan", json={**body, "action_sigma": hi}).status_code == 200
    for bad, words in ((1e308, f"<= {hi:g}"), (float("nan"), "finite"), ("0.2", "number"), (0, ">= 1e-06")):
        _refused(lambda: engine.search("l1", 1.0, space="action", max_updates=1, popsize=4, action_sigma0=bad,
                                       method="cma"), "action_sigma", words)
    res, _ = engine.search("l1", 1.0, space="action", max_updates=1, popsize=4, action_sigma0=hi, method="cma")
    assert res.evaluations == 4


# ---------------------------------------------------------------- the service: bodies, bools, round trips
@pytest.mark.parametrize("path", ["/plan", "/import/situation", "/simulate", "/export/situation"])
@pytest.mark.parametrize("headers", [{"Content-Type": "text/plain"}, {}])
def test_a_body_not_sent_as_json_is_422_whatever_its_bytes(client, path, headers):
    for content in (b'{"toml": "\xff\xfe"}', b"\xff" * 10, b'{"situation": "l1", "target": 1.0}'):
        r = client.post(path, content=content, headers=headers)
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["loc"] == ["body"], r.text
    assert client.get("/health").status_code == 200


@pytest.mark.parametrize("field, value", [("target", True), ("target", False), ("seed", True), ("popsize", True),
                                          ("temperature", True), ("verify", 1), ("trajectories", "yes")])
def test_plan_refuses_a_bool_for_a_number_and_a_number_for_a_bool(client, field, value):
    r = client.post("/plan", json={"situation": "l1", "target": 1.0, "trajectories": False, field: value})
    assert r.status_code == 422, r.text
    assert any(e["loc"] == ["body", field] for e in r.json()["detail"]), r.text


def test_an_exported_situation_always_imports_again(client):
    from app.service import MAX_DESCRIPTION

    r = client.post("/export/situation", json={"situation": {"name": "x", "description": "a" * 70000,
                                                             "front_x_max": 2.0}})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "situation"] and "description" in d["msg"] and "2,000" in d["msg"]
    assert len(r.text) < 2000  # the refused description is not echoed
    for n in (MAX_DESCRIPTION, 1000):  # the longest description the service takes exports and imports again, unchanged
        sit = {"name": "x", "description": "é" * n, "front_x_max": 2.0}
        r = client.post("/export/situation", json={"situation": sit})
        assert r.status_code == 200, r.text[:300]
        back = client.post("/import/situation", json={"toml": r.text})
        assert back.status_code == 200, back.text[:300]
        assert back.json()["situation"]["description"] == sit["description"]


# ---------------------------------------------------------------- throwing serve: SIGHUP as SIGTERM
@pytest.mark.parametrize("sig", ["SIGHUP", "SIGTERM"])
def test_serve_stops_cleanly_on_a_hangup(sig, tmp_path):
    """A closed terminal (SIGHUP) stops the server as SIGTERM does: one line, exit status 130, no
    uvicorn tracebacks (a KeyboardInterrupt broke into its event loop before). It runs as a new
    user's first `throwing serve` does, in a folder without out/: the default archive's folder is
    made (a fresh clone's CI failed on "--archive directory out does not exist" before)."""
    import os
    import signal
    import subprocess
    import sys

    pytest.importorskip("fastapi")
    pytest.importorskip("uvicorn")
    if not hasattr(signal, sig):
        pytest.skip(f"no {sig} here")
    p = subprocess.Popen([sys.executable, "-m", "throwing", "serve", "--port", "0", "--threads", "--workers", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                         env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")})
    try:
        line = p.stdout.readline()  # printed once the generator is loaded, just before uvicorn serves
        assert "studio at http://127.0.0.1:" in line, line + p.stderr.read()
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        import time

        for _ in range(200):  # until uvicorn listens (and so has its signal handlers in place)
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.05)
        time.sleep(0.2)
        p.send_signal(getattr(signal, sig))
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, err
    assert "Traceback" not in err and "CancelledError" not in err, err
    assert err.strip() == "throwing serve: interrupted", err
    assert (tmp_path / "out" / "archive.sqlite").is_file()


# ---------------------------------------------------------------- Gymnasium environments: ranges, seeds, spec
@pytest.mark.parametrize("target_range", [(-1e308, 1e308), (1e39, 1e39), (-1.0, 1.0), (0.0, 1.0), (1.0, 1.0),
                                          (1.0, 10.0), (np.nan, 1.0), (True, 2.0), [1, "2"], np.zeros((2, 1))])
def test_env_target_range_is_two_increasing_distances_in_0_10(target_range):
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    _refused(lambda: gym.make("throwing/Throw-v0", target_range=target_range), "target_range", "(0, 10) m")
    _refused(lambda: gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point",
                                  target_range=target_range), "target_range")


def test_the_env_and_the_generators_share_one_target_range_rule():
    from throwing.errors import check_target_range

    assert check_target_range([0.5, 9.5]) == (0.5, 9.5)
    assert check_target_range(np.array([0.8, 1.4], np.float32)) == pytest.approx((0.8, 1.4))
    _refused(lambda: check_target_range((2, 1), "checkpoint's target_range"), "checkpoint's target_range")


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
            _refused(lambda: e.reset(seed=bad), "seed", words)
            _refused(lambda: v.reset(seed=bad), "seed", words)
        _refused(lambda: v.reset(seed=[1, 2.5]), "seed", "integer")
        _refused(lambda: v.reset(seed=[1, 2, 3]), "2 seeds")
    finally:
        e.close()
        v.close()


def test_env_spec_must_be_a_task_spec():
    import gymnasium as gym

    import throwing.envs  # noqa: F401

    for bad in ("x", None, 5):
        _refused(lambda: gym.make("throwing/Throw-v0", spec=bad), "spec", "TaskSpec")
        _refused(lambda: gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point",
                                      spec=bad), "spec", "TaskSpec")
    _refused(lambda: gym.make_vec("throwing/Throw-v0", num_envs=2, vectorization_mode="vector_entry_point",
                                  autoreset_mode="x"), "autoreset_mode")


# ---------------------------------------------------------------- training.generators: registry, dicts, options
@pytest.fixture
def families(monkeypatch):
    from training import generators

    monkeypatch.setattr(generators, "FAMILIES", dict(generators.FAMILIES))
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
    msg = _refused(lambda: families.register_family(family, entry), *words)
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
        _refused(lambda: families.family_loader(fam), fam, words)
        _refused(lambda: families.from_dict({**obj, "family": fam}, "p"), fam, words)
    _refused(lambda: families.family_loader(["flow"]), "unknown generator family")


def test_from_dict_checks_what_it_is_given(families):
    obj = families.load_checkpoint_dict(families.resolve_checkpoint("flow"))
    for bad in ([1, 2], None, "x"):
        _refused(lambda: families.from_dict(bad, "p"), "checkpoint p", "not a throwing generator checkpoint")
    _refused(lambda: families.from_dict({**obj, "kind": "throwing-motions"}, "p"), "checkpoint p", "kind")
    _refused(lambda: families.from_dict({**obj, "target_range": [2.0, 1.0]}, "p"), "target_range")
    _refused(lambda: families.from_dict({**obj, "family": ["flow"]}, "p"), "unknown family")
    _refused(lambda: families.from_dict(obj, "p", spec="x"), "spec", "TaskSpec")
    _refused(lambda: families.from_dict(obj, "p", families=5), "families")
    _refused(lambda: families.from_dict(obj, "p", families="cwgan-gp"), "allowed here: cwgan-gp")
    assert families.from_dict(obj, "p", families="flow").family == "flow"  # a str is one family
    _refused(lambda: families.from_dict(obj, "p", name=""), "name")


@pytest.mark.parametrize("kw, words", [({"spec": "x"}, ("spec", "TaskSpec")), ({"families": 5}, ("families",)),
                                       ({"checkpoint": 5}, ("checkpoint",)), ({"families": [1]}, ("families",))])
def test_load_generator_names_its_bad_argument(kw, words):
    from training.generators import load_generator

    _refused(lambda: load_generator(**kw), *words)


def test_load_generator_takes_one_family_as_a_string():
    from training.generators import load_generator

    assert load_generator("flow", families="flow").family == "flow"
    _refused(lambda: load_generator("flow", families="cwgan-gp"), "allowed here: cwgan-gp")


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

    _refused(lambda: engine.search("l1", 1.0, max_updates=1, popsize=4, **kw), *words)


def test_generator_replace_checks_its_options(gen):
    for bad in (None, "", 5, "a\nb"):
        _refused(lambda: gen.replace(name=bad), "name")
    _refused(lambda: gen.replace(bogus=1), "unknown options", "bogus")
    assert gen.replace(name="other").name == "other"


def test_mujoco_variation_must_be_a_variation():
    pytest.importorskip("mujoco")
    from throwing import mujoco_backend

    _refused(lambda: mujoco_backend.simulate(TH, W, variation="x"), "variation", "Variation")
