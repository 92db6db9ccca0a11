"""`throwing suite`: a tiny suite through the CLI on both executors, evaluation counting, resume."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import main_cli, run_cli
from search import baselines, engine, suite
from throwing import situation as situations
from throwing import fileio

CELLS = ["plain@0.82", "l2@0.90"]
METHODS = ["latent-flow", "action-centre", "dataset-refine3"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A small training dataset for the witnesses, the lookup and the distances."""
    path = tmp_path_factory.mktemp("suite") / "data.npz"
    main_cli("data", "--size", 1500, "--seed", 0, "--out", path, "--quiet", env={"THROWING_THREADS": "1"}, check=0)
    return path


_cli = main_cli


def _suite(cli, out, data, *extra, seeds=2, budget=512, methods=METHODS):
    return cli("suite", "--cells", *CELLS, "--methods", *methods, "--seeds", seeds, "--budget", budget,
               "--data", data, "--out-dir", out, "--quiet", *extra)


def _runs(out):
    """{relative path: run dict without the wall seconds} of a suite folder."""
    res = {}
    for p in sorted(Path(out, "runs").rglob("*.json")):
        r = json.loads(p.read_text())
        r.pop("seconds")
        res[str(p.relative_to(out))] = r
    return res


@pytest.fixture(scope="module")
def reference(tmp_path_factory, dataset):
    """The tiny suite run in one process (--workers 1): (out dir, its JSON summary)."""
    out = tmp_path_factory.mktemp("suite") / "one"
    r = _suite(_cli, out, dataset, "--workers", 1, "--json")
    assert r.returncode == 0, r.stderr
    return out, json.loads(r.stdout)


def test_tiny_suite_one_process(reference):
    out, res = reference
    assert [c["cell"] for c in res["cells"]] == ["l2@0.90", "plain@0.82"]  # the battery's order
    assert len(_runs(out)) == len(CELLS) * len(METHODS) * 2
    for row in res["rows"]:
        assert row["runs"] == 2 and 0 <= row["solved"] <= 2
        assert row["evaluations_spent"] <= 2 * 512  # never over budget
        if row["solved"]:  # ERT: evaluations spent by all runs / solved runs
            assert row["ert"] * row["solved"] == pytest.approx(row["evaluations_spent"])
    # plain@0.82 is easy: the flow's latent search solves it within the budget on both seeds
    assert next(r for r in res["rows"] if r["method"] == "latent-flow" and r["cell"] == "plain@0.82")["solved"] == 2
    assert json.loads((out / "suite.json").read_text())["rows"] == res["rows"]
    md = (out / "SUITE.md").read_text()
    assert "## All cells" in md and "`dataset-refine3`" in md
    for f in ("ecdf.png", "heatmap.png", "sheet.png"):
        assert (out / "figures" / "suite-analytic" / f).stat().st_size > 1000


def test_tiny_suite_pool_same_results(cli, tmp_path, dataset, reference):
    out = tmp_path / "pool"
    r = _suite(cli, out, dataset, "--workers", 3, "--no-verify")  # more workers than this machine's 2 cores
    assert r.returncode == 0, r.stderr
    assert _runs(out) == _runs(reference[0])


def test_tiny_suite_ray_same_results(tmp_path, dataset, reference):
    pytest.importorskip("ray")
    out = tmp_path / "ray"  # a process of its own: Ray's local cluster and its state are process-wide
    r = _suite(run_cli, out, dataset, "--executor", "ray", "--workers", 2, "--no-verify")
    assert r.returncode == 0, r.stderr
    assert _runs(out) == _runs(reference[0])


def test_local_executor_without_ray(tmp_path, dataset, monkeypatch):
    """The local path never imports Ray; --executor ray without it is a one-line error."""
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails, as where it is not installed
    base = ["suite", "--cells", "plain@0.82", "--methods", "action-centre", "--seeds", "1",
            "--budget", "128", "--data", dataset, "--quiet", "--no-verify", "--workers", "1"]
    r = main_cli(*base, "--out-dir", tmp_path / "a")
    assert r.returncode == 0, r.stderr
    r = main_cli(*base, "--out-dir", tmp_path / "b", "--executor", "ray")
    assert r.returncode == 2 and "Ray" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "b" / "suite.json").exists()


@pytest.mark.parametrize("args, needle", [
    (["--cells", "nope@1.00"], "unknown cell"),
    (["--methods", "latent-nope"], "unknown method"),
    (["--seeds", "0"], "--seeds"),
    (["--budget", "10"], "--budget"),
    (["--budget", "256", "--methods", "dataset-refine3"], "less than one population of dataset-refine3"),
    (["--targets", "2.0"], "outside"),
    (["--situations", "/nonexistent"], "not a folder"),
])
def test_bad_input_one_line(cli, tmp_path, dataset, args, needle):
    r = cli("suite", "--data", dataset, "--out-dir", tmp_path / "o", "--quiet", *args)
    assert r.returncode == 2 and needle in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "o" / "suite.json").exists()


def test_resume_after_interrupt(tmp_path, dataset):
    """A suite killed mid-way keeps its finished runs; the rerun skips them and ends as a fresh one would."""
    out = tmp_path / "s"
    args = ["suite", "--cells", *CELLS, "--methods", "action-literal", "--seeds", "2", "--data", str(dataset),
            "--out-dir", str(out), "--quiet", "--no-verify", "--workers", "1"]
    # the run that crashes: a process of its own, killed
    p = subprocess.Popen([sys.executable, "-m", "throwing", *args], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 120 and not list(out.rglob("runs/**/*.json")):
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)  # a crash: no cleanup of any kind
    p.wait()
    before = {f: f.stat().st_mtime_ns for f in out.rglob("runs/**/*.json")}
    assert 1 <= len(before) < 4, len(before)  # action-literal never solves: each run spends 6,400 evaluations
    for f in before:  # every run file there is complete
        json.loads(f.read_text())
    r = main_cli(*args)
    assert r.returncode == 0, r.stderr
    after = {f: f.stat().st_mtime_ns for f in out.rglob("runs/**/*.json")}
    assert len(after) == 4 and all(after[f] == t for f, t in before.items())
    fresh = tmp_path / "fresh"
    assert main_cli(*[c if c != str(out) else str(fresh) for c in args]).returncode == 0
    assert _runs(out) == _runs(fresh)


def test_a_retrained_generator_is_a_new_run(tmp_path, dataset, monkeypatch):
    """Runs are keyed by the generator's weights, not its name: a retrained checkpoint is searched again."""
    import shutil

    from training import generators

    flow, other = generators.resolve_checkpoint("flow"), generators.resolve_checkpoint("flow-corrected")
    ck = tmp_path / "generator.pt"
    shutil.copy(flow, ck)
    monkeypatch.setattr(generators, "resolve_checkpoint", lambda name: ck)
    monkeypatch.setattr(suite, "_CACHE", {})
    cells = suite.resolve_cells(None, None, ["plain@0.82"])
    method_list = suite.resolve_methods(["latent-flow"])
    kw = dict(seeds=1, budget=128, out_dir=tmp_path / "s", data=dataset, workers=1, progress=False)
    assert suite.run_suite(cells, method_list, **kw).resumed == 0
    assert suite.run_suite(cells, method_list, **kw).resumed == 1  # same weights: resumed
    shutil.copy(other, ck)  # "retrained": other weights under the same name
    suite._CACHE.clear()
    assert suite.run_suite(cells, method_list, **kw).resumed == 0


# ---------------------------------------------------------------------------- counting
class _FixedGenerator:
    """Hand-made generator: every z gives the same motion; claims `refine_steps` refinement steps."""

    latent_dim = 2
    target_range = (0.8, 1.4)

    def __init__(self, th, w, refine_steps=0):
        self.th, self.w, self.refine_steps = th, w, refine_steps

    def generate(self, z, target):
        n = len(z)  # a small z-dependence keeps the fitness from being flat (pycma would stop)
        return np.repeat(self.th, n, 0) + 0.01 * np.asarray(z)[:, :1], np.repeat(self.w, n, 0)


UNSOLVABLE = situations.Situation(name="never", front_x_max=-5.0)  # every arm point is in front of x = -5
ANYWHERE = situations.Situation(name="anywhere", target_role="condition")  # no landing term


def test_counting_latent_cma_with_refinement(valid_motions):
    th, w = valid_motions[0][:1], valid_motions[1][:1]
    ev = engine.Evaluator(UNSOLVABLE, 1.0)
    # 3 refinement steps: 1 + 3 x 2 = 7 simulated motions per candidate, 448 per population of 64;
    # a budget of 1000 holds two populations (896), a third would overrun it.
    res = engine.run_search(engine.LatentSpace(_FixedGenerator(th, w, 3), 1.0), ev, seed=0, max_evaluations=1000,
                            max_updates=1000)
    assert not res.solved and res.updates == 2 and res.evaluations == 896
    res = engine.run_search(engine.LatentSpace(_FixedGenerator(th, w, 0), 1.0), ev, seed=0, max_evaluations=500,
                            max_updates=1000)
    assert res.updates == 7 and res.evaluations == 448  # 7 x 64; no refinement
    with pytest.raises(Exception, match="less than one population"):
        engine.run_search(engine.LatentSpace(_FixedGenerator(th, w, 3), 1.0), ev, max_evaluations=400)


def test_counting_dataset_lookup_and_random_sampling(valid_motions):
    th, w = valid_motions
    th, w = th[:100].copy(), w[:100].copy()
    th[:70] = np.nan  # the first 70 candidates are no motion at all (objective inf)
    ev = engine.Evaluator(ANYWHERE, 1.0)
    res = baselines.dataset_lookup(th, w, np.arange(100), ev, refine_steps=0, budget=6400)
    # population 1 (0..63) holds no solution; population 2 (64..99, 36 candidates) does
    assert res.solved and res.updates == 2 and res.evaluations == 64 + 36
    assert int(res.extra["index"]) >= 70
    res = baselines.dataset_lookup(th, w, np.arange(100), engine.Evaluator(UNSOLVABLE, 1.0), budget=6400)
    assert not res.solved and res.evaluations == 100 and res.stop_reason == "candidates exhausted"
    # with 1 refinement step (3 per candidate) a budget of 250 buys one population of 64 (192)
    res = baselines.dataset_lookup(th, w, np.arange(100), engine.Evaluator(UNSOLVABLE, 1.0), refine_steps=1,
                                   budget=250)
    assert res.evaluations == 192 and res.updates == 1
    gen = _FixedGenerator(valid_motions[0][:1], valid_motions[1][:1], refine_steps=0)
    res = baselines.random_sampling(gen, engine.Evaluator(UNSOLVABLE, 1.0), seed=0, budget=300)
    assert not res.solved and res.evaluations == 256 and res.updates == 4


def test_cell_situation_adds_the_coverage_window():
    from training.coverage import WINDOW

    s = suite.cell_situation(situations.load("l1"))
    assert s.landing_tolerance == WINDOW
    assert suite.cell_situation(situations.load("compare")).landing_tolerance == 0.1
    assert [c[0] for c in suite.preset_cells("paper")] == ["l1@1.00", "l2@1.00", "compare@1.00"]


def test_nearest_distance_is_zero_for_a_stored_throw(valid_motions):
    from search.suite_report import nearest_distance

    x = fileio.flatten(*valid_motions)[:50]
    d = nearest_distance(np.r_[x[3:4], x[3:4] + 0.1], x)
    assert d[0] == pytest.approx(0, abs=1e-6) and 0 < d[1] <= np.sqrt(33 * 0.01) + 1e-9


def test_paper_preset_feeds_the_report(cli, tmp_path, dataset):
    """`make search` / `make report`: the paper's table is the suite's preset, and the report reads it."""
    inputs = tmp_path / "inputs"
    r = cli("suite", "--preset", "paper", "--methods", "latent-flow", "action-centre", "action-literal", "--seeds", 1,
            "--budget", 512, "--data", dataset, "--out-dir", inputs / "search", "--quiet", "--no-verify", "--workers", 1)
    assert r.returncode == 0, r.stderr
    res = json.loads((inputs / "search" / "suite.json").read_text())
    assert [c["cell"] for c in res["cells"]] == ["l1@1.00", "l2@1.00", "compare@1.00"]
    r = cli("report", "--inputs", inputs, "--out", tmp_path / "R.md", "--data", dataset)
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "R.md").read_text()
    assert "| latent vs action space on `compare` (1 seeds, 512 simulated motions each) | 5/5 vs 0/5 solved" in text
    assert "`latent-flow`: " in text and "**compare@1.00**" in text


def test_the_ranking_is_kept_for_the_next_invocation(tmp_path, dataset, monkeypatch):
    from search import suite
    from throwing import situation as S

    sit = suite.cell_situation(S.from_dict({"name": "fence", "box": [{"x": [0.85, 0.9], "z": [0, 0.75]}]}))
    task = {"cell": "fence@1.00", "situation": sit.to_toml_dict(), "target": 1.0, "n": 5, "data": str(dataset),
            "out_dir": str(tmp_path)}
    assert suite._cached_ranking(tmp_path, dataset, sit, 1.0, 5) is None
    assert suite.rank_task(task) == {"cell": "fence@1.00"}
    first = suite._cached_ranking(tmp_path, dataset, sit, 1.0, 5)
    assert first.shape == (5, 33) and len(list((tmp_path / "ranking").glob("*.npz"))) == 1
    np.testing.assert_array_equal(first, suite.dataset_candidates(dataset, sit, 1.0, 5))
    assert suite._cached_ranking(tmp_path, dataset, sit, 1.1, 5) is None  # another cell: not this cache
    (next((tmp_path / "ranking").glob("*.npz"))).write_bytes(b"garbage")  # a damaged cache is redone
    assert suite._cached_ranking(tmp_path, dataset, sit, 1.0, 5) is None


def test_the_command_s_constants_are_the_suite_s():
    """app.commands.suite keeps the suite's budget, bounds and presets without importing the engine."""
    from app.commands import suite as command

    assert command.BUDGET == suite.BUDGET and command.MAX_SEEDS == suite.MAX_SEEDS
    assert command.MAX_WORKERS == suite.MAX_WORKERS and command.PRESET_NAMES == tuple(sorted(suite.PRESETS))


def test_a_batch_that_cannot_be_re_simulated_leaves_the_other_verdicts(monkeypatch):
    """One failed MuJoCo batch (a room's) made the report drop every verdict ("-" in its column)."""
    import numpy as np

    from search import suite_report
    from throwing import situation

    room_a = situation.from_dict({"name": "a", "box": [{"x": [1.5, 1.6], "z": [0, 0.2]}]})
    room_b = situation.from_dict({"name": "b", "box": [{"x": [1.6, 1.7], "z": [0, 0.2]}]})
    runs = [{"cell": c, "motion": [0.0] * 33} for c in ("a@1.00", "a@1.00", "b@1.00")]

    def other_backend_landing(th, w, backend, situation=None, with_contacts=False):
        if situation is not None and situation.name == "b":
            return "mujoco", None, None, "UserError: out of memory", None
        n = len(th)
        return "mujoco", np.ones(n), np.ones(n, bool), None, {"arm_obstacle_contacts": np.zeros(n, int),
                                                              "ball_obstacle_contact": np.zeros(n, bool)}

    monkeypatch.setattr("search.engine.other_backend_landing", other_backend_landing)
    other, x, v, err, contacts = suite_report._verify(runs, "analytic", {"a@1.00": room_a, "b@1.00": room_b})
    assert list(x[:2]) == [1.0, 1.0] and set(err) == {2} and "b: UserError" in err[2]
    assert suite_report._run_error(err, 0) is None and suite_report._run_error(err, 2)
    assert suite_report._error_text(err).startswith("1 runs not re-simulated (b: ")
