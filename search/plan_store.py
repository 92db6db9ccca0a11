"""The planner's archive of plans: one embedded SQLite file (the standard library's ``sqlite3``), one
row per plan, written by any number of processes at once.

Why SQLite: the planning service's workers each finish searches on their own and must add a row
without a server, a lock file of our own or a rewrite of the whole archive (an .npz would be
rewritten on every plan, and two writers would lose each other's rows). SQLite gives atomic,
durable commits and concurrent writers on one file.

Schema (version :data:`SCHEMA_VERSION`)::

    CREATE TABLE plans (
        id               INTEGER PRIMARY KEY AUTOINCREMENT,  -- never reused, even after a prune
        created          REAL    NOT NULL,  -- unix time [s] the plan was recorded
        situation        TEXT    NOT NULL,  -- the room as JSON: the dict of its TOML keys (<= 64 KiB)
        target           REAL    NOT NULL,  -- the landing target [m], in (0, 10)
        motion           BLOB    NOT NULL,  -- 33 little-endian float64: theta_init (3), weights (3 x 10)
        solved           INTEGER NOT NULL,  -- 0/1: solved on the search backend
        clean_on_mujoco  INTEGER,           -- 0/1, NULL where MuJoCo did not judge it
        landing_x        REAL,              -- landing on the analytic backend [m], NULL if unknown
        landing_x_mujoco REAL,              -- landing on MuJoCo [m], NULL if not simulated there
        evaluations      INTEGER NOT NULL,  -- simulated motions the search spent
        method           TEXT    NOT NULL,  -- plan, cma, gradient, ...
        backend          TEXT    NOT NULL,  -- the search backend: analytic or mujoco
        seed             INTEGER NOT NULL,  -- the search's seed
        generator        TEXT,              -- the generator (checkpoint) searched, NULL for none
        seconds          REAL    NOT NULL   -- wall time of the search [s]
    );
    CREATE INDEX plans_by_verdict ON plans (solved, clean_on_mujoco);
    CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);  -- ('schema_version', '1')

"Newest" means the last recorded (the highest id): ``rows(newest_first=True)`` and ``prune(keep=N)``
go by it; ``prune(older_than_s=...)`` goes by ``created``.

Concurrency and durability:

- The file is in WAL journal mode (readers never block the writer, nor the writer them) with a
  :data:`BUSY_TIMEOUT_S` busy timeout, and every write is one short ``BEGIN IMMEDIATE ... COMMIT``:
  no transaction stays open between calls. Two writers queue for the write lock, up to the timeout.
- A connection belongs to one process: :class:`PlanStore` opens its connection lazily, per process
  id, so a store created before a fork (or pickled to a spawned worker) opens a fresh one in the
  child and never touches the parent's. Within a process, threads share the connection under a lock.
- A writer killed (SIGKILL) in the middle of a write leaves the file readable with every committed
  row: SQLite's atomic commit (the WAL is replayed or ignored by the next reader), with
  ``synchronous = FULL`` so a commit that returned is on disk.

What is refused, as one-line :class:`~throwing.errors.UserError` s: a file that is not an SQLite
database, an SQLite database that is not a plan archive of this schema (other tables, triggers,
views: nothing in a foreign file is ever run, and ``trusted_schema`` is off), an archive of a newer
schema version, rows with bad types or values, and growth beyond :data:`MAX_ROWS` rows or
:data:`MAX_BYTES` bytes.
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import os
import sqlite3
import stat
import threading
import time
from pathlib import Path
from urllib.parse import quote

import numpy as np

from throwing.errors import COUNT_MAX, MAX_TARGET_DISTANCE, SEED_MAX, UserError

#: The schema this module writes (and the newest it reads).
SCHEMA_VERSION = 1
#: Motion numbers per plan: theta_init (3) + weights (3 x 10).
MOTION_SIZE = 33
#: Most rows an archive holds: a bound on the file and on what rows() / motions() / export load.
MAX_ROWS = 1_000_000
#: Largest archive file [bytes] a record may grow (pages in use; 1M rows of plain rooms need ~1 GiB).
MAX_BYTES = 8 * 1024 ** 3
#: Largest situation JSON [bytes] of one row: above any situation a file or a body may hold (a TOML file
#: of at most 64 KiB, whose escapes JSON may write six times longer; a room of 16 boxes is about 1 KiB).
MAX_SITUATION_BYTES = 8 * 64 * 1024
#: Longest method / backend name, and the longest generator text (a checkpoint path).
MAX_NAME_CHARS = 64
MAX_GENERATOR_CHARS = 1024
#: How long a writer waits for another's write lock before giving up [s].
BUSY_TIMEOUT_S = 10.0
#: Export formats.
FORMATS = ("jsonl", "npz")

_SQLITE_MAGIC = b"SQLite format 3\x00"

_SCHEMA = (
    """CREATE TABLE plans (
        id               INTEGER PRIMARY KEY AUTOINCREMENT,
        created          REAL    NOT NULL,
        situation        TEXT    NOT NULL,
        target           REAL    NOT NULL,
        motion           BLOB    NOT NULL,
        solved           INTEGER NOT NULL,
        clean_on_mujoco  INTEGER,
        landing_x        REAL,
        landing_x_mujoco REAL,
        evaluations      INTEGER NOT NULL,
        method           TEXT    NOT NULL,
        backend          TEXT    NOT NULL,
        seed             INTEGER NOT NULL,
        generator        TEXT,
        seconds          REAL    NOT NULL
    )""",
    "CREATE INDEX plans_by_verdict ON plans (solved, clean_on_mujoco)",
    "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
)
#: The columns of a row, in the table's order.
COLUMNS = ("id", "created", "situation", "target", "motion", "solved", "clean_on_mujoco", "landing_x",
           "landing_x_mujoco", "evaluations", "method", "backend", "seed", "generator", "seconds")
_REQUIRED = ("situation", "target", "motion", "solved", "evaluations", "method", "backend", "seed", "seconds")
_OPTIONAL = ("created", "clean_on_mujoco", "landing_x", "landing_x_mujoco", "generator")
_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.+")

_expected_master = None


def _expected_schema() -> set:
    """The (type, name, table, sql) rows of sqlite_master of a fresh archive, as SQLite normalises them
    (made once in memory: what an archive's file must hold, exactly; AUTOINCREMENT adds
    sqlite_sequence, the primary key of meta its automatic index)."""
    global _expected_master
    if _expected_master is None:
        mem = sqlite3.connect(":memory:")
        try:
            for sql in _SCHEMA:
                mem.execute(sql)
            _expected_master = set(mem.execute("SELECT type, name, tbl_name, sql FROM sqlite_master"))
        finally:
            mem.close()
    return _expected_master


# ---------------------------------------------------------------------------- row checks
def _bool(row, key, where, optional=False):
    v = row.get(key)
    if v is None and optional:
        return None
    if isinstance(v, (bool, np.bool_)) or (isinstance(v, numbers.Integral) and v in (0, 1)):
        return int(bool(v))
    raise UserError(f"{where}: '{key}' must be true or false{' or null' if optional else ''}, got {str(v)[:40]!r}")


def _real(row, key, where, lo=None, hi=None, open_=False, optional=False):
    v = row.get(key)
    if v is None and optional:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        raise UserError(f"{where}: '{key}' must be a number, got {type(v).__name__}")
    try:
        f = float(v)
    except (OverflowError, ValueError):
        f = math.inf
    if not math.isfinite(f):
        raise UserError(f"{where}: '{key}' must be a finite number, got {v}")
    if (lo is not None and (f <= lo if open_ else f < lo)) or (hi is not None and (f >= hi if open_ else f > hi)):
        bounds = f"({lo:g}, {hi:g})" if open_ else f"[{lo:g}, {hi:g}]"
        raise UserError(f"{where}: '{key}' must lie in {bounds}, got {f:g}")
    return f


def _int(row, key, where, lo, hi):
    v = row.get(key)
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
        raise UserError(f"{where}: '{key}' must be an integer, got {type(v).__name__}")
    if not lo <= int(v) <= hi:
        raise UserError(f"{where}: '{key}' must lie in [{lo}, {hi}], got {int(v)}")
    return int(v)


def _name(row, key, where):
    v = row.get(key)
    if not isinstance(v, str) or not 1 <= len(v) <= MAX_NAME_CHARS or not set(v) <= _NAME_CHARS:
        raise UserError(f"{where}: '{key}' must be 1-{MAX_NAME_CHARS} letters, digits and _-.+, got {str(v)[:40]!r}")
    return v


def _situation_json(value, where) -> str:
    """The room as compact JSON (sorted keys): a dict of a situation's TOML keys, or a Situation."""
    from throwing.situation import Situation

    if isinstance(value, Situation):
        value = value.to_toml_dict()
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise UserError(f"{where}: 'situation' must be a dict of a situation's TOML keys, got {type(value).__name__}")
    fields = {f for f in Situation.__dataclass_fields__}
    unknown = sorted(set(value) - fields)
    if unknown:
        raise UserError(f"{where}: 'situation' has unknown key {unknown[0][:40]!r} (not a situation's key)")
    try:
        text = json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError, RecursionError) as e:
        raise UserError(f"{where}: 'situation' is not plain JSON ({type(e).__name__}: {str(e)[:60]})") from None
    size = len(text.encode("utf-8"))
    if size > MAX_SITUATION_BYTES:
        raise UserError(f"{where}: 'situation' is {size:,} bytes of JSON, more than a room may be "
                        f"({MAX_SITUATION_BYTES:,})")
    return text


def _motion_blob(value, where) -> bytes:
    from throwing.errors import check_real_array

    m = check_real_array(value, f"{where}: 'motion'", shape=(MOTION_SIZE,), finite=True)
    return m.astype("<f8").tobytes()


def check_row(row, where="plan") -> tuple:
    """The values of the columns after ``id`` (:data:`COLUMNS`) of one plan `row` (a dict), checked;
    UserError (one line, naming `where` and the key) otherwise. ``created`` defaults to now; ``id`` is
    ignored (a new one is given), so rows read from one archive may be recorded into another."""
    if not isinstance(row, dict):
        raise UserError(f"{where} must be a dict of columns, got {type(row).__name__}")
    unknown = sorted(set(row) - set(COLUMNS))
    if unknown:
        raise UserError(f"{where}: unknown key {str(unknown[0])[:40]!r} (allowed: {', '.join(COLUMNS[1:])})")
    missing = [k for k in _REQUIRED if k not in row]
    if missing:
        raise UserError(f"{where}: missing key '{missing[0]}' (required: {', '.join(_REQUIRED)})")
    generator = row.get("generator")
    if generator is not None and (not isinstance(generator, str) or not 1 <= len(generator) <= MAX_GENERATOR_CHARS
                                  or not generator.isprintable()):
        raise UserError(f"{where}: 'generator' must be null or 1-{MAX_GENERATOR_CHARS} printable characters, "
                        f"got {str(generator)[:40]!r}")
    from throwing.backends import BACKENDS

    backend = _name(row, "backend", where)
    if backend not in BACKENDS:
        raise UserError(f"{where}: 'backend' must be one of {', '.join(BACKENDS)}, got {backend!r}")
    created = time.time() if row.get("created") is None else _real(row, "created", where, 0, 1e11)
    return (created,
            _situation_json(row["situation"], where),
            _real(row, "target", where, 0.0, MAX_TARGET_DISTANCE, open_=True),
            _motion_blob(row["motion"], where),
            _bool(row, "solved", where),
            _bool(row, "clean_on_mujoco", where, optional=True),
            _real(row, "landing_x", where, -1e6, 1e6, optional=True),
            _real(row, "landing_x_mujoco", where, -1e6, 1e6, optional=True),
            _int(row, "evaluations", where, 0, COUNT_MAX),
            _name(row, "method", where),
            backend,
            _int(row, "seed", where, 0, SEED_MAX),
            generator,
            _real(row, "seconds", where, 0, 1e9))


# ---------------------------------------------------------------------------- the store
class PlanStore:
    """An archive of plans in the SQLite file `path` (see the module's doc for the schema).

    `create`: make the file (and its tables) where it is missing; with False a missing file is a
    UserError (the ``throwing archive`` commands never create one). The file is checked when the
    store is made and again by every process that opens it."""

    def __init__(self, path, create: bool = True):
        if not isinstance(path, (str, os.PathLike)):
            raise UserError(f"an archive's path must be a path, got {type(path).__name__}")
        self.path = Path(path)
        self._create = create
        self._lock = threading.RLock()
        self._conn = None
        self._pid = None
        with self._lock:
            self._connection()

    # -------------------------------------------------------------- connection
    def __getstate__(self):  # a spawned worker gets the path and opens its own connection
        return {"path": self.path, "create": self._create}

    def __setstate__(self, state):
        self.path, self._create = state["path"], state["create"]
        self._lock, self._conn, self._pid = threading.RLock(), None, None

    def _check_file(self):
        """UserError where `path` is not a file SQLite may open as an archive (checked before SQLite
        sees it: a FIFO would hang it, a directory or a text file would give a traceback)."""
        from throwing.fileio import check_output

        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            if not self._create:
                raise UserError(f"archive {self.path} does not exist") from None
            check_output(self.path, what="archive", extra_suffixes=("-wal", "-shm", "-journal"))
            return
        except OSError as e:
            raise UserError(f"archive {self.path} cannot be read: {e.strerror}") from None
        if not stat.S_ISREG(st.st_mode):
            raise UserError(f"archive {self.path} is not a regular file")
        if st.st_size == 0:
            if not self._create:  # the archive commands read (or prune) an archive: they never make one
                raise UserError(f"archive {self.path} is an empty file, not a plan archive")
            return  # an empty file is an empty database to SQLite: it becomes a new archive
        try:
            with open(self.path, "rb", opener=lambda p, flags: os.open(p, flags | os.O_NONBLOCK)) as f:
                head = f.read(len(_SQLITE_MAGIC))
        except OSError as e:
            raise UserError(f"archive {self.path} cannot be read: {e.strerror}") from None
        if head != _SQLITE_MAGIC:
            raise UserError(f"archive {self.path} is not an SQLite database (not a plan archive)")

    def _connection(self) -> sqlite3.Connection:
        """This process's connection, opened (and the file checked, created where allowed) on first use.
        A connection inherited through a fork is left alone (neither used nor closed: closing it
        here could disturb the parent's)."""
        if self._conn is not None and self._pid == os.getpid():
            return self._conn
        if self._conn is not None:
            _INHERITED.append(self._conn)
            self._conn = None
        self._check_file()
        uri = f"file:{quote(str(self.path.absolute()))}?mode={'rwc' if self._create else 'rw'}"
        try:
            conn = sqlite3.connect(uri, uri=True, timeout=BUSY_TIMEOUT_S, isolation_level=None,
                                   check_same_thread=False)
        except sqlite3.Error as e:
            raise UserError(f"archive {self.path} cannot be opened ({e})") from None
        try:
            with self._errors():
                conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
                conn.execute("PRAGMA trusted_schema = OFF")
                conn.execute("PRAGMA synchronous = FULL")
                self._prepare(conn)
        except BaseException:
            conn.close()
            raise
        self._conn, self._pid = conn, os.getpid()
        return conn

    def _master(self, conn) -> set:
        return set(conn.execute("SELECT type, name, tbl_name, sql FROM sqlite_master"))

    def _prepare(self, conn):
        """Create the tables in an empty database; check an existing one is an archive of this schema
        (exactly: no other tables, no triggers or views) and of a version this module reads; WAL mode."""
        if not self._master(conn):
            self._wal(conn)
            conn.execute("BEGIN IMMEDIATE")
            try:
                if not self._master(conn):  # another process may have made it meanwhile
                    for sql in _SCHEMA:
                        conn.execute(sql)
                    conn.execute("INSERT INTO meta (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                conn.execute("COMMIT")
            except BaseException:
                _rollback(conn)
                raise
        master = self._master(conn)
        expected = _expected_schema()
        if master != expected:
            names = sorted(f"{t} {n}" for t, n, _, _ in master - expected)
            raise UserError(f"archive {self.path} is an SQLite database but not a plan archive of this schema"
                            + (f" (it has {', '.join(names)[:80]})" if names else " (its tables differ)"))
        got = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchall()
        try:
            version = int(got[0][0])
        except (IndexError, TypeError, ValueError):
            raise UserError(f"archive {self.path} has no readable schema version (not a plan archive)") from None
        if version > SCHEMA_VERSION:
            raise UserError(f"archive {self.path} has schema version {version}, newer than this version of the "
                            f"project reads ({SCHEMA_VERSION}); update the project")
        if version < 1:
            raise UserError(f"archive {self.path} has an unknown schema version {version}")
        self._wal(conn)

    def _wal(self, conn):
        """WAL journal mode (persistent in the file). Switching needs a moment without other
        connections' locks, so it is retried up to the busy timeout; a file system without shared
        memory keeps its rollback journal (still atomic, only readers then wait for writers)."""
        deadline = time.monotonic() + BUSY_TIMEOUT_S
        while True:
            try:
                if conn.execute("PRAGMA journal_mode").fetchone()[0].lower() == "wal":
                    return
                conn.execute("PRAGMA journal_mode = WAL").fetchall()
                return
            except sqlite3.OperationalError as e:
                if "locked" not in str(e) and "busy" not in str(e) or time.monotonic() > deadline:
                    raise
                time.sleep(0.02)

    @contextlib.contextmanager
    def _errors(self):
        """SQLite's errors as one-line UserErrors naming the archive."""
        try:
            yield
        except UserError:
            raise
        except sqlite3.OperationalError as e:
            text = str(e)
            if "locked" in text or "busy" in text:
                raise UserError(f"archive {self.path} is busy: another process held it for over "
                                f"{BUSY_TIMEOUT_S:g} s; try again") from None
            if "full" in text:
                raise UserError(f"archive {self.path}: the disk is full") from None
            raise UserError(f"archive {self.path} cannot be used ({text[:120]})") from None
        except sqlite3.DatabaseError as e:  # not a database, malformed, ...
            raise UserError(f"archive {self.path} is corrupt or not a plan archive ({str(e)[:120]})") from None

    @contextlib.contextmanager
    def _read(self):
        with self._lock, self._errors():
            yield self._connection()

    @contextlib.contextmanager
    def _write(self):
        """One short write transaction (BEGIN IMMEDIATE: the write lock is taken at once, waiting up
        to the busy timeout), committed on leaving, rolled back on any error."""
        with self._lock, self._errors():
            conn = self._connection()
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
                conn.execute("COMMIT")
            except BaseException:
                _rollback(conn)
                raise

    def close(self):
        """Close this process's connection (a later call opens a new one)."""
        with self._lock:
            if self._conn is not None and self._pid == os.getpid():
                with contextlib.suppress(sqlite3.Error):
                    self._conn.close()
            self._conn = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"PlanStore({str(self.path)!r})"

    # -------------------------------------------------------------- writes
    def record(self, row: dict) -> int:
        """Add one plan (a dict of :data:`COLUMNS`; see :func:`check_row`) in its own transaction;
        returns its id."""
        return self.record_many([row])[0]

    def record_many(self, rows) -> list[int]:
        """Add plans, all checked first, in one transaction (all or none); returns their ids."""
        rows = list(rows)
        if len(rows) > MAX_ROWS:
            raise UserError(f"{len(rows):,} plans at once; an archive holds at most {MAX_ROWS:,}")
        values = [check_row(r, "plan" if len(rows) == 1 else f"plan {i}") for i, r in enumerate(rows)]
        if not values:
            return []
        ids = []
        with self._write() as conn:
            self._check_room(conn, len(values))
            for v in values:
                cur = conn.execute(f"INSERT INTO plans ({', '.join(COLUMNS[1:])}) "
                                   f"VALUES ({', '.join('?' * len(v))})", v)
                ids.append(cur.lastrowid)
        return ids

    def _check_room(self, conn, n):
        top = conn.execute("SELECT max(id) FROM plans").fetchone()[0] or 0
        if top + n > MAX_ROWS:  # ids only grow: count exactly only when they pass the bound
            have = conn.execute("SELECT count(*) FROM plans").fetchone()[0]
            if have + n > MAX_ROWS:
                raise UserError(f"archive {self.path} holds {have:,} plans; {n:,} more would pass the bound of "
                                f"{MAX_ROWS:,} (throwing archive prune)")
        pages = conn.execute("PRAGMA page_count").fetchone()[0] - conn.execute("PRAGMA freelist_count").fetchone()[0]
        size = pages * conn.execute("PRAGMA page_size").fetchone()[0]
        if size > MAX_BYTES:
            raise UserError(f"archive {self.path} holds {size / 1024 ** 3:.1f} GiB of plans, more than an archive "
                            f"may ({MAX_BYTES / 1024 ** 3:.0f} GiB; throwing archive prune)")

    def prune(self, keep: int | None = None, older_than_s: float | None = None, not_clean: bool = False) -> int:
        """Remove the plans that meet any criterion: all but the newest `keep` (the last recorded),
        those recorded more than `older_than_s` seconds ago, and with `not_clean` those not judged
        clean on MuJoCo (0 or NULL). Returns how many were removed; the file is then compacted
        (VACUUM, and the WAL truncated). At least one criterion is needed."""
        if keep is None and older_than_s is None and not not_clean:
            raise UserError("prune needs at least one criterion: keep, older_than_s or not_clean")
        where, args = [], []
        if keep is not None:
            keep = _int({"keep": keep}, "keep", "prune", 0, COUNT_MAX)
            where.append("id NOT IN (SELECT id FROM plans ORDER BY id DESC LIMIT ?)")
            args.append(keep)
        if older_than_s is not None:
            older_than_s = _real({"older_than_s": older_than_s}, "older_than_s", "prune", 0, 1e11)
            where.append("created < ?")
            args.append(time.time() - older_than_s)
        if not_clean:
            where.append("clean_on_mujoco IS NOT 1")
        with self._write() as conn:
            removed = conn.execute(f"DELETE FROM plans WHERE {' OR '.join(where)}", args).rowcount
        if removed:
            with self._lock:
                conn = self._connection()
                # outside any transaction, as VACUUM must be; best effort: while other processes
                # hold the file it may be busy, and the rows are gone either way
                with contextlib.suppress(sqlite3.OperationalError):
                    conn.execute("VACUUM")
                    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
        return removed

    # -------------------------------------------------------------- reads
    @staticmethod
    def _filter(solved, clean) -> tuple[str, list]:
        where, args = [], []
        for column, value, name in (("solved", solved, "solved"), ("clean_on_mujoco", clean, "clean")):
            if value is None:
                continue
            if not isinstance(value, (bool, np.bool_)):
                raise UserError(f"{name} must be true, false or None, got {str(value)[:40]!r}")
            where.append(f"{column} = ?")
            args.append(int(bool(value)))
        return (" WHERE " + " AND ".join(where)) if where else "", args

    def count(self, solved: bool | None = None, clean: bool | None = None) -> int:
        """Plans in the archive, optionally only those (not) solved / (not) clean on MuJoCo (a row MuJoCo
        did not judge is neither clean nor not clean)."""
        where, args = self._filter(solved, clean)
        with self._read() as conn:
            return conn.execute(f"SELECT count(*) FROM plans{where}", args).fetchone()[0]

    def integrity(self) -> str:
        """SQLite's ``PRAGMA integrity_check``: "ok", or what is damaged."""
        with self._read() as conn:
            return "; ".join(r[0] for r in conn.execute("PRAGMA integrity_check").fetchall())

    def _decode(self, r) -> dict:
        """One stored plan as a dict, every column checked as :func:`check_row` checks a new one (a
        file edited by hand, with text in a number column, is one line naming the plan and the key)."""
        row = dict(zip(COLUMNS, r))
        row["situation"] = self._situation(row["situation"], row["id"])
        motion = self._motion(row["motion"], row["id"])
        check_row({**{k: v for k, v in row.items() if k != "id"}, "motion": motion},
                  where=f"archive {self.path}: plan {row['id']}")
        row["motion"] = motion.tolist()
        row["solved"] = bool(row["solved"])
        if row["clean_on_mujoco"] is not None:
            row["clean_on_mujoco"] = bool(row["clean_on_mujoco"])
        return row

    def _situation(self, text, id_):
        if not isinstance(text, str) or len(text) > MAX_SITUATION_BYTES:
            raise UserError(f"archive {self.path}: plan {id_} has a corrupt situation")
        try:
            d = json.loads(text)
        except (ValueError, RecursionError):
            d = None
        if not isinstance(d, dict):
            raise UserError(f"archive {self.path}: plan {id_} has a corrupt situation (not a JSON object)")
        return d

    def _motion(self, blob, id_) -> np.ndarray:
        if not isinstance(blob, bytes) or len(blob) != 8 * MOTION_SIZE:
            raise UserError(f"archive {self.path}: plan {id_} has a corrupt motion (not {MOTION_SIZE} float64)")
        return np.frombuffer(blob, dtype="<f8").astype(np.float64)

    def _select(self, conn, where, args, order, limit=None):
        sql = f"SELECT {', '.join(COLUMNS)} FROM plans{where} ORDER BY id {order}"
        if limit is not None:
            sql += " LIMIT ?"
            args = [*args, limit]
        return conn.execute(sql, args)

    def rows(self, limit: int | None = None, solved: bool | None = None, clean: bool | None = None,
             newest_first: bool = True) -> list[dict]:
        """The plans as dicts of :data:`COLUMNS` (``motion`` a list of 33 floats, ``situation`` a dict,
        ``solved`` / ``clean_on_mujoco`` bools or None), newest (last recorded) first or oldest first,
        at most `limit` of them."""
        if limit is not None:
            limit = _int({"limit": limit}, "limit", "rows", 0, COUNT_MAX)
        where, args = self._filter(solved, clean)
        with self._read() as conn:
            raw = self._select(conn, where, args, "DESC" if newest_first else "ASC", limit).fetchall()
        return [self._decode(r) for r in raw]

    def motions(self, clean_only: bool = False, solved_only: bool = False, since_id: int = 0):
        """The plans for the planner's screening, oldest first: ids (M,) int64, motions (M, 33) float64,
        targets (M,) float64 and the situations (M dicts; rows of one room share one dict: do not
        modify them). `clean_only`: only those clean on MuJoCo; `solved_only`: only those solved."""
        where = [c for c, on in (("clean_on_mujoco = 1", clean_only), ("solved = 1", solved_only),
                                 (f"id > {int(since_id)}", since_id > 0)) if on]
        sql = ("SELECT id, motion, target, situation FROM plans"
               + (" WHERE " + " AND ".join(where) if where else "") + " ORDER BY id")
        with self._read() as conn:
            raw = conn.execute(sql).fetchall()
        ids = np.array([r[0] for r in raw], dtype=np.int64)
        motions = np.empty((len(raw), MOTION_SIZE), dtype=np.float64)
        rooms, situations = {}, []
        for i, (id_, blob, _, text) in enumerate(raw):
            motions[i] = self._motion(blob, id_)
            if text not in rooms:
                rooms[text] = self._situation(text, id_)
            situations.append(rooms[text])
        if not np.isfinite(motions).all():
            raise UserError(f"archive {self.path} holds non-finite motion numbers (corrupt)")
        targets = np.array([_real({"target": r[2]}, "target", f"archive {self.path}: plan {r[0]}", 0.0,
                                  MAX_TARGET_DISTANCE, open_=True) for r in raw], dtype=np.float64)
        return ids, motions, targets, situations

    def export(self, path, fmt: str = "jsonl") -> int:
        """Write every plan (oldest first) to `path`, atomically: ``jsonl``, one JSON object per line
        (the dicts of :meth:`rows`); ``npz``, arrays ``ids`` (M,), ``motions`` (M, 33), ``targets``,
        ``solved`` (bool), ``clean`` (int8: 1 clean, 0 not, -1 not judged), ``landing_x``,
        ``landing_x_mujoco`` (NaN where unknown), ``evaluations``, ``seconds``, ``created``, and the rows
        without their motions as JSON in ``meta`` (``{"archive", "schema_version", "rows"}``). The
        output may not be the archive (nor its -wal / -shm files). Returns how many plans it holds
        (one consistent read: rows recorded meanwhile by other processes are in it or not, whole)."""
        from throwing import fileio

        if fmt not in FORMATS:
            raise UserError(f"export format must be one of {', '.join(FORMATS)}, got {str(fmt)[:40]!r}")
        inputs = [self.path] + [Path(str(self.path) + s) for s in ("-wal", "-shm", "-journal")]
        out = fileio.check_output(path, inputs=inputs, what="export")
        if fmt == "jsonl":
            written = 0

            def write(tmp):
                nonlocal written
                written = 0
                with self._read() as conn, open(tmp, "w", encoding="utf-8") as f:
                    cur = self._select(conn, "", [], "ASC")  # one statement: one snapshot of the file
                    while batch := cur.fetchmany(1000):
                        for r in batch:
                            f.write(fileio.json_text(self._decode(r), indent=None) + "\n")
                        written += len(batch)

            fileio.atomic_write(out, write)
            return written
        rows = self.rows(newest_first=False)
        m = len(rows)
        col = lambda k, dtype: np.array([r[k] for r in rows], dtype=dtype).reshape(m)
        nan = lambda k: np.array([np.nan if r[k] is None else r[k] for r in rows], dtype=np.float64).reshape(m)
        arrays = {"ids": col("id", np.int64),
                  "motions": np.array([r["motion"] for r in rows], dtype=np.float64).reshape(m, MOTION_SIZE),
                  "targets": col("target", np.float64), "solved": col("solved", bool),
                  "clean": np.array([-1 if r["clean_on_mujoco"] is None else int(r["clean_on_mujoco"]) for r in rows],
                                    dtype=np.int8).reshape(m),
                  "landing_x": nan("landing_x"), "landing_x_mujoco": nan("landing_x_mujoco"),
                  "evaluations": col("evaluations", np.int64), "seconds": col("seconds", np.float64),
                  "created": col("created", np.float64)}
        meta = {"archive": str(self.path), "schema_version": SCHEMA_VERSION,
                "rows": [{k: v for k, v in r.items() if k != "motion"} for r in rows]}
        fileio.save_npz(out, meta=meta, **arrays)
        return m


#: Connections inherited through a fork: kept referenced (never used, never closed) so that the
#: child's garbage collector does not close them under the parent.
_INHERITED: list = []


def _rollback(conn):
    with contextlib.suppress(sqlite3.Error):
        if conn.in_transaction:
            conn.execute("ROLLBACK")
