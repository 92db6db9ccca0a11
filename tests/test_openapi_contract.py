"""The OpenAPI schema states the real contract (issue 30, class 7; docs/reliability.md "Service",
"The contract"): ``schemathesis run --checks all`` against one live ``throwing serve`` finds
0 failures. Every request the schema allows is answered (not refused with 400 or 422 for a bound the
schema could have stated), every request it forbids is refused, and every answer matches its
documented status, headers and body.

Some rules of the service are beyond JSON Schema: they compare two numbers (a box's x0 < x1, a
basket's walls leaving room for the ball), judge a room (walls crossing, a target under solids) or
read a TOML text (``app.service.SEMANTIC_RULES``; each schema's description names them). A
schema-valid request may be refused for one of them, so 422 is an expected answer to the POST
operations' positive data. But only for them: the check :func:`refused_only_beyond_the_schema`
(loaded into schemathesis as its hooks, ``SCHEMATHESIS_HOOKS`` = this file) fails any 422 to
positive data whose message is not one of :data:`BEYOND_SCHEMA`'s.

The server plans with ``--time-limit 0.5`` so that every /plan answers within seconds; schemathesis
draws few examples per operation (:data:`MAX_EXAMPLES`) from a fixed seed (:data:`SEED`), without
its stateful phase (its scenarios are mostly the same POSTs again, at a minute's cost here)."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

#: The 422 messages a schema-valid body may get, by the field they name: each is a rule of
#: ``app.service.SEMANTIC_RULES`` (rules between numbers, about rooms, or of a TOML text's contents).
#: A 422 naming any other field, or with any other message (a missing key, a bound, an enum), means
#: the schema is looser than the service: it should state that rule.
BEYOND_SCHEMA = {
    "situation": (
        r"has zero or negative size",    # a box's x and z increase ...
        r"a box must be at least",       # ... by at least MIN_SOLID_SIZE
        r"contains the shoulder",        # the shoulder outside every box
        r"leave no room for the ball",   # a basket's walls leave room for the ball
        r" is impossible: ",             # walls crossing, a floor or ceiling the arm cannot clear, speeds too
                                         # low, a basket under a box or above the ceiling
        r"its TOML file would be",       # a situation exported as TOML fits in 64 KiB
    ),
    "target": (
        r"lies inside a solid",          # the target's landing window is not wholly under solids
    ),
    "budget": (
        r"less than one population",     # the budget holds at least one population
    ),
    "max_updates": (
        r"evaluations, more than this service's",  # ... and max_updates x popsize (no budget) at most the limit
    ),
    # /import/situation: the TOML text's contents are a situation's keys; JSON Schema states only its length
    "toml": (r"",),
}
#: Without a target, a /plan's target is the basket's centre, which must lie in the target range.
DEFAULT_TARGET = r"is outside (the task's target range|the range the generator was trained on)"

SEED = 30
MAX_EXAMPLES = 5
#: Seconds one /plan may search (``throwing serve --time-limit``), and the longest any answer may take
#: (a plan's search, then its check on MuJoCo, on a loaded 2-core machine).
TIME_LIMIT = 0.5
MAX_RESPONSE_TIME = 30


def beyond_the_schema(body, detail) -> list[str]:
    """The messages of a 422's `detail` that name no rule beyond the schema (empty: all do)."""
    if not isinstance(detail, list) or not detail:
        return [f"not a list of field errors: {str(detail)[:300]}"]
    out = []
    for d in detail:
        loc, msg = d.get("loc") or [], str(d.get("msg"))
        field = loc[1] if len(loc) >= 2 and loc[0] == "body" else None
        rules = BEYOND_SCHEMA.get(field, ())
        if field == "target" and isinstance(body, dict) and body.get("target") is None:
            rules += (DEFAULT_TARGET,)
        if not any(re.search(r, msg) for r in rules):
            out.append(f"{loc}: {msg}")
    return out


def refused_only_beyond_the_schema(ctx, response, case):
    """schemathesis check: a 422 to a schema-valid request names only rules beyond the schema."""
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive or response.status_code != 422:
        return None
    try:
        detail = response.json().get("detail")
    except (ValueError, AttributeError):
        detail = response.text[:300]
    wrong = beyond_the_schema(case.body, detail)
    if wrong:
        raise AssertionError("a schema-valid request was refused for a rule the schema could state: "
                             + "; ".join(wrong))
    return None


if __name__ == "_schemathesis_hooks":  # loaded by schemathesis (SCHEMATHESIS_HOOKS): register the check
    import schemathesis

    schemathesis.check(refused_only_beyond_the_schema)

import pytest  # noqa: E402

pytest.importorskip("fastapi", reason="the optional package fastapi is not installed")
pytest.importorskip("uvicorn", reason="the optional package uvicorn is not installed")
pytest.importorskip("schemathesis", reason="the test package schemathesis is not installed")

#: schemathesis' settings beyond its command line: 422 is an expected answer to the POST operations'
#: positive data (their rules beyond the schema; the check above judges each 422). GET /situations
#: takes no input and answers in 2-3 s on a loaded machine (230 situations): the fuzzing phase's one
#: request checks it, without the coverage phase's two more.
CONFIG = """\
[[operations]]
include-method = "POST"
checks.positive_data_acceptance.expected-statuses = ["2xx", "3xx", "401", "403", "404", "409", "429", "5xx", "422"]

[[operations]]
include-name = "GET /situations"
phases.coverage.enabled = false
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url, timeout=10):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return json.loads(r.read())


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """One ``throwing serve --workers 1 --archive none --time-limit 0.5`` on a free port: its base URL.
    Stopped (SIGTERM, then SIGKILL) at the end; its workers die with it."""
    port = _free_port()
    log = tmp_path_factory.mktemp("serve") / "serve.log"
    env = {**os.environ, "MUJOCO_GL": "osmesa", "THROWING_THREADS": "1"}
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "throwing", "serve", "--port", str(port), "--workers", "1",
                                 "--archive", "none", "--time-limit", str(TIME_LIMIT)],
                                env=env, stdout=out, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 180
        while True:
            if proc.poll() is not None:
                pytest.fail("throwing serve exited: " + log.read_text()[-3000:])
            try:
                if _get(url + "/health").get("status") == "ok":
                    break
            except OSError:
                pass
            if time.time() > deadline:
                pytest.fail("throwing serve did not answer /health within 180 s: " + log.read_text()[-3000:])
            time.sleep(0.2)
        yield url
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=20)


def _schemathesis() -> str:
    exe = Path(sys.executable).with_name("schemathesis")
    return str(exe) if exe.exists() else "schemathesis"


def schemathesis_command(url) -> list[str]:
    """The schemathesis run: every check, few examples per operation, a fixed seed, bounded requests."""
    return [_schemathesis(), "--config-file", "schemathesis.toml", "--no-color", "run", f"{url}/openapi.json",
            "--checks", "all", "--phases", "examples,coverage,fuzzing", "--max-examples", str(MAX_EXAMPLES),
            "--seed", str(SEED), "--workers", "1", "--request-timeout", str(MAX_RESPONSE_TIME + 10),
            "--max-response-time", str(MAX_RESPONSE_TIME), "--generation-database", "none",
            "--suppress-health-check", "too_slow", "--report", "json", "--report-dir", "report"]


def test_the_check_passes_only_rules_beyond_the_schema():
    """The check of the schemathesis run is no blanket pass for 422: a bound, a missing field or an
    enum the schema could state fails it; a rule between numbers passes."""
    def refused(field, msg, body=None):
        return beyond_the_schema(body or {}, [{"loc": ["body", field], "msg": msg, "type": "value_error"}])

    # what the schema states (or should): each is a failure
    assert refused("situation", "situation: key 'behind_x_min' = 6.85e+16 m is outside the workspace (within 10 m "
                                "of the origin)")
    assert refused("situation", "Field required")
    assert refused("popsize", "must be <= 128 on the mujoco backend here, got 4096")
    assert refused("target", "1.6 m is outside the task's target range [0.8, 1.4] m", {"target": 1.6})
    assert beyond_the_schema({}, {"not": "a list"}) and beyond_the_schema({}, [])
    # rules between numbers, rooms and TOML texts: beyond JSON Schema
    assert not refused("situation", "situation: the basket's walls (x = [0.005, 0.055]) leave no room for the ball "
                                    "(its inside must be wider than 0.05 m)")
    assert not refused("situation", "situation: box[0] has zero or negative size (x = [0.5, 0.4], z = [0.0, 0.1]; "
                                    "each pair must increase)")
    assert not refused("target", "1.6 m is outside the task's target range [0.8, 1.4] m", {"situation": "x"})
    assert not refused("toml", "the TOML is not valid TOML: Invalid statement (at line 1, column 1)")


def test_every_builtin_situation_is_valid_by_the_schema(server):
    """The stricter schema still takes every situation the service lists (the studio sends them back)."""
    jsonschema_rs = pytest.importorskip("jsonschema_rs")  # schemathesis' own validator
    situation = _get(server + "/openapi.json")["components"]["schemas"]["Situation"]
    validator = jsonschema_rs.Draft202012Validator(situation)
    listed = _get(server + "/situations")
    assert len(listed) > 100
    bad = [(s["name"], e.message[:200]) for s in listed for e in validator.iter_errors(s["situation"])]
    assert not bad, bad[:5]


def test_schemathesis_finds_no_failure(server, tmp_path):
    (tmp_path / "schemathesis.toml").write_text(CONFIG)
    env = {**os.environ, "SCHEMATHESIS_HOOKS": str(Path(__file__).resolve()), "NO_COLOR": "1"}
    run = subprocess.run(schemathesis_command(server), cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    output = run.stdout + run.stderr
    reports = sorted((tmp_path / "report").glob("*.json"))
    assert reports, output[-6000:]
    report = json.loads(reports[-1].read_text())
    assert run.returncode == 0 and not report["failures"] and not report["errors"], output[-8000:]
    # every operation was tested, with schema-valid data answered 2xx on each
    assert report["operations"]["tested"] == report["operations"]["selected"] == 8, output[-3000:]
    accepted = {op: sum(v.get("accepted", 0) for v in phases.values()) for op, phases in report["valid_rates"].items()}
    assert len(accepted) == 8 and all(accepted.values()), accepted
