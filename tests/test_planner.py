"""The planner's archive: screening against a room, answers without a generator, plans recorded and
read back, and an archive that survives a killed service."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from throwing import analytic, fileio, objective, situation


@pytest.fixture(scope="module")
def small_archive(valid_motions):
    from search.archive import Archive

    th, w = valid_motions
    return Archive(fileio.flatten(th, w), cache=False)


def test_screening_ranks_by_the_exact_objective(small_archive):
    from throwing.cells import cell_situation

    s = cell_situation(situation.from_dict({"name": "f", "box": [{"x": [0.7, 0.74], "z": [0.0, 0.4]}]}))
    idx, f, vt = small_archive.screen(s, 1.0, k=64)
    assert len(idx) and (np.diff(f + vt) >= -1e-12).all()
    th, w = fileio.unflatten(small_archive.motions[idx])
    th, w = np.ascontiguousarray(th), np.ascontiguousarray(w)
    sim = analytic.simulate(th, w)
    want, _ = objective.evaluate(th, w, s, landing_x=sim["landing_x"], target=1.0, sim=sim)
    np.testing.assert_allclose(f, np.where(np.isfinite(want), want, np.inf), rtol=1e-12, atol=1e-12)


def test_features_say_zero_only_where_the_objective_is_zero(small_archive):
    from search.archive import screen_scores

    for body in ({"box": [{"x": [0.7, 0.74], "z": [0.0, 0.4]}]}, {"ceiling_z": 1.3},
                 {"box": [{"x": [-0.4, 0.5], "z": [1.3, 1.6]}], "behind_x_min": -0.1, "velocity_max": [2, 2, 2]}):
        s = situation.from_dict({"name": "r", "landing_tolerance": 0.3, **body})
        score = screen_scores(small_archive.features, s, 1.0)
        zero = np.flatnonzero(score == 0)
        assert len(zero) >= 5, body
        th, w = fileio.unflatten(small_archive.motions[zero])
        th, w = np.ascontiguousarray(th), np.ascontiguousarray(w)
        sim = analytic.simulate(th, w)
        f, _ = objective.evaluate(th, w, s, landing_x=sim["landing_x"], target=1.0, sim=sim)
        assert (f == 0).all(), body  # a screen of 0 is a certain 0


def test_an_archive_hit_needs_no_generator():
    from search import engine
    from training.generators import LazyGenerator

    gen = LazyGenerator()
    res, _ = engine.search(situation.load("l1"), 1.0, generator=gen, seed=0)
    assert res.solved and res.judged["source"] == "archive" and gen._loaded is None
    assert res.evaluations == res.judged["verified"] <= 3  # MuJoCo's judgement is what it cost


def test_a_cold_plan_from_the_archive_imports_no_torch():
    code = ("import sys; from app.cli import main; rc = main(['search', '--situation', 'l1', '--target', '1.0', "
            "'--quiet']); print('TORCH' if 'torch' in sys.modules else 'NO-TORCH', rc)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "MUJOCO_GL": "osmesa"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "NO-TORCH 0", r.stdout


def test_plans_are_recorded_and_join_the_archive(cli, tmp_path):
    from search import archive as archive_mod
    from search.plan_store import PlanStore

    db = tmp_path / "a.sqlite"
    r = cli("search", "--situation", "l1", "--target", "1.0", "--quiet", "--json", "--archive", db)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["archive_id"] == 1
    with PlanStore(db) as store:
        assert store.count() == 1 and store.count(clean=True) == int(bool(out["clean_on_mujoco"]))
        arch = archive_mod.Archive.load(store=store)
        assert arch.plans == store.count(clean=True) and len(arch) == 30_000 + arch.plans
        row = store.rows()[0]
        assert len(row["motion"]) == 33 and row["target"] == 1.0 and row["method"] == "plan"
        assert row["landing_x"] == pytest.approx(out["landing_x"])
    r = cli("archive", "list", "--archive", db, "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["rows"][0]["id"] == 1


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_archive_survives_a_killed_service(tmp_path):
    """SIGKILL of `throwing serve` while it records plans: the archive opens, passes SQLite's integrity
    check and holds every plan whose answer came back."""
    pytest.importorskip("fastapi")
    import httpx

    from search.plan_store import PlanStore

    db = tmp_path / "a.sqlite"
    port = _free_port()
    p = subprocess.Popen([sys.executable, "-m", "throwing", "serve", "--port", str(port), "--threads", "--workers", "2",
                          "--archive", str(db)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "MUJOCO_GL": "osmesa"}, start_new_session=True)
    answered = 0
    try:
        line = p.stdout.readline()
        assert "studio at" in line, line + p.stderr.read()
        body = {"situation": "l1", "target": 1.0, "trajectories": False}
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as c:
            t0 = time.time()
            while answered < 6 and time.time() - t0 < 120:
                r = c.post("/plan", json={**body, "seed": answered})
                assert r.status_code == 200, r.text
                answered += 1
        # more plans in flight, then the kill
        import threading

        def fire(k):
            try:
                httpx.post(f"http://127.0.0.1:{port}/plan", json={**body, "seed": 100 + k}, timeout=30)
            except httpx.HTTPError:
                pass

        threads = [threading.Thread(target=fire, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        time.sleep(0.3)
        os.killpg(p.pid, signal.SIGKILL)
        for t in threads:
            t.join(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.communicate(timeout=30)
    with PlanStore(db) as store:
        assert store.integrity() == "ok"
        assert store.count() >= answered
        assert all(len(r["motion"]) == 33 for r in store.rows(limit=0))


def test_two_threads_refreshing_the_archive_add_each_plan_once(small_archive, monkeypatch):
    """The service's --threads searches refresh one archive: a flood of /plan answered 500 when two
    refreshes interleaved (fields of two lengths in one Features). A first refresh that is slow to
    compute its new plans' features shows it: unlocked, a second one adds the same plan meanwhile."""
    import threading

    import search.archive as archive_module
    from search.archive import Archive

    arch = Archive(small_archive.motions[:50], cache=False)
    extra = small_archive.motions[50:51]
    second, compute = threading.Event(), archive_module.features
    calls = []

    def slow_features(motions, spec):
        calls.append(1)
        if len(calls) == 1:
            second.wait(0.5)  # a second refresh gets here meanwhile, unless the first holds a lock
        else:
            second.set()
        return compute(motions, spec)

    class Store:
        def motions(self, clean_only, since_id):
            ids = np.array([7]) if since_id < 7 else np.zeros(0, dtype=np.int64)
            return ids, extra[:len(ids)], None, None

    monkeypatch.setattr(archive_module, "features", slow_features)
    arch.store, arch.last_plan = Store(), 0
    threads = [threading.Thread(target=arch.refresh) for _ in range(2)]
    for t in threads:
        t.start()
        time.sleep(0.05)
    for t in threads:
        t.join()
    assert len(arch) == 51 and arch.plans == 1
    assert all(len(getattr(arch.features, n)) == 51 for n in ("landing", "min_x", "valid"))
    idx, f, _ = arch.screen(situation.load("l1"), 1.0)
    assert idx.max() < 51 and len(idx) == len(f)
