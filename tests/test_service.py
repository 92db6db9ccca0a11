"""Contract tests of the planning service (app/service.py): every endpoint, bad bodies (422 naming the
field), overload (503 with Retry-After), no path access, and concurrent answers identical to the
command line's for the same seed. In-process (FastAPI's TestClient); one real server in
test_studio.py."""

from __future__ import annotations

import asyncio
import io
import json
import threading

import numpy as np
import pytest

fastapi = pytest.importorskip("fastapi", reason="the optional package fastapi is not installed")
from fastapi.testclient import TestClient  # noqa: E402

from app import service  # noqa: E402
from search.requests import SearchRequest  # noqa: E402
from throwing.contract import FieldError  # noqa: E402


@pytest.fixture(scope="module")
def planner():
    return service.Planner(workers=2, queue=2, time_limit=20.0)


@pytest.fixture(scope="module")
def client(planner):
    with TestClient(service.create_app(planner=planner)) as c:
        yield c


def cli_json(cli, *args):
    r = cli("search", *map(str, args), "--json", "--quiet", "--no-verify")
    assert r.returncode in (0, 1), r.stderr
    return json.loads(r.stdout)


# ---------------------------------------------------------------- endpoints
def test_health_spec_situations(client):
    h = client.get("/health").json()
    assert h["status"] == "ok" and h["workers"] == 2 and h["queue"] == 2 and h["generator"] == "flow-surrogate"
    spec = client.get("/spec").json()
    assert spec["link_lengths"] == [0.3, 0.3, 0.18] and spec["target_range"] == [0.8, 1.4]
    sits = client.get("/situations").json()
    names = {s["name"] for s in sits}
    assert {"l1", "l2"} <= names and any(n.startswith("battery/") for n in names)
    assert any(n.startswith("clutter/") for n in names)
    # every listed situation is a body /plan takes
    clutter = next(s for s in sits if s["group"] == "clutter" and s["situation"].get("box"))
    r = client.post("/plan", json={"situation": clutter["situation"], "target": 1.1, "budget": 128,
                                   "trajectories": False})
    assert r.status_code == 200, r.text


def test_openapi_documents_the_fields(client):
    doc = client.get("/openapi.json").json()
    props = doc["components"]["schemas"]["PlanRequest"]["properties"]
    assert set(SearchRequest.params()) <= set(props)
    assert "candidates per update" in props["popsize"]["description"]
    assert props["popsize"]["minimum"] == 2
    for path in ("/plan", "/simulate", "/situations", "/health", "/spec"):
        assert path in doc["paths"]


def test_api_docs_load_without_a_network(client):
    """/docs draws Swagger UI from files the service serves itself (swagger-ui-bundle), no CDN."""
    page = client.get("/docs")
    assert page.status_code == 200 and "/docs-assets/swagger-ui-bundle.js" in page.text
    assert "cdn" not in page.text.lower() and "http://" not in page.text and "https://" not in page.text
    for asset in ("swagger-ui-bundle.js", "swagger-ui.css"):
        r = client.get(f"/docs-assets/{asset}")
        assert r.status_code == 200 and len(r.content) > 10_000, asset
    assert client.get("/redoc").status_code == 404  # ReDoc would load from a CDN: not offered


def test_plan_answers_motion_terms_and_trajectories(client):
    r = client.post("/plan", json={"situation": "l1", "target": 1.0, "seed": 0})
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["solved"] and d["objective"] == 0 and abs(d["landing_x"] - 1.0) < 0.05
    assert np.asarray(d["theta_init"]).shape == (3,) and np.asarray(d["weights"]).shape == (3, 10)
    assert set(d["terms"]) >= {"joint_angle", "velocity", "front"}
    assert d["evaluations"] >= 1 and d["seconds"] >= 0 and "trajectory_mujoco" not in d
    # MuJoCo's verdict is in every answer; l1 is the paper's situation: no landing window
    assert d["mujoco"]["solved"] == d["clean_on_mujoco"] and d["verdict"].startswith("solved")
    assert d["target_role"] == "condition" and d["window"]["kind"] == "none"
    tr = d["trajectory"]
    k = len(tr["times"])
    assert np.asarray(tr["joints"]).shape == (k, 4, 2) and np.asarray(tr["ball"]).shape == (k, 2)
    assert tr["joints"][0][0] == [0.0, 0.9]  # the shoulder
    assert tr["landing_x"] == pytest.approx(d["landing_x"], abs=1e-9)
    assert tr["ball"][-1][0] == pytest.approx(d["landing_x"], abs=1e-3)  # the ball ends where it lands


def test_plan_verify_gives_the_mujoco_verdict(client):
    body = {"situation": {"name": "wall", "box": [{"x": [0.55, 0.65], "z": [0.0, 0.35]}]}, "target": 1.1,
            "seed": 2, "verify": True}
    d = client.post("/plan", json=body).json()
    m = d["mujoco"]
    assert set(m) == {"landing_x", "valid", "arm_obstacle_contacts", "ball_obstacle_contact", "objective", "solved"}
    assert "trajectory_mujoco" in d and d["trajectory_mujoco"]["backend"] == "mujoco"


def test_simulate_matches_the_analytic_backend(client):
    from throwing import analytic

    plan = client.post("/plan", json={"situation": "l1", "target": 1.2, "seed": 3, "trajectories": False}).json()
    r = client.post("/simulate", json={"theta_init": plan["theta_init"], "weights": plan["weights"],
                                       "situation": "l1", "target": 1.2})
    assert r.status_code == 200, r.text
    d = r.json()
    want = analytic.simulate(np.asarray(plan["theta_init"])[None], np.asarray(plan["weights"])[None])
    assert d["landing_x"] == pytest.approx(float(want["landing_x"][0]), abs=1e-12)
    assert d["objective"] == 0 and d["valid"]


def test_exports_round_trip(client):
    plan = client.post("/plan", json={"situation": "l2", "target": 1.0, "trajectories": False}).json()
    r = client.post("/export/motion", json={"theta_init": plan["theta_init"], "weights": plan["weights"],
                                            "target": 1.0, "situation": "l2"})
    assert r.status_code == 200
    with np.load(io.BytesIO(r.content), allow_pickle=False) as z:
        assert z["theta_init"].shape == (1, 3) and z["weights"].shape == (1, 3, 10)
        np.testing.assert_allclose(z["theta_init"][0], plan["theta_init"])
    body = {"name": "room", "box": [{"x": [0.5, 0.6], "z": [0.0, 0.4]}], "ceiling_z": 1.6}
    toml = client.post("/export/situation", json={"situation": body}).text
    back = client.post("/import/situation", json={"toml": toml}).json()["situation"]
    assert back["box"] == body["box"] and back["ceiling_z"] == 1.6 and back["name"] == "room"


# ---------------------------------------------------------------- bad input: 422 naming the field
@pytest.mark.parametrize("body, field", [
    ({"situation": "l1", "target": 1.0, "popsize": 1}, "popsize"),
    ({"situation": "l1", "target": 1.0, "seed": -1}, "seed"),
    ({"situation": "l1", "target": 9.0}, "target"),
    ({"situation": "l1", "target": "far"}, "target"),
    ({"situation": "l1", "target": 1.0, "space": "both"}, "space"),
    ({"situation": "l1", "target": 1.0, "method": "gradient", "space": "action"}, "method"),
    ({"situation": "l1", "target": 1.0, "budget": 10**9}, "budget"),
    ({"situation": "l1", "target": 1.0, "nonsense": 1}, "nonsense"),
    ({"situation": {"box": [{"x": [0.6, 0.5], "z": [0, 1]}]}, "target": 1.0}, "situation"),
    ({"situation": {"ceiling_z": 0.5}, "target": 1.0}, "situation"),
    ({"situation": {"bogus_key": 1}, "target": 1.0}, "situation"),
    ({"situation": "l1"}, "target"),
    ({"target": 1.0}, "situation"),
    ({"situation": ["l1"], "target": 1.0}, "situation"),
])
def test_bad_plan_bodies_are_422_naming_the_field(client, body, field):
    r = client.post("/plan", json=body)
    assert r.status_code == 422, r.text
    assert any(field in d["loc"] for d in r.json()["detail"]), r.json()
    assert client.get("/health").json()["status"] == "ok"  # still up


@pytest.mark.parametrize("body, field", [
    ({"theta_init": [0, 0], "weights": [[0] * 10] * 3}, "theta_init"),
    ({"theta_init": [0, 0, 0], "weights": [[0] * 9] * 3}, "weights"),
    ({"theta_init": [0, "x", 0], "weights": [[0] * 10] * 3}, "theta_init"),
    ({"theta_init": [0, 0, 0], "weights": [[0] * 10] * 3, "backend": "bullet"}, "backend"),
])
def test_bad_simulate_bodies_are_422(client, body, field):
    r = client.post("/simulate", json=body)
    assert r.status_code == 422, r.text
    assert any(field in d["loc"] for d in r.json()["detail"])


def test_malformed_json_is_422_and_the_server_stays_up(client):
    r = client.post("/plan", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code == 422
    body = b'{"theta_init": [0, 0, 1e400], "weights": [[0,0,0,0,0,0,0,0,0,0],[0,0,0,0,0,0,0,0,0,0],[0,0,0,0,0,0,0,0,0,0]]}'
    r = client.post("/simulate", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and any("theta_init" in d["loc"] for d in r.json()["detail"])
    r = client.post("/import/situation", json={"toml": "box = [[[["})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "toml"]
    assert client.get("/health").status_code == 200


# ---------------------------------------------------------------- no path access
@pytest.mark.parametrize("name", ["/etc/passwd", "../../../etc/hostname", "throwing/situations/l1.toml", "l1.toml"])
def test_no_situation_path_is_read(client, name):
    r = client.post("/plan", json={"situation": name, "target": 1.0})
    assert r.status_code == 422 and "not a built-in situation" in r.text


@pytest.mark.parametrize("name", ["/tmp", "training/checkpoints/paper", "../paper", "paper/generator.pt"])
def test_no_checkpoint_path_is_read(client, name):
    r = client.post("/plan", json={"situation": "l1", "target": 1.0, "checkpoint": name})
    assert r.status_code == 422 and "not a shipped generator" in r.text


def test_a_shipped_checkpoint_by_name(client):
    r = client.post("/plan", json={"situation": "l1", "target": 1.0, "checkpoint": "cgan", "trajectories": False})
    assert r.status_code == 200 and r.json()["generator"] == "cgan"
    # the former name 'default' loads on the command line and in Python for one release; the service's
    # schema lists the present names only
    r = client.post("/plan", json={"situation": "l1", "target": 1.0, "checkpoint": "default", "trajectories": False})
    assert r.status_code == 422 and "cgan" in r.text


# ---------------------------------------------------------------- concurrency and overload
def test_concurrent_plans_equal_the_command_line(client, cli):
    cases = [("l1", 1.0, 0), ("l2", 1.2, 1), ("battery/front_040", 0.9, 2), ("l1", 1.3, 5)]
    results = [None] * len(cases)

    def one(i):
        s, t, seed = cases[i]
        results[i] = client.post("/plan", json={"situation": s, "target": t, "seed": seed,
                                                "trajectories": False}).json()

    threads = [threading.Thread(target=one, args=(i,)) for i in range(len(cases))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for (s, t, seed), got in zip(cases[:2], results[:2]):  # two through the command line too
        want = cli_json(cli, "--situation", s, "--target", t, "--seed", seed)
        assert got["landing_x"] == want["landing_x"] and got["evaluations"] == want["evaluations"]
        assert got["solved"] == want["solved"]
    for (s, t, seed), got in zip(cases, results):  # the same request again, alone: the same motion
        again = client.post("/plan", json={"situation": s, "target": t, "seed": seed, "trajectories": False}).json()
        assert again["theta_init"] == got["theta_init"] and again["weights"] == got["weights"]


def test_full_queue_answers_503_with_retry_after(planner):
    gate = threading.Event()
    app = service.create_app(planner=planner)

    async def scenario():
        import httpx

        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            blockers = [asyncio.ensure_future(planner._run(gate.wait)) for _ in range(planner.workers + planner.queue)]
            await asyncio.sleep(0.05)
            r = await c.post("/plan", json={"situation": "l1", "target": 1.0})
            gate.set()
            await asyncio.gather(*blockers)
            ok = await c.post("/plan", json={"situation": "l1", "target": 1.0, "trajectories": False})
            return r, ok

    r, ok = asyncio.run(scenario())
    assert r.status_code == 503 and r.headers["Retry-After"] == "1" and "busy" in r.json()["detail"]
    assert ok.status_code == 200


def test_time_limit_returns_the_best_so_far():
    p = service.Planner(workers=1, queue=0, time_limit=1e-9)
    req = service.PlanRequest(situation="l2", target=1.0, space="action", popsize=8, max_updates=500,
                              trajectories=False).validated()
    d = p.plan(req)
    assert d["stop_reason"] in ("time limit", "solved") and d["evaluations"] <= 16


# ---------------------------------------------------------------- the contract itself
def test_field_errors_name_fields_and_the_cli_maps_them_to_flags(cli):
    with pytest.raises(FieldError) as e:
        SearchRequest(situation="l1", target=1.0, popsize=1).validated()
    assert e.value.field == "popsize" and e.value.for_cli().startswith("--popsize ")
    with pytest.raises(FieldError) as e:
        SearchRequest(situation="l1", target=1.0, budget=0).validated()
    assert e.value.for_cli().startswith("--max-evaluations ")
    r = cli("search", "--situation", "l1", "--target", "1", "--space", "action", "--checkpoint", "paper")
    assert r.returncode == 2 and "--checkpoint applies to the latent space only" in r.stderr


def test_robot_and_backend_choices_are_the_backends_module_s():
    from app.requests import MotionRequest, PlanRequest
    from throwing.backends import BACKENDS, ROBOTS

    for cls in (PlanRequest, MotionRequest):
        params = cls.params()
        assert params["robot"][0].choices == ROBOTS and params["backend"][0].choices == BACKENDS


def test_serve_refuses_bad_arguments(cli):
    r = cli("serve", "--port", "70000")
    assert r.returncode == 2 and "--port" in r.stderr
    r = cli("serve", "--checkpoint", "/tmp")
    assert r.returncode == 2 and "not a shipped generator" in r.stderr


def test_serve_refuses_a_tampered_archive_in_one_line(cli, tmp_path):
    """A clean plan with a blob in its target: one line and exit 2 before any worker starts (the workers'
    start-up used to print a traceback each and exit 1)."""
    import sqlite3

    import numpy as np

    from search.plan_store import PlanStore

    path = tmp_path / "a.sqlite"
    with PlanStore(path) as store:
        store.record({"situation": {"name": "room"}, "target": 1.0, "motion": np.zeros(33), "solved": True,
                      "clean_on_mujoco": True, "landing_x": 1.0, "landing_x_mujoco": 1.0, "evaluations": 1,
                      "method": "plan", "backend": "analytic", "seed": 0, "seconds": 0.1})
    conn = sqlite3.connect(path)
    conn.execute("UPDATE plans SET target = x'0102'")
    conn.commit()
    conn.close()
    r = cli("serve", "--archive", path, "--port", "0")
    assert r.returncode == 2 and "'target' must be a number" in r.stderr, r.stderr[-500:]
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_load_command_runs_against_a_real_server(cli, tmp_path):
    """`throwing load` (tiny): a real `throwing serve` with worker processes, two clients."""
    out = tmp_path / "load.json"
    r = cli("load", "--clients", 2, "--plans", 3, "--l1-only", "--out", out, timeout=300)
    assert r.returncode == 0, r.stderr + r.stdout
    res = json.loads(out.read_text())
    w = res["warm_l1"]
    assert w["plans"] == 6 and w["errors"] == 0 and w["p50_ms"] > 0 and w["p99_ms"] >= w["p50_ms"]
    assert res["server"]["processes"] is True and res["server"]["served"] >= 6
    assert w["rss_mb_before"] is None or w["rss_mb_before"] > 100  # the server and its workers


def test_a_command_that_never_renders_loads_no_opengl():
    import os
    import subprocess
    import sys

    code = ("import sys; from app import cli; sys.argv = ['throwing', 'simulate', '--help']; "
            "cli._gl_off_unless_rendering('search'); import mujoco; "
            "print(os.environ['MUJOCO_GL'], 'OpenGL' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", "import os; " + code], capture_output=True, text=True, env=env,
                         check=True).stdout.split()
    assert out == ["disable", "False"]


def test_simulate_on_mujoco_counts_the_contacts_with_solids(client):
    """A motion through a wall: MuJoCo's contacts are a term of the objective, as in the verdict."""
    plan = client.post("/plan", json={"situation": "l1", "target": 1.2, "seed": 3, "trajectories": False}).json()
    wall = {"name": "wall", "box": [{"x": [0.2, 0.3], "z": [0.0, 2.0]}]}
    d = client.post("/simulate", json={"theta_init": plan["theta_init"], "weights": plan["weights"],
                                       "backend": "mujoco", "situation": wall, "target": 1.2,
                                       "trajectories": False}).json()
    assert d["arm_obstacle_contacts"] + int(d["ball_obstacle_contact"]) > 0
    assert d["terms"]["contacts"] > 0 and d["objective"] >= d["terms"]["contacts"]


def test_field_errors_cross_process_boundaries():
    """A worker process's FieldError reaches the service as itself (field and problem intact)."""
    import pickle

    e = pickle.loads(pickle.dumps(FieldError("situation", "box[0] is bad", "--situation")))
    assert (e.field, e.problem, e.for_cli()) == ("situation", "box[0] is bad", "--situation box[0] is bad")


def test_the_situations_listing_is_read_once_while_the_files_are_unchanged():
    """GET /situations read every shipped situation (about 460 files, 2-3 s) on every request, on the
    event loop: it is read once and kept while the files' names, sizes and times are unchanged."""
    from app import service

    first = service.situations_list()
    assert service.situations_list() is first
    assert first == service._read_situations()
    assert {"rooms-dev", "rooms-test", "builtin"} <= {s["group"] for s in first}


def test_serve_s_defaults_are_the_service_s():
    """app.commands.serve keeps the service's time limits and archive without importing it."""
    from app.commands import serve

    assert serve.TIME_LIMIT == service.TIME_LIMIT and serve.CLIENT_TIMEOUT == service.CLIENT_TIMEOUT
    assert serve.DEFAULT_ARCHIVE == service.DEFAULT_ARCHIVE
