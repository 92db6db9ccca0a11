"""The clutter battery (throwing/situations/clutter): its cells load, every cell without a stored
witness has a certificate that re-checks, and the batteries' commands take --situations clutter."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from search import clutter
from throwing import cells as cell_defs, situation as situations
from throwing import analytic, objective
from throwing.situation import CLUTTER_DIR, check_name, clutter_names, impossibility, load

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "clutter.md"
DATA = ROOT / "out" / "data_paper.npz"


def doc_table() -> dict:
    """{cell id: witnesses} of the witness table in docs/clutter.md."""
    rows = re.findall(r"^\| `([^`]+)` \| (\w+) \| ([\d,]+) \| ([\d,]+) \|", DOC.read_text(), re.M)
    return {cid: int(w.replace(",", "")) for cid, _, _, w in rows}


def test_battery_has_enough_cells_and_they_load():
    cells = cell_defs.resolve_cells("clutter")
    assert len(cells) >= 16
    ids = [c for c, _, _ in cells]
    assert len(set(ids)) == len(ids)
    kinds = {clutter.kind_of(s) for _, s, _ in cells}
    assert kinds <= set(clutter.KINDS) and {"fence", "gap", "ceiling", "basket", "combo"} <= kinds
    for cid, s, t in cells:
        check_name(s.name)
        assert impossibility(s) is None and s.has_clutter and 0.8 <= t <= 1.4
        same = load(f"clutter/{s.name}")  # by name, as battery/NAME
        assert same == s and load(CLUTTER_DIR / f"{s.name}.toml") == s
        assert tomllib.loads(s.to_toml()) == tomllib.loads((CLUTTER_DIR / f"{s.name}.toml").read_text())
    assert sorted(f"clutter/{s.name}" for s in {s.name: s for _, s, _ in cells}.values()) == clutter_names()
    # --cells picks from the clutter cells; the built-in battery is not among them
    assert [c for c, _, _ in cell_defs.resolve_cells("clutter", cells=[ids[0]])] == [ids[0]]
    assert not set(ids) & {c for c, _, _ in cell_defs.resolve_cells("battery")}


def test_package_data_ships_the_clutter_battery():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    data = pyproject["tool"]["setuptools"]["package-data"]
    assert "*" in data["throwing.situations.clutter"]
    assert {"rooms-dev/*", "rooms-test/*"} <= set(data["throwing.situations"])  # the rooms splits too


def test_doc_table_covers_the_battery():
    table = doc_table()
    assert sorted(table) == sorted(c for c, _, _ in cell_defs.resolve_cells("clutter"))
    zero = [c for c, k in table.items() if k == 0]
    assert len(zero) >= 4 and max(table.values()) > 0


def test_every_cell_without_a_witness_has_a_certificate_that_rechecks():
    cells = {c: (s, t) for c, s, t in cell_defs.resolve_cells("clutter")}
    certs = json.loads(clutter.CERTIFICATES.read_text())["certificates"]
    by_cell = {c["cell"]: c for c in certs}
    assert len(by_cell) == len(certs) and set(by_cell) <= set(cells)
    zero = {c for c, k in doc_table().items() if k == 0}
    assert zero <= set(by_cell)
    for cid, cert in by_cell.items():
        s, t = cells[cid]
        th = np.asarray(cert["theta_init"], dtype=np.float64).reshape(1, 3)
        w = np.asarray(cert["weights"], dtype=np.float64).reshape(1, 3, 10)
        sim = analytic.simulate(th, w, threads=1)  # recomputed here: no stored flag is trusted
        csit = cell_defs.cell_situation(s)
        assert csit.basket is not None or csit.landing_tolerance == cell_defs.WINDOW
        total, terms = objective.evaluate(th, w, csit, landing_x=sim["landing_x"], target=t, sim=sim)
        assert total[0] == 0, (cid, {k: float(v[0]) for k, v in terms.items()})
        assert bool(sim["valid"][0]), cid
        assert abs(float(sim["landing_x"][0]) - cert["landing_x"]) < 1e-9
        if csit.basket is None:
            assert abs(sim["landing_x"][0] - t) <= cell_defs.WINDOW
        assert clutter.check_certificate(cert, s, t)["solved"]
        # and the certificate counts as a witness of its cell, of no cell it does not solve
        row = clutter.witness_counts([(cid, s, t)], (th, w, sim["landing_x"]))[0]
        assert row["witnesses"] == 1


def test_witness_counts_reject_a_throw_that_does_not_solve_the_cell():
    cells = {c: (s, t) for c, s, t in cell_defs.resolve_cells("clutter")}
    cert = clutter.load_certificates()["fence_085_090@1.00"]
    th, w = np.asarray([cert["theta_init"]]), np.asarray([cert["weights"]])
    x = analytic.simulate(th, w, threads=1)["landing_x"]
    s, _ = cells["fence_085_090@1.00"]
    assert clutter.witness_counts([("far", s, 1.3)], (th, w, x))[0]["witnesses"] == 0  # off the window
    assert not clutter.check_certificate(cert, s, 1.3)["solved"]


@pytest.mark.skipif(not DATA.exists(), reason="needs out/data_paper.npz (make data-paper)")
def test_witness_counts_on_the_stored_throws_match_the_doc():
    from training.dataset import load_dataset

    th, w, x, _ = load_dataset(DATA)
    want = doc_table()
    todo = [c for c in cell_defs.resolve_cells("clutter") if c[0] in ("basket_105_tall@1.10", "combo_l1_fence@1.00")]
    for row in clutter.witness_counts(todo, (th, w, x)):
        assert row["witnesses"] == want[row["cell"]], row


def test_search_battery_runs_a_clutter_cell(cli):
    r = cli("search-battery", "--situations", "clutter", "--cells", "fence_070_100@1.20", "--seeds", 1,
            "--quiet", "--json")
    assert r.returncode in (0, 1), r.stderr
    res = json.loads(r.stdout)
    assert [c["cell"] for c in res["cells"]] == ["fence_070_100@1.20"] and res["cells"][0]["runs"] == 1


def test_search_battery_counts_a_basket_window(monkeypatch):
    """A basket cell has no tolerance: its window is the basket's inside (search.battery)."""
    from search import battery
    from search.standin import StandInGenerator

    cert = clutter.load_certificates()["basket_105_tall@1.10"]
    gen = StandInGenerator(np.asarray([cert["theta_init"]]), np.asarray([cert["weights"]]), np.array([1.1]),
                           latent_dim=2)
    gen.name, gen.family = "certificate", "standin"
    monkeypatch.setattr("training.generators.load_generator", lambda *a, **k: gen)
    res = battery.run(None, refine_steps=0, seeds=1, situations_dir="clutter", cells=["basket_105_tall@1.10"],
                      progress=False)
    c = res["cells"][0]
    assert c["solved"] == c["on_target"] == 1 and c["window_m"] is None
