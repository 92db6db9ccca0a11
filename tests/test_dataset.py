import numpy as np
import pytest

from throwing import analytic
from throwing.errors import UserError
from training import dataset

from conftest import main_cli


def small(**kw):
    return dataset.DataConfig(**{"size": 240, "seed": 7, "n_bins": 12, **kw})


def test_levelled_valid_and_deterministic(tmp_path):
    meta = dataset.generate(small(), tmp_path / "a.npz", workers=1, progress=False)
    th, w, x, m = dataset.load_dataset(tmp_path / "a.npz")
    assert len(x) == 240 and m["size"] == 240
    counts = np.histogram(x, bins=np.linspace(0.8, 1.4, 13))[0]
    assert (counts == 20).all()
    r = analytic.simulate(th, w)
    assert r["valid"].all()
    np.testing.assert_allclose(r["landing_x"], x)
    assert 0 < meta["valid_rate"] < 0.1 and len(meta["bins"]["acceptance"]) == 12
    assert set(meta["situation_shares"]) == {"l1", "l2"}
    # same seed, another worker count: identical file contents
    dataset.generate(small(), tmp_path / "b.npz", workers=2, progress=False)
    th2, w2, x2, _ = dataset.load_dataset(tmp_path / "b.npz")
    np.testing.assert_array_equal(x, x2)
    np.testing.assert_array_equal(w, w2)
    # another seed: other motions
    dataset.generate(small(seed=8), tmp_path / "c.npz", workers=1, progress=False)
    assert not np.array_equal(dataset.load_dataset(tmp_path / "c.npz")[2], x)


def test_resume_after_interruption_loses_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(dataset, "CHUNK", 4096)  # many small chunks
    ref = tmp_path / "ref.npz"
    dataset.generate(small(size=600), ref, workers=1, progress=False)
    out = tmp_path / "out.npz"
    real = dataset.screen_chunk
    calls = {"n": 0}

    def flaky(args):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(args)

    monkeypatch.setattr(dataset, "screen_chunk", flaky)
    monkeypatch.setattr(dataset, "SAVE_EVERY", 0.0)
    with pytest.raises(UserError, match="resume"):
        dataset.generate(small(size=600), out, workers=1, progress=False)
    assert not out.exists()
    partial = out.with_name(out.name + ".partial.npz")
    assert partial.exists()
    monkeypatch.setattr(dataset, "screen_chunk", real)
    dataset.generate(small(size=600), out, workers=1, progress=False)
    assert not partial.exists()
    a, b = dataset.load_dataset(ref), dataset.load_dataset(out)
    np.testing.assert_array_equal(a[1], b[1])
    assert a[3]["candidates"] == b[3]["candidates"] > 3 * 4096


def test_resume_refuses_other_arguments(tmp_path):
    out = tmp_path / "d.npz"
    state = dataset._State(small(), dataset.DEFAULT_SPEC)
    state.save(out.with_name(out.name + ".partial.npz"))
    with pytest.raises(UserError, match="other arguments"):
        dataset.generate(small(seed=99), out, workers=1, progress=False)


def test_load_dataset_rejects_bad_files(tmp_path):
    good = tmp_path / "g.npz"
    dataset.generate(small(size=24, n_bins=2), good, workers=1, progress=False)
    d = dict(np.load(good))
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(UserError, match="not a readable"):
        dataset.load_dataset(truncated)
    bad = tmp_path / "nan.npz"
    d2 = dict(d)
    d2["landing_x"] = d["landing_x"].copy()
    d2["landing_x"][0] = np.nan
    np.savez(bad, **d2)
    with pytest.raises(UserError, match="landing_x"):
        dataset.load_dataset(bad)
    other = tmp_path / "spec.npz"
    d3 = dict(d)
    d3["meta"] = np.array(str(d["meta"]).replace('"spec_fingerprint": "', '"spec_fingerprint": "x'))
    np.savez(other, **d3)
    with pytest.raises(UserError, match="another task spec"):
        dataset.load_dataset(other)
    with pytest.raises(UserError, match="does not exist"):
        dataset.load_dataset(tmp_path / "missing.npz")


def test_data_cli_smoke(tmp_path):
    out = tmp_path / "d.npz"
    proc = main_cli("data", "--size", "48", "--bins", "4", "--seed", "1", "--out", out, "--json", "--quiet", check=0)
    assert '"size": 48' in proc.stdout and out.exists()


def test_level_to_rarest_finishes_a_run_that_gave_up(tmp_path):
    """A run whose candidate budget ends before the far bins fill gives up (one line naming the
    option); the same run with level_to_rarest (resumed from its partial file) keeps the rarest
    bin's count in every bin: still levelled, smaller."""
    import dataclasses

    from throwing.errors import UserError
    from training.dataset import CHUNK, DataConfig, generate, load_dataset

    cfg = DataConfig(size=24_000, seed=4, max_candidates=2 * CHUNK)
    out = tmp_path / "d.npz"
    with pytest.raises(UserError, match="level-to-rarest"):
        generate(cfg, out, workers=1, progress=False)
    assert not out.exists() and (tmp_path / "d.npz.partial.npz").exists()
    meta = generate(dataclasses.replace(cfg, level_to_rarest=True), out, workers=1, progress=False)
    th, w, x, m = load_dataset(out)
    counts = np.asarray(m["bins"]["count"])
    assert len(set(counts.tolist())) == 1 and 0 < counts[0] < 1000 and len(x) == counts.sum() == meta["size"]
    edges = np.asarray(m["bins"]["edges"])
    assert (np.bincount(np.clip(np.searchsorted(edges, x, side="right") - 1, 0, 23), minlength=24) == counts).all()
