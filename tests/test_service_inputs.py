"""The planning service's inputs, as the command line's: bad bodies answer 422 naming the field
(ragged or bool arrays, bodies that are not JSON or not sent as JSON, a bool for a number), one
bound for `action_sigma` on the command line, the service and the API, an exported situation
imports again; requests are quiet (no numpy warning: every test here runs with warnings as errors)
and bounded (a drawn flight, /import/situation off the event loop); `serve` checks its host and
port before it starts. The service's faults are in test_service_hardening.py."""

from __future__ import annotations

import inspect
import socket
import warnings

import numpy as np
import pytest

from conftest import bad_cli, refused
from throwing import analytic

pytestmark = pytest.mark.usefixtures("no_warnings")


@pytest.fixture(scope="module")
def client():
    pytest.importorskip("fastapi", reason="the optional package fastapi is not installed")
    from fastapi.testclient import TestClient

    from app import service

    with warnings.catch_warnings():  # the planner's warm-up, outside the no_warnings filter
        planner = service.Planner(workers=1, queue=2, time_limit=20.0)
    with TestClient(service.create_app(planner=planner)) as c:
        yield c
    planner.close()


MOTION = {"theta_init": [0.5, 0.5, 0.5], "weights": [[0.0] * 10] * 3, "trajectories": False}


# ---------------------------------------------------------------- bad bodies: 422 naming the field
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
        refused(lambda: engine.search("l1", 1.0, space="action", max_updates=1, popsize=4, action_sigma0=bad,
                                      method="cma"), "action_sigma", words)
    res, _ = engine.search("l1", 1.0, space="action", max_updates=1, popsize=4, action_sigma0=hi, method="cma")
    assert res.evaluations == 4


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


# ---------------------------------------------------------------- quiet and bounded work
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


def test_a_long_flight_draws_a_bounded_trajectory():
    """A motion far outside the limits may fly for minutes: the service draws MAX_DRAWN_SECONDS of it."""
    pytest.importorskip("fastapi")
    from app import service

    rng = np.random.default_rng(1)
    th, w = rng.uniform(-1, 1, (2000, 3)), rng.uniform(-1e4, 1e4, (2000, 3, 10))
    i = int(np.nan_to_num(analytic.simulate(th, w)["flight_time"]).argmax())
    tr = service.trajectory(th[i], w[i])
    assert tr["t_land"] > 60 and len(tr["times"]) <= service.MAX_DRAWN_SECONDS * service.FPS + 1


def test_import_situation_runs_off_the_event_loop(client):
    from app import service

    app = client.app
    route = next(r for r in app.routes if getattr(r, "path", None) == "/import/situation")
    assert not inspect.iscoroutinefunction(route.endpoint)
    r = client.post("/import/situation", json={"toml": 'name = "x"\nfront_x_max = 2.0\n'})
    assert r.status_code == 200 and r.json()["situation"]["front_x_max"] == 2.0
    assert service.situation_from_toml  # the parse itself is unchanged


# ---------------------------------------------------------------- serve's address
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
