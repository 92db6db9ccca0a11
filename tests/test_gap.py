"""search.gap: the analytic-MuJoCo gap on throws in the rooms of a split (2 rooms x 5 throws)."""

import json

import pytest

pytest.importorskip("mujoco")

from search import gap  # noqa: E402
from training.dataset import DataConfig, generate  # noqa: E402

TABLES = ("release", "free_flight", "verdict", "margin", "window")


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """A levelled dataset of 240 throws (one chunk of candidates: about 2 s)."""
    path = tmp_path_factory.mktemp("gap") / "tiny.npz"
    generate(DataConfig(size=240, seed=0, n_bins=12), path, workers=1, progress=False)
    return path


@pytest.fixture(scope="module")
def result(tiny_data):
    return gap.measure("rooms-dev", 2, 5, str(tiny_data), 0, quiet=True)


def test_keys_and_inputs(result):
    for key in ("split", "rooms", "per_room", "seed", "data", "n_throws", "per_room_detail", *TABLES):
        assert key in result, key
    assert (result["split"], result["rooms"], result["per_room"], result["seed"], result["data"]) == \
        ("rooms-dev", 2, 5, 0, "tiny.npz")
    assert len(result["per_room_detail"]) == 2
    assert result["n_throws"] == sum(d["n"] for d in result["per_room_detail"]) == 10
    json.dumps(result, allow_nan=False)  # plain JSON: no numpy types, no NaN
    for key in ("time_ms", "x_mm", "z_mm", "vx_mm_s", "vz_mm_s"):
        assert set(result["release"][key]) >= {"n", "median", "p90", "p99", "max"}
    assert set(result["window"]["within"]) == {"1", "2", "3"}
    assert [row["margin_m"] for row in result["margin"]] == list(gap.MARGINS)


def test_counts_add_up(result):
    n = result["n_throws"]
    for part in ("arm", "ball", "any"):
        v = result["verdict"][part]
        assert v["n"] == n
        assert sum(sum(row.values()) for row in v["table"].values()) == n
        assert 0 <= v["agreement"] <= 1
    rel = result["release"]
    assert rel["released_both"] <= min(rel["released_analytic"], rel["released_mujoco"]) <= n
    assert rel["time_ms"]["n"] == rel["released_both"]
    assert result["free_flight"]["landing_cm"]["n"] <= n
    clean = sum(d["clean"] for d in result["per_room_detail"])
    clear0 = result["verdict"]["any"]["table"]["analytic_clear"]
    for row in result["margin"]:
        assert row["n"] == n
        assert row["clean"] <= row["clear"] <= n
        assert row["clean"] + row["clean_lost"] == clean  # every MuJoCo-clean throw is kept or turned away
    assert result["margin"][0]["clear"] == clear0["mujoco_clean"] + clear0["mujoco_contact"]
    assert [row["clear"] for row in result["margin"]] == sorted((row["clear"] for row in result["margin"]),
                                                               reverse=True)  # a larger margin keeps fewer
    assert result["window"]["n"] <= clear0["mujoco_clean"]


def test_deterministic(result, tiny_data):
    assert gap.measure("rooms-dev", 2, 5, str(tiny_data), 0, quiet=True) == result


def test_format_table(result):
    text = gap.format_table(result)
    for table in TABLES:
        assert gap.CAPTIONS[table] in text
    assert text.count("|---") >= len(TABLES)


def test_bad_split(tiny_data):
    from throwing.errors import UserError

    with pytest.raises(UserError, match="unknown split"):
        gap.measure("rooms-nope", 1, 1, str(tiny_data), 0, quiet=True)


def test_rooms_from_toml_files(tmp_path, monkeypatch, tiny_data):
    """Where throwing/situations/<split>/ holds room files, those rooms are measured (by file name)."""
    from throwing import rooms as R
    from throwing import situation as S

    room = R.draw(2, seed=5, prefix="own")[1]
    (tmp_path / "rooms-dev").mkdir()
    (tmp_path / "rooms-dev" / "a.toml").write_text(room.situation.to_toml())
    monkeypatch.setattr(S, "BUILTIN_DIR", tmp_path)
    r = gap.measure("rooms-dev", 1, 2, str(tiny_data), 1, quiet=True)
    assert r["source"] == "toml"
    (d,) = r["per_room_detail"]
    assert (d["name"], d["target"], d["kinds"]) == (room.name, room.target, list(room.kinds))
    assert r["verdict"]["any"]["n"] == r["n_throws"] == d["n"]
    with pytest.raises(Exception, match="room files"):
        gap.measure("rooms-dev", 2, 2, str(tiny_data), 1, quiet=True)


def test_no_throws_gives_empty_tables():
    from throwing.spec import DEFAULT_SPEC

    t = gap._tables(None, DEFAULT_SPEC)
    assert t["verdict"]["arm"]["n"] == 0 and t["verdict"]["arm"]["agreement"] is None
    assert t["window"]["landing_cm"]["median"] is None and t["margin"][0]["clean_share"] is None
    json.dumps(t, allow_nan=False)
    r = {"split": "rooms-dev", "source": "draw", "rooms": 1, "per_room": 1, "seed": 0, "data": "x.npz",
         "near_m": gap.NEAR, "n_throws": 0, "per_room_detail": [], **t}
    assert all(gap.CAPTIONS[k] in gap.format_table(r) for k in TABLES)
