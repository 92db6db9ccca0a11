"""`throwing search-battery`: the default search on battery cells (tiny: one or two cells, few seeds)."""

from __future__ import annotations

import json

from search import battery
from throwing import cells as cell_defs, situation as situations
from search.standin import StandInGenerator


def test_battery_runs_the_default_search_per_cell(cli, tmp_path):
    out = tmp_path / "b.json"
    r = cli("search-battery", "--checkpoint", "cgan", "--seeds", 2, "--cells", "plain@0.82", "l1@1.00",
            "--quiet", "--json", "--out", out)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert [c["cell"] for c in res["cells"]] == ["l1@1.00", "plain@0.82"]
    assert all(c["solved"] == c["runs"] == 2 for c in res["cells"]) and res["all_solved"]
    assert json.loads(out.read_text()) == res
    assert "solved" in battery.format_table(res)
    # the accurate default lands its solutions within the cells' 3 cm window
    assert all(c["on_target"] == c["solved"] and c["window_m"] == 0.03 for c in res["cells"])


def test_battery_counts_solutions_off_target(cli):
    # l1 has no landing term: the search trusts the generator for the landing. The paper config's
    # generator (30 % mean error) solves l1 but lands its solutions centimetres off the target.
    r = cli("search-battery", "--checkpoint", "paper", "--method", "cma", "--seeds", 4, "--cells", "l1@1.10", "--quiet",
            "--json")
    assert r.returncode == 0, r.stderr
    c = json.loads(r.stdout)["cells"][0]
    assert c["solved"] == 4 and c["on_target"] < c["solved"]
    assert f"{c['on_target']}/{c['solved']}" in battery.format_table(json.loads(r.stdout))


def test_battery_on_your_own_situation_files(cli, tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "shelf.toml").write_text('name = "shelf"\nfront_x_max = 0.6\ntargets = [1.0]\n')
    r = cli("search-battery", "--situations", d, "--targets", 0.9, 1.1, "--seeds", 1, "--quiet", "--json")
    assert r.returncode == 0, r.stderr
    assert [c["cell"] for c in json.loads(r.stdout)["cells"]] == ["shelf@0.90", "shelf@1.10"]
    r = cli("search-battery", "--situations", tmp_path / "none", "--seeds", 1)
    assert r.returncode == 2 and "not a folder" in r.stderr and r.stderr.count("\n") == 1


def test_battery_bad_input(cli, tmp_path):
    for args in (["--cells", "nope@1.00"], ["--seeds", 0], ["--checkpoint", tmp_path / "missing"]):
        r = cli("search-battery", *map(str, args), "--out", tmp_path / "x.json")
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
        assert not (tmp_path / "x.json").exists()


def test_battery_cells_are_searchable_files():
    cells = cell_defs.battery_cells()
    assert len(cells) >= 12
    ids = [cell_defs.cell_id(s, t) for s, t, _ in cells]
    assert len(set(ids)) == len(ids)
    for s, t, path in cells:
        assert situations.load(path).name == s.name and 0.8 <= t <= 1.4


def test_unsolvable_cell_is_reported_unsolved(monkeypatch):
    """A generator that only ever returns a throw violating the situation never solves it."""
    import numpy as np

    from throwing.spec import DEFAULT_SPEC

    th = np.array([[0.3, 0.2, 0.0]])
    w = np.zeros((1, 3, DEFAULT_SPEC.n_primitives))  # a motionless arm: never a throw
    gen = StandInGenerator(th, w, np.array([1.0]), latent_dim=2)
    gen.name, gen.family = "still", "standin"
    monkeypatch.setattr("training.generators.load_generator", lambda *a, **k: gen)
    res = battery.run(None, refine_steps=0, seeds=1, cells=["plain@0.82"], progress=False, method="cma")
    assert res["cells"][0]["solved"] == 0 and not res["all_solved"]


def test_the_command_s_constants_are_the_engine_s():
    """app.commands.search_battery keeps the engine's methods and default refinement without importing it."""
    from app.commands import search_battery
    from search import engine

    assert search_battery.METHODS == engine.METHODS
    assert search_battery.DEFAULT_REFINE_STEPS == engine.DEFAULT_REFINE_STEPS
