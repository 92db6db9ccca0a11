"""Rooms: the target as a window by default, malformed rooms, the random-room distribution, the
certification's bookkeeping, the planner's judge and margins, and "solved" never outside the window."""

import dataclasses
import json

import numpy as np
import pytest

from conftest import bad_cli
from throwing import objective, rooms, situation
from throwing.cells import WINDOW, cell_situation
from throwing.situation import DEFAULT_LANDING_TOLERANCE, Situation, from_dict, room_problem

FENCE_ISSUE = {"name": "fence_issue", "box": [{"x": [0.92, 0.96], "z": [0, 0.8]}]}


# ---------------------------------------------------------------- the target is a window by default
def test_a_situation_without_a_tolerance_has_the_default_window():
    s = from_dict(FENCE_ISSUE)
    assert s.target_role == "window" and s.tolerance == DEFAULT_LANDING_TOLERANCE == WINDOW
    assert s.window(1.1) == pytest.approx((1.07, 1.13))
    assert s.window_dict(1.1) == {"role": "window", "kind": "tolerance", "tolerance": 0.03, "lo": 1.07, "hi": 1.13}
    x = np.array([0.845, 1.1, 1.129, 1.131])
    np.testing.assert_allclose(objective.landing_term(x, 1.1, s), [1.1 - 0.845 - 0.03, 0, 0, 0.001], atol=1e-12)


def test_the_paper_literal_objective_by_name():
    l1 = situation.load("l1")
    assert l1.target_role == "condition" and l1.tolerance is None and l1.window(1.0) is None
    assert situation.load("l2").target_role == "condition"
    np.testing.assert_array_equal(objective.landing_term(np.array([0.5, 1.3]), 1.0, l1), [0, 0])
    # a suite cell always asks for a window, also of the paper's situations
    assert cell_situation(l1).tolerance == WINDOW and cell_situation(l1).target_role == "window"
    with pytest.raises(Exception, match="target_role 'condition' has no landing window"):
        from_dict({"target_role": "condition", "landing_tolerance": 0.05})
    with pytest.raises(Exception, match="target_role"):
        from_dict({"target_role": "anywhere"})
    # the TOML round trip keeps the role; the default one is not written
    assert "target_role" in l1.to_toml() and "target_role" not in from_dict(FENCE_ISSUE).to_toml()
    assert situation.from_dict(situation.parse_toml(l1.to_toml())) == l1


def test_a_basket_is_its_own_window():
    s = from_dict({"basket": {"x": [1.0, 1.12], "height": 0.1}})
    lo, hi = s.window(1.06)
    assert s.tolerance is None and lo == pytest.approx(1.025) and hi == pytest.approx(1.095)
    assert s.window_dict(1.2)["kind"] == "basket"  # the target does not move the basket


def test_engine_target_role_override():
    from search import engine

    s = from_dict(FENCE_ISSUE)
    assert engine.with_target_role(s, "condition").tolerance is None
    assert engine.with_target_role(situation.load("l1"), "window").tolerance == WINDOW
    with pytest.raises(Exception, match="basket"):
        engine.with_target_role(from_dict({"basket": {"x": [1.0, 1.12], "height": 0.1}}), "condition")


# ---------------------------------------------------------------- malformed rooms
def test_malformed_rooms_are_refused_in_one_line():
    with pytest.raises(Exception, match="covers the basket"):
        from_dict({"basket": {"x": [1.0, 1.12], "height": 0.1}, "box": [{"x": [1.02, 1.06], "z": [0.12, 0.4]}]})
    with pytest.raises(Exception, match="below the basket's rim"):
        from_dict({"basket": {"x": [1.0, 1.12], "height": 1.0}, "ceiling_z": 1.0})
    wall = from_dict({"box": [{"x": [1.0, 1.2], "z": [0.0, 0.3]}]})
    assert room_problem(wall, 1.3) is None
    assert "lies inside a solid" in room_problem(wall, 1.1)
    # two boxes covering the window together
    two = from_dict({"box": [{"x": [1.0, 1.1], "z": [0.0, 0.3]}, {"x": [1.1, 1.2], "z": [0.0, 0.1]}]})
    assert "inside a solid" in room_problem(two, 1.1)


def test_a_target_inside_a_solid_is_a_one_line_error(tmp_path):
    toml = tmp_path / "wall.toml"
    toml.write_text('name = "wall"\n[[box]]\nx = [1.0, 1.2]\nz = [0.0, 0.3]\n')
    err = bad_cli(["search", "--situation", str(toml), "--target", "1.1", "--quiet"])
    assert "--target" in err and "inside a solid" in err


def test_a_feasible_looking_but_impossible_room_is_not_solved_not_an_error(cli):
    # a wall right in front of the arm, taller than anything can throw over, the target behind it
    body = {"name": "impossible", "box": [{"x": [0.7, 0.75], "z": [0.0, 2.5]}]}
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "impossible.toml"
        p.write_text(situation.to_toml(body))
        r = cli("search", "--situation", str(p), "--target", "1.0", "--max-evaluations", "640", "--quiet", "--json")
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert out["solved"] is False and out["verdict"] == "not solved" and len(out["window"]) == 5


# ---------------------------------------------------------------- the distribution
def test_the_draw_is_reproducible_and_independent_of_the_count():
    a = rooms.draw(12, seed=5, prefix="t")
    b = rooms.draw(4, seed=5, prefix="t", start=8)
    assert [r.situation for r in a[8:]] == [r.situation for r in b]
    assert [r.situation for r in rooms.draw(12, seed=5, prefix="t")] == [r.situation for r in a]
    assert [r.situation for r in rooms.draw(12, seed=6, prefix="t")] != [r.situation for r in a]


def test_drawn_rooms_are_well_formed_and_cover_the_kinds():
    got = rooms.draw(300, seed=3, prefix="k")
    kinds = {k for r in got for k in r.kinds}
    assert kinds == set(rooms.KINDS)
    assert sum(bool(r.flat) for r in got) > 50
    lo, hi = rooms.DISTRIBUTION.target_range
    for r in got:
        assert lo <= r.target <= hi and room_problem(r.situation, r.target) is None
        assert r.situation.targets == (r.target,) and 1 <= len(r.kinds) <= 3
        assert from_dict(situation.parse_toml(r.situation.to_toml())) == r.situation
        if r.situation.basket is not None:
            assert r.situation.basket.centre == pytest.approx(r.target, abs=1e-3)


def test_the_distribution_is_a_documented_frozen_dataclass():
    d = rooms.DISTRIBUTION.to_dict()
    assert d["target_range"] == [0.8, 1.4] and len(d["kind_weights"]) == len(rooms.KINDS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        rooms.DISTRIBUTION.flat_p = 1.0
    with pytest.raises(ValueError):
        rooms.RoomDistribution(flat_p=2.0)


def test_rooms_draw_command(cli, tmp_path):
    r = cli("rooms", "draw", "--n", "3", "--seed", "2", "--out-dir", str(tmp_path / "r"), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["rooms"]) == 3 and len(list((tmp_path / "r").glob("*.toml"))) == 3
    r = cli("search-battery", "--help")
    assert r.returncode == 0
    bad_cli(["rooms", "draw", "--prefix", "../x"])
    bad_cli(["rooms", "certify", "--split", "mine"])  # a split of one's own needs --seed and --n
    (tmp_path / "f").write_text("")
    assert "is not a directory" in bad_cli(["rooms", "draw", "--n", "1", "--out-dir", tmp_path / "f" / "sub"])


# ---------------------------------------------------------------- the margin room and the judge
def test_the_margin_room_is_never_easier():
    from search.planner import margin_situation
    from throwing import analytic

    from conftest import random_motions

    th, w = random_motions(4000, seed=4)
    sim = analytic.simulate(th, w)
    keep = sim["released"]
    th, w = th[keep][:600], w[keep][:600]
    sim = analytic.simulate(th, w)
    for body in (FENCE_ISSUE, {"ceiling_z": 1.4, "box": [{"x": [0.3, 0.5], "z": [1.2, 1.4]}]},
                 {"basket": {"x": [1.0, 1.12], "height": 0.15}, "floor_min_height": 0.1}):
        s = from_dict(body)
        m = margin_situation(s, 0.01, 0.01)
        a, _ = objective.evaluate(th, w, s, landing_x=sim["landing_x"], target=1.06, sim=sim)
        b, _ = objective.evaluate(th, w, m, landing_x=sim["landing_x"], target=1.06, sim=sim)
        assert (b >= a - 1e-12).all()  # a throw that solves the grown room solves the room
        assert (b > a).any()


def test_release_sharpness_is_minus_the_margin_after_release():
    from search.planner import release_sharpness
    from throwing import analytic, kinematics
    from throwing.spec import DEFAULT_SPEC as S

    from conftest import random_motions

    th, w = random_motions(3000, seed=9)
    sim = analytic.simulate(th, w)
    k = sim["release_index"]
    s = release_sharpness(th, w, k)
    i = np.flatnonzero(k >= 0)[:20]
    assert np.isinf(s[k < 0]).all() and np.isfinite(s[i]).all()
    q, qd, qdd = kinematics.joint_trajectory(th[i], w[i], S, t=S.times)
    m = kinematics.contact_margin(q, qd, qdd, S)
    want = [-m[j, k[n]:k[n] + 3].max() for j, n in enumerate(i)]
    np.testing.assert_allclose(s[i], want, rtol=1e-9, atol=1e-9)


def test_the_judge_refuses_what_mujoco_refuses_and_penalises_it():
    from search.planner import MujocoJudge

    s = from_dict({"name": "tall", "box": [{"x": [0.95, 1.0], "z": [0.0, 2.0]}]})
    judge = MujocoJudge(s, 1.2)
    from conftest import random_motions
    from throwing import analytic

    th, w = random_motions(20000, seed=2)
    sim = analytic.simulate(th, w)
    far = np.flatnonzero(sim["valid"] & (sim["landing_x"] > 1.15) & (sim["landing_x"] < 1.25))[:3]
    v = judge(th[far], w[far], sim["landing_x"][far], np.arange(len(far)), remaining=10)
    assert v.accepted is None and (v.penalty > 0).all() and 1 <= v.evaluations <= 10
    assert v.info["clean_on_mujoco"] is False and v.info["mujoco"]["ball_obstacle_contact"] is True


# ---------------------------------------------------------------- "solved" never outside the window
def _in_window(s, target, x):
    w = s.window(target)
    return w is None or (x is not None and w[0] - 1e-9 <= x <= w[1] + 1e-9)


@pytest.mark.parametrize("method", ["plan", "cma"])
def test_a_solved_search_lands_inside_its_window(method):
    from search import engine

    gen = _standin()
    s = from_dict(FENCE_ISSUE | {"name": "fence_near", "box": [{"x": [0.7, 0.72], "z": [0, 0.3]}]})
    for seed in range(3):
        res, _ = engine.search(s, 1.1, generator=gen, seed=seed, max_updates=20, method=method)
        if res.solved:
            assert _in_window(s, 1.1, res.landing_x), res.landing_x
    # the issue's example: whatever the answer, no landing outside the window is called solved
    res, _ = engine.search(from_dict(FENCE_ISSUE), 1.1, generator=gen, seed=0, max_updates=10, method=method)
    assert not res.solved or _in_window(from_dict(FENCE_ISSUE), 1.1, res.landing_x)


def _standin():
    from search.standin import StandInGenerator
    from throwing import analytic

    from conftest import random_motions

    th, w = random_motions(60_000, seed=123)
    r = analytic.simulate(th, w)
    v = r["valid"]
    return StandInGenerator(th[v], w[v], r["landing_x"][v], latent_dim=4, bin_width=0.06)


def test_the_cli_says_which_window_and_never_solved_outside_it(cli, tmp_path):
    toml = tmp_path / "fence.toml"
    toml.write_text(situation.to_toml(FENCE_ISSUE))
    r = cli("search", "--situation", str(toml), "--target", "1.1", "--method", "cma", "--max-updates", "10",
            "--quiet", "--json")
    assert r.returncode in (0, 1), r.stderr
    out = json.loads(r.stdout)
    assert out["window"] == {"role": "window", "kind": "tolerance", "tolerance": 0.03, "lo": 1.07, "hi": 1.13}
    assert out["target_role"] == "window" and "clean_on_mujoco" in out and "verdict" in out
    if out["solved"]:
        assert 1.07 <= out["landing_x"] <= 1.13
    r = cli("search", "--situation", str(toml), "--target", "1.1", "--method", "cma", "--max-updates", "2",
            "--target-role", "condition", "--quiet", "--json")
    assert json.loads(r.stdout)["window"]["kind"] == "none"


@pytest.mark.parametrize("split", ["rooms-dev", "rooms-test"])
def test_the_shipped_splits_are_certified_benchmarks(split):
    """Each shipped split: at least 200 certified rooms, at least a quarter of them without a stored
    witness (every such room certified among those drawn, up to the quota), witness shares from 0 to
    above 0.3, and every certificate solves its room on the analytic backend (re-simulated here)."""
    import json

    import numpy as np

    from search.engine import Evaluator
    from throwing import fileio
    from throwing.cells import resolve_cells

    folder = situation.BUILTIN_DIR / split
    meta = json.loads((folder / "certificates.json").read_text())
    kept = [r for r in meta["rooms"] if r["in_split"]]
    assert len(kept) >= 200 and all(r["certified"] for r in kept)
    shares = np.array([r["share"] for r in kept])
    assert (shares == 0).mean() >= 0.25 and shares.max() > 0.3
    drawn_no_witness = [r for r in meta["rooms"] if r["certified"] and r["witnesses"] == 0]
    assert all(r["in_split"] for r in drawn_no_witness) or sum(r["in_split"] for r in drawn_no_witness) == 60
    assert sorted(p.stem for p in folder.glob("*.toml")) == sorted(r["name"] for r in kept)
    cells = {sit.name: (sit, target) for _, sit, target in resolve_cells(split)}
    assert sorted(cells) == sorted(r["name"] for r in kept)
    for r in kept:
        sit, target = cells[r["name"]]
        assert target == pytest.approx(r["target"])
        th, w = fileio.unflatten(np.asarray([r["certificate"]["motion"]]))
        f, _, landing, valid, _ = Evaluator(cell_situation(sit), target)(th, w)
        assert f[0] <= 0 and valid[0], r["name"]


@pytest.mark.skipif(not (situation.BUILTIN_DIR.parent.parent / "out" / "data_paper.npz").is_file(),
                    reason="needs the paper-scale dataset (make data-paper)")
def test_shipped_witness_counts_are_the_suites():
    """The suite's report takes a shipped room's witnesses from its certificate: the same count the
    suite's own screening gives."""
    from search.rooms import shipped_witnesses
    from throwing.cells import resolve_cells
    from training.coverage import dataset_share
    from training.dataset import load_dataset

    data = situation.BUILTIN_DIR.parent.parent / "out" / "data_paper.npz"
    cells = resolve_cells("rooms-test")[:1]
    known = shipped_witnesses(cells, data)
    th, w, x, _ = load_dataset(data)
    for cid, sit, target in cells:
        share = dataset_share(th, w, x, cell_situation(sit), target)
        assert known[cid] == (share["witnesses"], share["near"])


def test_self_improvement_rounds_resume_and_record(cli, tmp_path):
    """`throwing rooms improve` at a tiny budget: round 0 and one round, the archive of the round kept,
    the result file written; a rerun resumes (nothing is planned again)."""
    out = tmp_path / "imp"
    args = ["rooms", "improve", "--rounds", "1", "--rooms-per-round", "2", "--dev-rooms", "2", "--budget", "64",
            "--out-dir", str(out), "--quiet", "--json"]
    r = cli(*args)
    assert r.returncode == 0, r.stderr[-2000:]
    first = json.loads(r.stdout)
    assert [r["round"] for r in first["rounds"]] == [0, 1]
    assert first["rounds"][1]["training_rooms"] == 2 and (out / "archive-round-1.sqlite").is_file()
    assert all(r["runs"] == 2 and 0 <= r["clean"] <= r["solved"] <= r["runs"] for r in first["rounds"])
    assert (out / "improve.json").is_file()
    again = json.loads(cli(*args).stdout)
    assert again["rounds"] == first["rounds"]
