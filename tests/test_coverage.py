"""The coverage battery: its situation files, the prdc metrics, the shares and ratios, the command line.

Shares are checked on a tiny levelled dataset with hand-made generators whose answer is known
exactly; the command line only for its bad-input errors (a real run needs a trained generator).
"""

import json
import math

import numpy as np
import pytest

from throwing import cells as cell_defs, objective, situation as situations
from throwing.situation import Situation
from search.standin import StandInGenerator
from app import cli
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC
from training import coverage as cov
from training import dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A tiny levelled dataset file (1,200 throws over the target range) and its arrays."""
    path = tmp_path_factory.mktemp("coverage") / "data.npz"
    dataset.generate(dataset.DataConfig(size=1200, seed=7, n_bins=12), path, workers=1, progress=False)
    th, w, x, _ = dataset.load_dataset(path)
    return path, th, w, x


# ------------------------------------------------------------------ battery files
def test_battery_files_load_and_targets_are_in_range():
    lo, hi = DEFAULT_SPEC.target_range
    cells = cell_defs.battery_cells()
    assert len(cells) >= 12
    assert all(lo <= t <= hi for _, t, _ in cells)
    assert all(p.exists() and s.description for s, _, p in cells)
    ids = [cov.cell_id(s, t) for s, t, _ in cells]
    assert len(set(ids)) == len(ids) and ids == [cov.cell_id(s, t) for s, t, _ in cell_defs.battery_cells()]
    for name in situations.battery_names():
        assert name.startswith("battery/") and situations.load(name).targets
    by_id = {cov.cell_id(s, t): s for s, t, _ in cells}
    # The cells.
    assert {"l1@1.00", "l2@1.00", "l2@0.90", "front_040@0.85", "front_045@1.20", "corridor@0.95",
            "plain@1.38"} <= set(by_id)
    assert by_id["front_040@0.85"].front_x_max == 0.4 and by_id["front_040@0.85"].floor_min_height == 0.2
    assert by_id["front_045@1.20"].front_x_max == 0.45
    c = by_id["corridor@0.95"]
    assert (c.behind_x_min, c.front_x_max, c.velocity_max) == (-0.15, 0.6, situations.load("l1").velocity_max)
    assert Situation(**{**by_id["plain@1.38"].to_dict(), "targets": None}) == Situation(
        name="plain", description=by_id["plain@1.38"].description)


@pytest.mark.parametrize("text", ["targets = 1.0\n", "targets = []\n", "targets = [1.0, 'far']\n",
                                  "targets = [0.5]\n", "targets = [1.0, 2.0]\n", "targets = [nan]\n"])
def test_bad_targets_name_the_key(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(UserError, match="'targets'"):
        situations.load(p)


def test_situations_command_marks_the_battery(capsys):
    assert cli.main(["situations", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(situations.battery_names()) <= set(rows) and rows["battery/corridor"]["battery"]
    assert not rows["l1"]["battery"] and rows["l1"]["keys"]["targets"] == [1.0, 1.1]
    assert cli.main(["situations"]) == 0
    assert "battery/front_040 [coverage battery]" in capsys.readouterr().out


def test_select_cells_by_id_or_situation():
    assert [cov.cell_id(s, t) for s, t, _ in cov.select_cells(["l2"])] == ["l2@0.90", "l2@1.00"]
    assert [cov.cell_id(s, t) for s, t, _ in cov.select_cells(["l1@1.00", "l1"])] == ["l1@1.00", "l1@1.10"]
    assert cov.select_cells(["l1@1"]) == cov.select_cells(["l1@1.00"]) == cov.select_cells(["l1@1.0"])
    with pytest.raises(UserError, match="unknown cell 'nosuch'"):
        cov.select_cells(["nosuch"])


# ------------------------------------------------------------------ prdc
def test_prdc_identical_sets_are_perfect():
    x = np.random.default_rng(0).normal(size=(300, 5))
    assert cov.prdc(x, x, k=5) == {"precision": 1.0, "recall": 1.0, "density": 1.0, "coverage": 1.0}


def test_prdc_far_apart_sets_are_zero():
    x = np.random.default_rng(0).normal(size=(200, 3))
    assert cov.prdc(x, x + 100.0) == {"precision": 0.0, "recall": 0.0, "density": 0.0, "coverage": 0.0}


def test_prdc_hand_computed_case():
    # Reals 0..9 on a line, k = 1: every real ball has radius 1. Fakes 0.5, 20, 21: 0.5 lies in the
    # balls of reals 0 and 1; its own radius (to 20) is 19.5 and holds every real.
    real = np.arange(10.0)[:, None]
    fake = np.array([[0.5], [20.0], [21.0]])
    r = cov.prdc(real, fake, k=1)
    assert r["precision"] == pytest.approx(1 / 3)
    assert r["recall"] == 1.0
    assert r["density"] == pytest.approx(2 / 3)  # 2 balls hold a fake / (k M)
    assert r["coverage"] == pytest.approx(0.2)


def test_prdc_same_distribution_matches_the_expected_coverage():
    rng = np.random.default_rng(1)
    n, k = 1500, 5
    r = cov.prdc(rng.normal(size=(n, 4)), rng.normal(size=(n, 4)), k=k)
    # Naeem et al. 2020, Lemma 2: E[coverage] = 1 - prod_{i=1..k} (N - i) / (N + M - i); E[density] = 1.
    expected = 1 - math.prod((n - i) / (2 * n - i) for i in range(1, k + 1))
    assert r["coverage"] == pytest.approx(expected, abs=0.02)
    assert r["density"] == pytest.approx(1.0, abs=0.1)
    assert r["precision"] > 0.85 and r["recall"] > 0.85


def test_prdc_rejects_too_few_points():
    with pytest.raises(ValueError, match="more than k"):
        cov.prdc(np.zeros((5, 2)), np.zeros((10, 2)), k=5)


# ------------------------------------------------------------------ shares and ratios
class Replay:
    """A hand-made generator: row i of every batch is pool[i % len(pool)] (dataset throws)."""

    latent_dim, name, family, refine_steps = 2, "replay", "test", 0

    def __init__(self, th, w):
        self.th, self.w = th, w

    def generate(self, z, target):
        i = np.arange(len(z)) % len(self.th)
        return self.th[i], self.w[i]


CELL = "front_050@1.00"


def _split(data, situation, target):
    _, th, w, x = data
    near = np.flatnonzero(np.abs(x - target) <= cov.WINDOW)
    total, _ = objective.evaluate(th[near], w[near], situation, landing_x=x[near], target=target)
    return near, near[total == 0], near[total > 0]


def test_dataset_share_counts_the_witnesses(data):
    path, th, w, x = data
    (s, t, _), = cov.select_cells([CELL])
    near, yes, no = _split(data, s, t)
    assert len(yes) and len(no)
    assert cov.dataset_share(th, w, x, s, t) == {"near": len(near), "witnesses": len(yes),
                                                 "share": len(yes) / len(near)}


def test_shares_and_ratio_of_a_generator_known_exactly(data):
    path, th, w, x = data
    (s, t, _), = cov.select_cells([CELL])
    near, yes, no = _split(data, s, t)
    # Alternately a witness and a near throw that violates the situation: share exactly 1/2.
    pool = np.ravel(np.column_stack([yes[:len(no)], no[:len(yes)]]))
    half = Replay(th[pool], w[pool])
    half.name = "half"
    r = cov.coverage([Replay(th[yes], w[yes]), half], path, cells=[CELL], n=40, seed=0, m=30)
    c, = r["cells"]
    d = len(yes) / len(near)
    assert c["dataset"] == {"near": len(near), "witnesses": len(yes), "share": d}
    assert c["generators"]["replay"] == {"n": 40, "on_target": 40, "satisfying": 40, "share": 1.0,
                                         "any_landing_share": 1.0, "ratio": pytest.approx(1 / d)}
    assert c["generators"]["half"]["share"] == 0.5 and c["generators"]["half"]["on_target"] == 40
    assert c["generators"]["half"]["any_landing_share"] == 0.5
    assert c["generators"]["half"]["ratio"] == pytest.approx(0.5 / d)
    assert r["generators"]["half"]["summary"]["median_ratio"] == pytest.approx(0.5 / d)
    assert len(r["generators"]["replay"]["prdc"]) == cov.PRDC_BINS


def test_a_generator_of_invalid_or_off_target_throws_scores_zero(data):
    path, th, w, x = data
    far = np.flatnonzero(np.abs(x - 1.3) <= cov.WINDOW)  # valid, but 30 cm from the target
    bad = Replay(np.full((1, 3), 5.0), np.zeros((1, 3, DEFAULT_SPEC.n_primitives)))  # outside Table I
    bad.name = "invalid"
    r = cov.coverage([Replay(th[far], w[far]), bad], path, cells=["plain@0.82", CELL], n=20, m=30)
    for c in r["cells"]:
        for g in c["generators"].values():
            assert g["share"] == 0.0 and g["on_target"] == 0 and g["ratio"] == 0.0
    # plain@0.82 has no limits: the off-target throws satisfy it whatever their landing (the
    # any-landing share tells them from missing throws); the invalid motion leaves Table I.
    plain = next(c for c in r["cells"] if c["cell"] == "plain@0.82")
    assert plain["generators"]["replay"]["any_landing_share"] == 1.0
    assert plain["generators"]["invalid"]["any_landing_share"] == 0.0
    assert r["generators"]["replay"]["summary"]["cells_missed"] == 2


def test_coverage_of_the_stand_in_is_deterministic_and_plots(data, tmp_path):
    path, th, w, x = data
    gen = StandInGenerator(th, w, x, latent_dim=3, n_anchors=64, bin_width=cov.WINDOW)
    cells = ["l1@1.00", "plain@0.82", "precise@0.90"]
    a = cov.coverage([gen], path, cells=cells, n=60, seed=3, m=25)
    b = cov.coverage([gen], path, cells=cells, n=60, seed=3, m=25)
    assert a == b and json.loads(json.dumps(a)) == a
    assert [c["cell"] for c in a["cells"]] == cells
    g = a["cells"][1]["generators"]["StandInGenerator"]
    assert g["share"] == 1.0  # the stand-in replays valid dataset throws within 3 cm; plain has no limits
    bins = a["generators"]["StandInGenerator"]["prdc"]
    assert all(b["m"] == 25 and 0 <= b["precision"] <= 1 and 0 <= b["coverage"] <= 1 for b in bins)
    assert "plain@0.82" in cov.table(a)
    cov.plot(a, tmp_path / "coverage.png")
    assert (tmp_path / "coverage.png").read_bytes()[:4] == b"\x89PNG"


def test_api_bad_input(data):
    path = data[0]
    with pytest.raises(UserError, match="^n must be positive"):
        cov.coverage([], path, n=0)
    with pytest.raises(UserError, match="make data-heldout"):
        cov.coverage([], path.parent / "none.npz", n=10)


# ------------------------------------------------------------------ command line
@pytest.mark.parametrize("args, needle", [
    (["--data", "{tmp}/none.npz"], "make data-heldout"),
    (["--data", "{data}", "--checkpoint", "{tmp}/nosuch"], "does not exist"),
    (["--data", "{data}", "--n", "0"], "--n: must be positive"),
    (["--data", "{data}", "--cells", "nosuch@1.00"], "unknown cell"),
    (["--data", "{data}", "--refine-steps", "-1"], "refine-steps"),
    (["--data", "{data}", "--situations", "{tmp}/none"], "not a folder"),
    (["--data", "{data}", "--targets", "3.0"], "outside the task's target range"),
])
def test_cli_bad_input_exits_2_with_one_line_and_writes_nothing(data, tmp_path, capsys, args, needle):
    out = tmp_path / "out"
    argv = [a.format(tmp=tmp_path, data=data[0]) for a in args]
    assert cli.main(["coverage", *argv, "--out-dir", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not out.exists()
