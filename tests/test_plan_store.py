"""The planner's archive of plans (search.plan_store) and ``throwing archive`` (app.commands.archive):
round trips, the row checks, foreign files, concurrent writers, a writer killed mid-write, prune,
export and the command's actions. All in tmp_path, all small."""

import argparse
import json
import multiprocessing
import os
import select
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from search import plan_store
from search.plan_store import MOTION_SIZE, PlanStore
from throwing.contract import FieldError
from throwing.errors import UserError
from throwing.fileio import load_npz

ROOT = Path(__file__).resolve().parents[1]
ROOM = {"name": "room-1", "description": "a box in front", "box": [{"x": [1.0, 1.1], "z": [0.0, 0.2]}],
        "landing_tolerance": 0.03}


def plan(i=0, **kw):
    """A plan row; its motion is different for every i (and holds -0.0 and a subnormal: bit-exactness)."""
    rng = np.random.default_rng(i)
    motion = rng.normal(size=MOTION_SIZE)
    motion[0], motion[1] = -0.0, 5e-324
    row = {"situation": dict(ROOM, name=f"room-{i % 3}"), "target": 0.9 + 0.01 * (i % 40), "motion": motion,
           "solved": i % 2 == 0, "clean_on_mujoco": [True, False, None][i % 3], "landing_x": 1.0 + i * 1e-3,
           "landing_x_mujoco": None if i % 3 == 2 else 1.0 + i * 2e-3, "evaluations": 100 + i, "method": "plan",
           "backend": "analytic", "seed": i, "generator": "out/flow.pt" if i % 2 else None, "seconds": 0.5 + i}
    row.update(kw)
    return row


def one_line(exc_info):
    text = str(exc_info.value)
    assert text and "\n" not in text and "Traceback" not in text, text
    return text


# ---------------------------------------------------------------------------- round trip
def test_round_trip_is_bit_exact(tmp_path):
    path = tmp_path / "a.sqlite"
    rows = [plan(i) for i in range(6)]
    with PlanStore(path) as store:
        ids = [store.record(rows[0])] + store.record_many(rows[1:])
        assert ids == sorted(ids) and len(set(ids)) == 6
        assert store.count() == 6 and store.count(solved=True) == 3 and store.count(clean=True) == 2
        assert store.count(clean=False) == 2 and store.count(solved=True, clean=True) == 1
    with PlanStore(path) as store:  # reopened: what was committed is there
        got = store.rows(newest_first=False)
        assert [r["id"] for r in got] == ids
        assert [r["id"] for r in store.rows(limit=2)] == ids[::-1][:2]
        for want, r in zip(rows, got):
            assert np.asarray(r["motion"]).tobytes() == np.asarray(want["motion"], "<f8").tobytes()
            assert r["situation"] == want["situation"] and r["target"] == want["target"]
            assert r["solved"] is want["solved"] and r["clean_on_mujoco"] is want["clean_on_mujoco"]
            for key in ("landing_x", "landing_x_mujoco", "evaluations", "method", "backend", "seed", "generator",
                        "seconds"):
                assert r[key] == want[key], key
            assert abs(r["created"] - time.time()) < 60
        mids, motions, targets, situations = store.motions()
        assert mids.tolist() == ids and motions.shape == (6, MOTION_SIZE) and motions.dtype == np.float64
        assert motions.tobytes() == np.stack([r["motion"] for r in rows]).astype("<f8").tobytes()
        assert targets.tolist() == [r["target"] for r in rows]
        assert situations == [r["situation"] for r in rows]
        assert situations[0] is situations[3]  # one dict per room
        clean_ids, clean_motions, _, _ = store.motions(clean_only=True)
        assert clean_ids.tolist() == [ids[0], ids[3]] and clean_motions.shape == (2, MOTION_SIZE)
        assert store.motions(clean_only=True, solved_only=True)[0].tolist() == [ids[0]]
        assert store.rows(solved=False, clean=False)[0]["id"] == ids[1]
        # rows read back may be recorded into another archive (their id is not kept)
        with PlanStore(tmp_path / "b.sqlite") as other:
            other.record_many(got)
            assert [np.asarray(r["motion"]).tobytes() for r in other.rows(newest_first=False)] == \
                   [np.asarray(r["motion"]).tobytes() for r in got]


def test_schema_is_documented_and_wal(tmp_path):
    path = tmp_path / "a.sqlite"
    PlanStore(path).close()
    conn = sqlite3.connect(path)
    try:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        cols = [r[1] for r in conn.execute("PRAGMA table_info(plans)")]
        assert tuple(cols) == plan_store.COLUMNS
        assert conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "1"
        index = [r[2] for r in conn.execute("PRAGMA index_info(plans_by_verdict)")]
        assert index == ["solved", "clean_on_mujoco"]
    finally:
        conn.close()
    for col in plan_store.COLUMNS:
        assert col in plan_store.__doc__


# ---------------------------------------------------------------------------- row checks
@pytest.mark.parametrize("change,message", [
    ({"motion": np.zeros(32)}, "shape (33,)"),
    ({"motion": [0.0] * 32 + [float("nan")]}, "finite"),
    ({"motion": ["a"] * 33}, "real numbers"),
    ({"situation": {"name": "r", "description": "x" * (plan_store.MAX_SITUATION_BYTES + 1)}}, "more than a room may be"),
    ({"situation": {"name": "r", "wat": 1}}, "unknown key"),
    ({"situation": {"name": float("nan")}}, "not plain JSON"),
    ({"situation": "l1"}, "must be a dict"),
    ({"target": 0.0}, "(0, 10)"),
    ({"target": 12.0}, "(0, 10)"),
    ({"target": float("inf")}, "finite"),
    ({"solved": "yes"}, "true or false"),
    ({"clean_on_mujoco": 2}, "true or false or null"),
    ({"evaluations": -1}, "evaluations"),
    ({"evaluations": 1.5}, "integer"),
    ({"seed": 2 ** 40}, "seed"),
    ({"method": "pl an"}, "method"),
    ({"backend": "bullet"}, "one of analytic, mujoco"),
    ({"generator": "a\nb"}, "generator"),
    ({"seconds": -1.0}, "seconds"),
    ({"landing_x": "1"}, "number"),
    ({"wat": 1}, "unknown key"),
])
def test_bad_rows_are_one_line_errors(tmp_path, change, message):
    with PlanStore(tmp_path / "a.sqlite") as store:
        with pytest.raises(UserError) as e:
            store.record(plan(0, **change))
        assert message in one_line(e)
        with pytest.raises(UserError) as e:  # all rows are checked before any is written
            store.record_many([plan(1), plan(0, **change)])
        assert "plan 1" in one_line(e)
        assert store.count() == 0


def test_missing_key_and_not_a_dict(tmp_path):
    with PlanStore(tmp_path / "a.sqlite") as store:
        row = plan(0)
        del row["seed"]
        with pytest.raises(UserError) as e:
            store.record(row)
        assert "missing key 'seed'" in one_line(e)
        with pytest.raises(UserError) as e:
            store.record([1, 2])
        one_line(e)
        for bad in ({"keep": -1}, {"older_than_s": float("nan")}, {}):
            with pytest.raises(UserError) as e:
                store.prune(**bad)
            one_line(e)
        with pytest.raises(UserError):
            store.rows(solved="yes")


def test_row_bound(tmp_path, monkeypatch):
    monkeypatch.setattr(plan_store, "MAX_ROWS", 3)
    with PlanStore(tmp_path / "a.sqlite") as store:
        store.record_many([plan(i) for i in range(3)])
        with pytest.raises(UserError) as e:
            store.record(plan(3))
        assert "bound of 3" in one_line(e)
        assert store.prune(keep=2) == 1
        store.record(plan(3))  # ids go on (never reused), the count is what is bounded
        assert store.count() == 3 and store.rows(limit=1)[0]["id"] == 4


# ---------------------------------------------------------------------------- foreign files
@pytest.mark.parametrize("kind", ["random", "json", "short", "directory", "fifo", "foreign-sqlite", "trigger",
                                  "newer", "corrupt"])
def test_foreign_files_are_refused(tmp_path, kind):
    path = tmp_path / "a.sqlite"
    if kind == "random":
        path.write_bytes(np.random.default_rng(0).bytes(8192))
    elif kind == "json":
        path.write_text(json.dumps({"plans": [1, 2, 3]}))
    elif kind == "short":
        path.write_bytes(b"SQLite")
    elif kind == "directory":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "foreign-sqlite":
        conn = sqlite3.connect(path)
        conn.execute("CREATE TABLE users (name TEXT)")
        conn.commit()
        conn.close()
    elif kind == "corrupt":  # an archive's header, then junk
        with PlanStore(path) as store:
            store.record_many([plan(i) for i in range(20)])
        good = path.read_bytes()
        path.write_bytes(good[:100] + np.random.default_rng(1).bytes(len(good) - 100))
    else:
        PlanStore(path).close()
        conn = sqlite3.connect(path)
        if kind == "trigger":  # something that would run on our writes: never
            conn.execute("CREATE TABLE log (x)")
            conn.execute("CREATE TRIGGER t AFTER INSERT ON plans BEGIN INSERT INTO log VALUES (1); END")
        else:
            conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
        conn.commit()
        conn.close()
    before = path.read_bytes() if path.is_file() else None
    with pytest.raises(UserError) as e:
        PlanStore(path)
    text = one_line(e)
    want = {"random": "not an SQLite database", "json": "not an SQLite database", "short": "not an SQLite database",
            "directory": "not a regular file", "fifo": "not a regular file", "foreign-sqlite": "not a plan archive",
            "trigger": "not a plan archive", "newer": "newer", "corrupt": "corrupt"}[kind]
    assert want in text
    if before is not None:
        assert path.read_bytes() == before  # refused files are left as they were


def test_corrupt_rows_are_one_line_errors(tmp_path):
    path = tmp_path / "a.sqlite"
    with PlanStore(path) as store:
        store.record_many([plan(0), plan(1)])
    conn = sqlite3.connect(path)
    conn.execute("UPDATE plans SET motion = x'00', situation = '[1]' WHERE id = 2")
    conn.commit()
    conn.close()
    with PlanStore(path) as store:
        for read in (store.rows, store.motions):
            with pytest.raises(UserError) as e:
                read()
            assert "plan 2 has a corrupt" in one_line(e)
        assert store.rows(limit=1, newest_first=False)[0]["id"] == 1


@pytest.mark.parametrize("column, value", [("target", "'abc'"), ("landing_x", "'nan'"), ("evaluations", "'many'"),
                                           ("solved", "'yes'")])
def test_text_in_a_number_column_is_one_line(tmp_path, column, value):
    """A file edited by hand: every reader (list, export, the planner's screening) refuses the plan in one
    line naming it and the column, never a traceback from formatting or float()."""
    path = tmp_path / "a.sqlite"
    with PlanStore(path) as store:
        store.record_many([plan(0), plan(1)])
    conn = sqlite3.connect(path)
    conn.execute(f"UPDATE plans SET {column} = {value} WHERE id = 2")
    conn.commit()
    conn.close()
    with PlanStore(path) as store:
        with pytest.raises(UserError) as e:
            store.rows()
        assert f"plan 2: '{column}'" in one_line(e)
        with pytest.raises(UserError):
            store.export(tmp_path / "x.npz", "npz")
        assert not (tmp_path / "x.npz").exists()
        if column == "target":
            with pytest.raises(UserError, match="plan 2: 'target'"):
                store.motions()


def test_missing_file_without_create(tmp_path):
    with pytest.raises(UserError) as e:
        PlanStore(tmp_path / "none.sqlite", create=False)
    assert "does not exist" in one_line(e)
    assert not (tmp_path / "none.sqlite").exists()
    with pytest.raises(UserError) as e:
        PlanStore(tmp_path / "no" / "dir" / "a.sqlite")
    one_line(e)
    empty = tmp_path / "empty.sqlite"
    empty.touch()  # an empty file is an empty database: it becomes an archive, but not for a reader
    with pytest.raises(UserError, match="empty file, not a plan archive"):
        PlanStore(empty, create=False)
    assert empty.stat().st_size == 0  # `throwing archive list` left a 24 KB database in the file it read
    with PlanStore(empty) as store:
        assert store.count() == 0


# ---------------------------------------------------------------------------- concurrency
def _record_worker(path, k, n):
    store = PlanStore(path)
    for i in range(n):
        store.record(plan(1000 * k + i, seed=k))
    store.close()


def test_four_processes_write_at_once(tmp_path):
    path = str(tmp_path / "a.sqlite")  # not created beforehand: the four race to create it too
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_record_worker, args=(path, k, 50)) for k in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    with PlanStore(path) as store:
        assert store.count() == 200 and store.integrity() == "ok"
        seeds = [r["seed"] for r in store.rows()]
        assert sorted(seeds.count(k) for k in range(4)) == [50] * 4


def _record_inherited(store):
    store.record(plan(7))
    store.record(plan(8))


def test_store_across_fork_and_pickle(tmp_path):
    store = PlanStore(tmp_path / "a.sqlite")
    store.record(plan(0))
    p = multiprocessing.get_context("fork").Process(target=_record_inherited, args=(store,))
    p.start()
    p.join(60)
    assert p.exitcode == 0
    store.record(plan(1))  # the parent's connection is unharmed by the child's
    assert store.count() == 4
    import pickle

    copy = pickle.loads(pickle.dumps(store))  # what a spawned worker gets: the path, its own connection
    assert copy.count() == 4 and copy._conn is not store._conn
    copy.close()
    store.close()


_KILLED_WRITER = """
import sys
sys.path.insert(0, {root!r})
import numpy as np
from search.plan_store import PlanStore
store = PlanStore({path!r})
rng = np.random.default_rng(0)
row = dict(situation={{"name": "r", "description": "x" * 3000}}, target=1.0, solved=True, evaluations=1,
           method="plan", backend="analytic", seed=0, seconds=0.1)
n = 0
while True:
    k = 1 + n % 3
    store.record_many([dict(row, motion=rng.normal(size=33)) for _ in range(k)])
    n += k
    print(n, flush=True)
"""


def test_sigkill_mid_write_keeps_every_commit(tmp_path):
    path = tmp_path / "a.sqlite"
    child = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER.format(root=str(ROOT), path=str(path))],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    reported, buf, deadline = 0, "", time.monotonic() + 120
    try:
        while reported < 100:
            assert time.monotonic() < deadline, "the writer committed too slowly"
            ready, _, _ = select.select([child.stdout], [], [], 1.0)
            if ready:
                chunk = os.read(child.stdout.fileno(), 65536).decode()
                assert chunk, f"the writer ended: {child.stderr.read()[-500:]}"
                buf += chunk
                lines = buf.split("\n")
                reported = max([reported] + [int(x) for x in lines[:-1] if x.strip()])
                buf = lines[-1]
    finally:
        child.send_signal(signal.SIGKILL)
        rest, _ = child.communicate(timeout=30)
    assert child.returncode == -signal.SIGKILL
    reported = max([reported] + [int(x) for x in (buf + rest).split("\n") if x.strip()])
    with PlanStore(path) as store:
        assert store.integrity() == "ok"
        assert store.count() >= reported
        ids, motions, _, _ = store.motions()
        assert len(ids) == store.count() and np.isfinite(motions).all()
        store.record(plan(0))  # and it takes writes again


# ---------------------------------------------------------------------------- prune and export
def test_prune(tmp_path):
    with PlanStore(tmp_path / "a.sqlite") as store:
        ids = store.record_many([plan(i) for i in range(9)] + [plan(9, created=time.time() - 5 * 86_400)])
        assert store.prune(older_than_s=86_400) == 1  # the old one (recorded last, created long ago)
        assert store.prune(keep=6) == 3
        assert [r["id"] for r in store.rows(newest_first=False)] == ids[3:9]
        assert store.prune(not_clean=True) == 4  # refused (False) and never judged (None)
        assert [r["clean_on_mujoco"] for r in store.rows()] == [True, True]
        assert store.prune(keep=5) == 0 and store.prune(keep=0) == 2 and store.count() == 0
        assert store.integrity() == "ok"


def test_export(tmp_path):
    path = tmp_path / "a.sqlite"
    rows = [plan(i) for i in range(5)]
    with PlanStore(path) as store:
        store.record_many(rows)
        assert store.export(tmp_path / "p.jsonl", "jsonl") == 5
        lines = (tmp_path / "p.jsonl").read_text().splitlines()
        got = [json.loads(line) for line in lines]
        assert len(got) == 5 and [g["seed"] for g in got] == list(range(5))
        assert np.array(got[2]["motion"]).tobytes() == np.asarray(rows[2]["motion"]).tobytes()
        assert got[0]["situation"] == rows[0]["situation"]
        assert store.export(tmp_path / "p.npz", "npz") == 5
        data = load_npz(tmp_path / "p.npz")
        assert data["motions"].shape == (5, MOTION_SIZE)
        assert data["motions"].tobytes() == np.stack([r["motion"] for r in rows]).tobytes()
        assert data["clean"].tolist() == [1, 0, -1, 1, 0] and data["solved"].dtype == bool
        assert np.isnan(data["landing_x_mujoco"][2]) and data["ids"].tolist() == list(range(1, 6))
        assert data["meta"]["schema_version"] == 1 and len(data["meta"]["rows"]) == 5
        assert "motion" not in data["meta"]["rows"][0]
        for onto in (path, Path(str(path) + "-wal")):
            with pytest.raises(UserError) as e:
                store.export(onto, "jsonl")
            assert "input" in one_line(e)
        with pytest.raises(UserError):
            store.export(tmp_path / "p.csv", "csv")
        assert store.count() == 5 and store.integrity() == "ok"
    with PlanStore(tmp_path / "empty.sqlite") as empty:
        assert empty.export(tmp_path / "e.npz", "npz") == 0
        assert load_npz(tmp_path / "e.npz")["motions"].shape == (0, MOTION_SIZE)


# ---------------------------------------------------------------------------- the command
def command(*argv):
    """Run ``throwing archive ARGV`` through the command's own parser: (exit status, stdout)."""
    from app.commands import archive

    parser = argparse.ArgumentParser(prog="throwing")
    archive.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["archive", *map(str, argv)])
    return args.func(args)


def test_command_list_export_prune(tmp_path, capsys):
    path = tmp_path / "a.sqlite"
    with PlanStore(path) as store:
        store.record_many([plan(i) for i in range(7)])
    assert command("list", "--archive", path, "--limit", 3) == 0
    out = capsys.readouterr().out
    assert "room-0" in out and "3 shown" in out and "holds 7 plans, 4 solved, 3 clean on MuJoCo" in out
    assert command("list", "--archive", path, "--limit", 0, "--solved", "yes", "--clean", "no", "--json") == 0
    body = json.loads(capsys.readouterr().out)
    assert [r["id"] for r in body["rows"]] == [5] and body["counts"]["matching"] == 1
    assert command("export", "--archive", path, "--out", tmp_path / "x.npz") == 0
    assert "wrote 7 plans (npz)" in capsys.readouterr().out
    assert load_npz(tmp_path / "x.npz")["motions"].shape == (7, MOTION_SIZE)
    assert command("export", "--archive", path, "--out", tmp_path / "x.jsonl", "--json") == 0
    assert json.loads(capsys.readouterr().out)["format"] == "jsonl"
    with pytest.raises(UserError) as e:
        command("export", "--archive", path, "--out", path)
    assert "input" in one_line(e)
    assert command("prune", "--archive", path, "--keep", 5, "--not-clean") == 0
    assert "removed 5 plans" in capsys.readouterr().out and PlanStore(path).count() == 2
    with pytest.raises(FieldError) as e:
        command("prune", "--archive", path)
    assert "--keep or --older-than-days or --not-clean" in e.value.for_cli()
    with pytest.raises(SystemExit) as e:  # a field without a default is a required flag (argparse's one line)
        command("export", "--archive", path)
    assert e.value.code == 2
    assert "the following arguments are required: --out" in capsys.readouterr().err


def test_command_missing_archive_creates_nothing(tmp_path, monkeypatch):
    from app.commands import archive

    monkeypatch.chdir(tmp_path)
    assert archive.DEFAULT_ARCHIVE == "out/archive.sqlite"
    assert archive.FORMATS == plan_store.FORMATS
    for argv in (["list"], ["export", "--out", "x.jsonl"], ["prune", "--keep", "1"],
                 ["list", "--archive", "missing.sqlite"]):
        with pytest.raises(UserError) as e:
            command(*argv)
        assert "does not exist" in one_line(e)
    assert sorted(os.listdir(tmp_path)) == []
