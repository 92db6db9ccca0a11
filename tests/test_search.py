"""Situations, the objective terms, and the CMA-ES search (latent and action space).

The latent-space tests use a stand-in generator (search.standin) so they never depend on a
trained model being good; the command-line tests use the action space, which needs no model.
"""

import json
import math

import numpy as np
import pytest

from search import engine
from throwing import objective, situation as situations
from throwing.situation import Situation
from search.standin import StandInGenerator
from app import cli
from throwing import analytic
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC

K = DEFAULT_SPEC.n_samples - 1  # the objective sums over t = 0 .. T - dt


# ------------------------------------------------------------------ situations
def test_builtins_load():
    assert {"l1", "l2", "compare"} <= set(situations.builtin_names())
    l1, l2, c = situations.load("l1"), situations.load("l2"), situations.load("compare")
    assert l1.velocity_max == (1.5, 1.5, 1.3) and l1.floor_min_height == 0.2 and l1.behind_x_min == -0.1
    assert l1.front_x_max is None and l2.front_x_max == 0.5 and l2.behind_x_min is None
    assert c.landing_tolerance == 0.1 and c.behind_x_min == -0.1 and l1.joint_angle_weight == 10


def test_situations_command_lists_builtins(capsys):
    assert cli.main(["situations", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} >= {"l1", "l2", "compare"}
    assert all(r["description"] and r["keys"] for r in rows)


@pytest.mark.parametrize("text, needle", [
    ("floor_min_hieght = 0.2\n", "floor_min_hieght"),
    ("floor_min_height = 'low'\n", "floor_min_height"),
    ("velocity_max = [1.0, 2.0]\n", "velocity_max"),
    ("landing_tolerance = true\n", "landing_tolerance"),
    ("name = 3\n", "name"),
    ("floor_min_height = = 1\n", "not valid TOML"),
])
def test_bad_situation_files_name_the_key(tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(UserError, match=needle):
        situations.load(p)


def test_custom_situation_file(tmp_path):
    p = tmp_path / "wall.toml"
    p.write_text("behind_x_min = -0.2\nfloor_min_height = 0.3\n")
    s = situations.load(p)
    assert s.name == "wall" and s.behind_x_min == -0.2 and s.velocity_max is None


# ------------------------------------------------------------------ penalty terms by hand
def _static(q0, k=5):
    """Hand-made trajectory: constant joint angles q0 (3,), zero speed, k samples."""
    q = np.repeat(np.asarray(q0, float)[None, :, None], k, axis=2)
    return q, np.zeros_like(q)


def _terms(q, qd, pts, **kw):
    return objective.penalty_terms(q, qd, pts, Situation(**kw))


def test_joint_angle_term_weighted_hinge():
    hi = DEFAULT_SPEC.array("joint_max")
    lo = DEFAULT_SPEC.array("joint_min")
    q, qd = _static([0.0, 0.0, 0.0])
    q[0, 0, 1] = hi[0] + 0.1  # 0.1 rad above at one sample
    q[0, 2, 3] = lo[2] - 0.05  # 0.05 rad below at another
    pts = np.zeros((1, 3, 2, 5)) + 0.5
    t = _terms(q, qd, pts)
    assert t["joint_angle"][0] == pytest.approx(10 * 0.15)
    assert _terms(q, qd, pts, joint_angle_weight=1.0)["joint_angle"][0] == pytest.approx(0.15)
    assert t["velocity"][0] == t["floor"][0] == t["behind"][0] == t["front"][0] == 0


def test_velocity_term_symmetric_hinge():
    q, qd = _static([0.0, 0.0, 0.0])
    qd[0, 0, 0] = 2.0  # 0.5 above 1.5
    qd[0, 2, 4] = -1.7  # 0.4 beyond -1.3
    qd[0, 1, 2] = 1.49  # inside
    pts = np.zeros((1, 3, 2, 5)) + 0.5
    assert _terms(q, qd, pts, velocity_max=(1.5, 1.5, 1.3))["velocity"][0] == pytest.approx(0.9)
    assert _terms(q, qd, pts)["velocity"][0] == 0  # no velocity_max: term off


def test_point_terms_floor_behind_front():
    q, qd = _static([0.0, 0.0, 0.0])
    pts = np.zeros((1, 3, 2, 5))
    pts[:, :, 0] = 0.2  # x
    pts[:, :, 1] = 0.6  # z
    pts[0, 2, 1, 0] = 0.1  # tip 0.1 below a 0.2 floor
    pts[0, 0, 1, 3] = 0.15  # elbow 0.05 below
    pts[0, 1, 0, 2] = -0.3  # wrist 0.2 behind x = -0.1
    pts[0, 2, 0, 4] = 0.7  # tip 0.2 in front of x = 0.5
    t = _terms(q, qd, pts, floor_min_height=0.2, behind_x_min=-0.1, front_x_max=0.5)
    assert t["floor"][0] == pytest.approx(0.15)
    assert t["behind"][0] == pytest.approx(0.2)
    assert t["front"][0] == pytest.approx(0.2)


def test_kinematic_terms_of_a_static_motion_sum_over_t_0_to_T_minus_dt():
    # Arm held tilted back at 105 deg, straight: elbow/wrist/tip x = -L cos(75 deg) cumulative.
    th = np.array([[math.radians(105.0), 0.0, 0.0]])
    w = np.zeros((1, 3, DEFAULT_SPEC.n_primitives))
    L = np.cumsum(DEFAULT_SPEC.link_lengths)
    x = L * math.cos(math.radians(105.0))
    want = np.maximum(-0.1 - x, 0).sum() * K
    t = objective.kinematic_terms(th, w, Situation(behind_x_min=-0.1))
    assert t["behind"][0] == pytest.approx(want)
    assert t["joint_angle"][0] == 0  # 105 deg is the limit itself
    th2 = th.copy()
    th2[0, 0] = math.radians(106.0)
    t2 = objective.kinematic_terms(th2, w, Situation())
    assert t2["joint_angle"][0] == pytest.approx(10 * math.radians(1.0) * K)


def test_landing_term_once_per_motion():
    s = Situation(landing_tolerance=0.1)
    got = objective.landing_term(np.array([0.8, 1.05, 1.3, np.nan]), 1.0, s)
    np.testing.assert_allclose(got, [0.1, 0.0, 0.2, 0.9])


# ------------------------------------------------------------------ the tanh mapping
def test_tanh_mapping_bounds_and_is_what_the_generator_sees():
    y = np.array([[-50.0, -1.0, 0.0, 1.0, 50.0]])
    z = engine.tanh_map(y)
    assert np.all(np.abs(z) <= 1) and z[0, 2] == 0 and np.all(np.diff(z[0]) >= 0)
    np.testing.assert_allclose(z, np.tanh(y))

    class Recorder:
        latent_dim, target_range = 5, (0.8, 1.4)

        def generate(self, z, target):
            self.z, self.target = z, target
            return np.zeros((len(z), 3)), np.zeros((len(z), 3, DEFAULT_SPEC.n_primitives))

    g = Recorder()
    engine.LatentSpace(g, 1.1).decode(y)
    np.testing.assert_allclose(g.z, np.tanh(y))
    np.testing.assert_allclose(g.target, [1.1])


# ------------------------------------------------------------------ the search
@pytest.fixture(scope="module")
def standin():
    from tests.conftest import random_motions

    th, w = random_motions(60_000, seed=123)
    r = analytic.simulate(th, w)
    v = r["valid"]
    return StandInGenerator(th[v], w[v], r["landing_x"][v], latent_dim=4, bin_width=0.06)


EASY = Situation(name="easy", velocity_max=(3.0, 3.0, 3.0), floor_min_height=0.1)
IMPOSSIBLE = Situation(name="impossible", floor_min_height=5.0)  # the shoulder is at 0.9 m


def test_latent_search_solves_an_easy_situation_in_a_few_updates(standin):
    res, _ = engine.search(EASY, 1.0, space="latent", generator=standin, seed=3, max_updates=20)
    assert res.solved and res.objective == 0 and res.valid and res.updates <= 5
    assert res.stop_reason == "solved" and abs(res.landing_x - 1.0) <= 0.06
    # the motion returned is exactly the one scored
    r = analytic.simulate(res.theta_init, res.weights)
    assert r["landing_x"][0] == pytest.approx(res.landing_x) and r["valid"][0]
    tot, _ = objective.evaluate(res.theta_init, res.weights, EASY, landing_x=r["landing_x"], target=1.0)
    assert tot[0] == 0


def test_action_search_solves_the_easy_situation(standin):
    res, sp = engine.search(EASY, 1.0, space="action", seed=1, max_updates=50)
    assert res.solved and res.objective == 0 and res.valid
    np.testing.assert_allclose(sp.decode(sp.encode(res.theta_init, res.weights))[0], res.theta_init)


def test_budget_exhausted_returns_best_motion(standin):
    for space in ("latent", "action"):
        res, _ = engine.search(IMPOSSIBLE, 1.0, space=space, generator=standin, seed=0, max_updates=4)
        assert not res.solved and np.isfinite(res.objective) and res.objective > 0
        assert res.updates <= 4 and res.theta_init.shape == (1, 3)
        assert res.weights.shape == (1, 3, DEFAULT_SPEC.n_primitives)


def test_nan_objective_counts_as_inf_and_search_goes_on(standin):
    class Flaky:
        latent_dim, target_range = standin.latent_dim, standin.target_range

        def generate(self, z, target):
            th, w = standin.generate(z, target)
            th = th.copy()
            th[z[:, 0] > 0] = np.nan  # half of the candidates break
            return th, w

    res, _ = engine.search(EASY, 1.0, space="latent", generator=Flaky(), seed=5, max_updates=30, method="cma")
    assert res.solved and np.isfinite(res.theta_init).all()
    assert np.isinf(res.history["median"]).any() or np.isinf(res.history["best"]).sum() == 0
    ev = engine.Evaluator(EASY, 1.0)
    th = np.array([[np.nan, 0, 0], [0.3, 0.3, 0.0]])
    f, *_ = ev(th, np.zeros((2, 3, DEFAULT_SPEC.n_primitives)))
    assert np.isinf(f[0]) and np.isfinite(f[1])


def test_same_seed_same_result(standin):
    a, _ = engine.search(situations.load("compare"), 1.0, space="action", seed=7, max_updates=6, method="cma")
    b, _ = engine.search(situations.load("compare"), 1.0, space="action", seed=7, max_updates=6, method="cma")
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.history["best"], b.history["best"])
    c, _ = engine.search(situations.load("compare"), 1.0, space="action", seed=8, max_updates=6, method="cma")
    assert not np.array_equal(a.history["best"], c.history["best"])
    d1, _ = engine.search(EASY, 1.2, space="latent", generator=standin, seed=2, max_updates=6, method="cma")
    d2, _ = engine.search(EASY, 1.2, space="latent", generator=standin, seed=2, max_updates=6, method="cma")
    np.testing.assert_array_equal(d1.extra["y"], d2.extra["y"])
    p1, _ = engine.search(EASY, 1.2, space="latent", generator=standin, seed=2, max_updates=6)  # the planner
    p2, _ = engine.search(EASY, 1.2, space="latent", generator=standin, seed=2, max_updates=6)
    np.testing.assert_array_equal(p1.weights, p2.weights)
    assert p1.evaluations == p2.evaluations and p1.judged == p2.judged


def test_target_outside_generator_range(standin):
    with pytest.raises(UserError, match="outside"):
        engine.search(EASY, 1.6, space="latent", generator=standin)
    with pytest.raises(UserError, match="finite"):
        engine.search(EASY, float("nan"), space="latent", generator=standin)


# ------------------------------------------------------------------ the command line
def test_cli_budget_exhausted_exit_1_writes_best(tmp_path, capsys):
    sit = tmp_path / "hard.toml"
    sit.write_text("floor_min_height = 1.19\n")  # the elbow reaches 1.2 m at most: hard, not impossible on its face
    out = tmp_path / "m.npz"
    rc = cli.main(["search", "--situation", str(sit), "--target", "1.0", "--space", "action", "--method", "cma",
                   "--max-updates", "3", "--out", str(out), "--json", "--quiet"])
    assert rc == 1
    s = json.loads(capsys.readouterr().out)
    assert s["solved"] is False and s["updates"] == 3 and s["evaluations"] == 3 * 64
    for key in ("objective", "seconds", "landing_x", "target", "seed", "landing_x_analytic"):
        assert key in s
    d = np.load(out)
    assert d["theta_init"].shape == (1, 3) and d["weights"].shape == (1, 3, DEFAULT_SPEC.n_primitives)
    assert len(d["history_best"]) == 3


def test_cli_solved_exit_0_and_deterministic(tmp_path, capsys):
    sit = tmp_path / "easy.toml"
    sit.write_text("velocity_max = [3.0, 3.0, 3.0]\nfloor_min_height = 0.1\n")
    outs = []
    for i in range(2):
        out = tmp_path / f"m{i}.npz"
        rc = cli.main(["search", "--situation", str(sit), "--target", "1.0", "--space", "action", "--method", "cma",
                       "--seed", "4", "--max-updates", "60", "--out", str(out), "--json", "--quiet",
                       "--plot", str(tmp_path / f"c{i}.png")])
        assert rc == 0
        outs.append(np.load(out))
        s = json.loads(capsys.readouterr().out)
        assert s["solved"] and s["objective"] == 0
    np.testing.assert_array_equal(outs[0]["weights"], outs[1]["weights"])
    assert (tmp_path / "c0.png").stat().st_size > 0


def test_cli_without_out_prints_and_writes_nothing(tmp_path, capsys, monkeypatch):
    # The issue's own command line: `throwing search --situation FILE --target D`, no other flag.
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["search", "--situation", "l2", "--target", "1.0", "--quiet", "--no-verify"])
    out = capsys.readouterr().out
    assert rc == 0 and "l2 / latent: solved" in out and "->" not in out
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, needle", [
    (["--situation", "nosuch"], "neither a built-in"),
    (["--situation", "BADFILE"], "unknown key"),
    (["--situation", "compare", "--target", "2.5"], "outside"),
    (["--situation", "compare", "--target", "nan"], "finite"),
    (["--situation", "compare", "--popsize", "1"], "popsize"),
    (["--situation", "compare", "--max-updates", "0"], "max-updates"),
    (["--situation", "compare", "--backend", "bullet"], "invalid choice: 'bullet'"),
    (["--situation", "compare", "--seed", "-1"], "seed"),
    (["--situation", "compare", "--out", "/nonexistent/dir/m.npz"], "does not exist"),
])
def test_cli_bad_input_exit_2_one_line_nothing_written(tmp_path, capsys, args, needle):
    bad = tmp_path / "bad.toml"
    bad.write_text("wall = 1\n")
    args = [str(bad) if a == "BADFILE" else a for a in args]
    out = tmp_path / "m.npz"
    full = ["search", "--space", "action", "--quiet", "--max-updates", "2"]
    if "--target" not in args:
        full += ["--target", "1.0"]
    if "--out" not in args:
        full += ["--out", str(out)]
    try:
        rc = cli.main(full + args)
    except SystemExit as e:  # argparse's own type errors (e.g. a negative --seed) exit directly
        rc = e.code
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_cli_search_reports_its_updates_on_stderr(cli, tmp_path):
    out = tmp_path / "m.npz"
    proc = cli("search", "--situation", "compare", "--target", "1.0", "--space", "action", "--method", "cma",
               "--max-updates", "2", "--out", out)
    assert proc.returncode in (0, 1)
    assert "update    1" in proc.stderr and "sigma" in proc.stderr
    assert out.exists()


def test_the_memory_check_counts_the_largest_population_that_can_run(monkeypatch):
    """popsize doubled per restart while it fits the budget (a restart runs only where its doubled
    population fits in what is left): the planner's 6 restarts of 4,096 with a budget of 196,608 reach
    at most 131,072 candidates (4,096 x 2^5), not 262,144 (the second re-check's 24 GiB refusal of a
    request the schema allows) nor the budget itself (the ninth's)."""
    from throwing import fileio

    asked = []
    monkeypatch.setattr(fileio, "check_memory", lambda n, what: asked.append((n, what)))
    engine.check_population(4096, 6, 196_608)
    engine.check_population(64, 2)
    engine.check_population(4096, 0, 100)  # one population is always asked for
    per = engine.BYTES_PER_CANDIDATE
    assert [n // per for n, _ in asked] == [131_072, 256, 4096]
    assert "131,072 candidates" in asked[0][1]
