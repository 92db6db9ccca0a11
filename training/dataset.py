"""Levelled training dataset, by the paper's self-supervised recipe.

Random initial poses (uniform in the joint limits, at rest) and random weights (uniform in
the recipe's range) are simulated with the analytic backend; the valid ones are kept and
levelled: the target range is cut into equal bins and every bin gets the same count.

Determinism: candidate chunk c is drawn from ``default_rng([seed, c])`` and chunks are
consumed in order, so the file depends on the seed only (not on the worker count).
Resume: progress is saved atomically to ``OUT.partial.npz`` every few seconds, on every
interruption (Ctrl-C, SIGTERM, a second Ctrl-C while saving waits for the save) and once all
motions are in, before the final file is written; running the same command again continues from
there. The final file appears atomically (written to a temporary name, then renamed).
``OUT.lock`` (holding the PID) keeps a second run off the same output while one runs.
Workers: :class:`_Workers`, which never waits on a worker when it shuts down (no hang however
many workers there are).
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import queue
import signal
import time
from dataclasses import asdict, dataclass

import numpy as np

from throwing import analytic, fileio, primitives
from throwing.analytic import sample_candidates
from throwing.errors import Interrupted, UserError
from throwing.contract import FieldError
from throwing.spec import DEFAULT_SPEC, PAPER_WEIGHT_RANGE, TaskSpec

#: Weight ranges by recipe name; "uniform" is the project's default (see docs/task.md, "Geometry, bowl normal and weight range").
RECIPES = {"uniform": DEFAULT_SPEC.weight_range, "paper": PAPER_WEIGHT_RANGE}
DEFAULT_SIZE = 60_000
PAPER_SIZE = 282_500
#: Candidates per chunk (one unit of work and of determinism).
CHUNK = 1 << 17
#: Seconds between progress saves.
SAVE_EVERY = 30.0
DATASET_FORMAT = 1
#: Most --workers (each is a process of its own).
MAX_WORKERS = 512
#: Bytes per kept motion while building (the arrays, their concatenation and the shuffled copy).
BYTES_PER_KEPT = 4 * 8 * (3 + 3 * DEFAULT_SPEC.n_primitives + 1)
#: Bytes one worker needs to screen a chunk (its candidates, 264 B each, and the 8192-motion
#: screening batches, 1.1 KB per motion measured with tracemalloc), rounded up.
BYTES_PER_WORKER = CHUNK * 400


@dataclass(frozen=True)
class DataConfig:
    """Arguments of a dataset run; the resume state must match them exactly."""

    size: int = DEFAULT_SIZE
    """Number of motions in the levelled dataset."""
    seed: int = 0
    """Seed of the candidate stream."""
    recipe: str = "uniform"
    """Weight range: 'uniform' (the project's, spec.weight_range) or 'paper' ([-2, 2))."""
    n_bins: int = 24
    """Levelling bins over the target range (equal counts per bin)."""
    max_candidates: int = 2_000_000_000
    """Give up (error) after screening this many candidates."""
    level_to_rarest: bool = False
    """When max_candidates are spent before every bin is full: keep the rarest bin's count in every
    bin (a smaller, still levelled dataset) instead of giving up. Not part of the resume key (it
    does not change the candidate stream), so a run that gave up can be finished this way."""

    @property
    def weight_range(self):
        return RECIPES[self.recipe]

    def quotas(self) -> np.ndarray:
        q = np.full(self.n_bins, self.size // self.n_bins)
        q[: self.size % self.n_bins] += 1
        return q


def screen_chunk(args):
    """Screen candidate chunk c; returns (theta_init, weights, landing_x) of the valid ones."""
    seed, c, weight_range, spec = args
    rng = np.random.default_rng([seed, c])
    th, w = sample_candidates(rng, CHUNK, weight_range, spec)
    basis = primitives.basis(spec)
    valid = np.zeros(CHUNK, dtype=bool)
    x = np.full(CHUNK, np.nan)
    for i in range(0, CHUNK, 8192):
        valid[i:i + 8192], x[i:i + 8192] = analytic.screen(th[i:i + 8192], w[i:i + 8192], spec, basis)
    return th[valid], w[valid], x[valid]


def _worker_init():
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C


def _die_with_parent():
    """This worker dies with its parent, even by kill -9 (the project's one rule for it)."""
    from throwing.environment import die_with_parent

    die_with_parent()


def _worker_loop(tasks, results, parent, fn):
    _worker_init()
    _die_with_parent()
    while os.getppid() == parent:  # else the parent was killed: do not linger as an orphan
        try:
            item = tasks.get(timeout=1.0)
        except queue.Empty:
            continue
        if item is None or os.getppid() != parent:
            return
        c, args = item
        results.put((c, fn(args)))


class _Workers:
    """Worker processes screening chunks, results fetched by chunk index. Unlike
    ``multiprocessing.Pool`` (whose ``terminate()`` waits forever when a worker is blocked
    sending a large result nobody reads, issue 11), :meth:`close` kills the workers and never
    waits on them; a worker that dies is reported instead of waited for."""

    def __init__(self, n, fn=screen_chunk):
        ctx = mp.get_context("spawn")
        from throwing.environment import children_ignore_hangup

        with children_ignore_hangup():  # a hang-up of the process group is this process's to answer
            self.tasks, self.results, self.buffer = ctx.Queue(), ctx.Queue(), {}
            self.procs = [ctx.Process(target=_worker_loop, args=(self.tasks, self.results, os.getpid(), fn),
                                      daemon=True) for _ in range(n)]
            for p in self.procs:
                p.start()

    def submit(self, c, args):
        self.tasks.put((c, args))

    def result(self, c):
        while c not in self.buffer:
            try:
                k, r = self.results.get(timeout=1.0)
            except queue.Empty:
                dead = [p for p in self.procs if p.exitcode not in (None, 0)]
                if dead:
                    raise UserError(f"a worker process died (exit code {dead[0].exitcode}; out of memory?); "
                                    "progress is saved, rerun to resume (perhaps with fewer --workers)") from None
                continue
            self.buffer[k] = r
        return self.buffer.pop(c)

    def close(self):
        for p in self.procs:
            if p.is_alive():
                p.kill()
        for p in self.procs:
            p.join()
        for q in (self.tasks, self.results):
            q.cancel_join_thread()
            q.close()


@contextlib.contextmanager
def _held_signals(reraise=True):
    """Hold SIGINT / SIGTERM for the duration (a save, a state update); one that arrived meanwhile is
    raised as KeyboardInterrupt at the end (or dropped, with reraise=False, when already stopping).
    Handlers, not a signal mask: a mask would miss signals delivered to the helper threads."""
    import threading

    if threading.current_thread() is not threading.main_thread():  # signals only reach the main thread
        yield
        return
    got = []
    old = {s: signal.signal(s, lambda signum, frame: got.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if got and reraise:
        raise KeyboardInterrupt


class _State:
    """Accepted motions per bin plus counters; saved/loaded for resume."""

    def __init__(self, config: DataConfig, spec: TaskSpec):
        self.config, self.spec = config, spec
        self.edges = np.linspace(*spec.target_range, config.n_bins + 1)
        self.quota = config.quotas()
        self.next_chunk = 0
        self.candidates = 0
        self.seen = np.zeros(config.n_bins, dtype=np.int64)  # valid candidates per bin, kept or not
        self.th, self.w, self.x = [], [], []
        self.count = np.zeros(config.n_bins, dtype=np.int64)
        self.elapsed = 0.0

    def key(self):
        config = {k: v for k, v in asdict(self.config).items() if k != "level_to_rarest"}
        return json.dumps({"config": config, "spec": self.spec.fingerprint(), "chunk": CHUNK}, sort_keys=True)

    def bins(self, x):
        return np.clip(np.searchsorted(self.edges, x, side="right") - 1, 0, self.config.n_bins - 1)

    def add(self, th, w, x):
        # Counters and arrays must change together: hold Ctrl-C / SIGTERM until both have.
        with _held_signals():
            self._add(th, w, x)

    def _add(self, th, w, x):
        self.next_chunk += 1
        self.candidates += CHUNK
        b = self.bins(x)
        self.seen += np.bincount(b, minlength=self.config.n_bins)
        keep = np.zeros(len(x), dtype=bool)
        for k in np.unique(b):
            idx = np.flatnonzero(b == k)[: max(0, self.quota[k] - self.count[k])]
            keep[idx] = True
            self.count[k] += len(idx)
        self.th.append(th[keep]), self.w.append(w[keep]), self.x.append(x[keep])

    @property
    def done(self):
        return bool((self.count >= self.quota).all())

    def level_to_rarest(self):
        """Keep the first ``min(count)`` throws of every bin (the rarest bin's count): levelled again."""
        m = int(self.count.min())
        th, w, x = self.arrays()
        b = self.bins(x)
        keep = np.zeros(len(x), dtype=bool)
        for k in range(self.config.n_bins):
            keep[np.flatnonzero(b == k)[:m]] = True
        self.th, self.w, self.x = [th[keep]], [w[keep]], [x[keep]]
        self.count = np.full(self.config.n_bins, m, dtype=np.int64)
        self.quota = self.count.copy()

    def arrays(self):
        j = self.spec.n_primitives
        return (np.concatenate(self.th) if self.th else np.zeros((0, 3)),
                np.concatenate(self.w) if self.w else np.zeros((0, 3, j)),
                np.concatenate(self.x) if self.x else np.zeros(0))

    def save(self, path):
        th, w, x = self.arrays()
        fileio.save_npz(path, meta={"key": self.key(), "next_chunk": self.next_chunk,
                                    "candidates": self.candidates, "elapsed": self.elapsed},
                        theta_init=th, weights=w, landing_x=x, seen=self.seen, count=self.count)

    def load(self, path):
        d = fileio.load_npz(path, "resume file")
        meta = d.get("meta")
        if not isinstance(meta, dict):
            raise UserError(f"resume file {path} is corrupt (no 'meta'); delete it to start over")
        if meta.get("key") != self.key():
            raise UserError(f"{path} belongs to a run with other arguments; delete it or rerun those")
        try:
            self._load(d, meta, path)
        except UserError as e:
            raise UserError(f"resume file {path} is corrupt ({str(e).removeprefix(f'resume file {path}: ')}); "
                            "delete it to start over") from None

    def _load(self, d, meta, path):
        where, nb, spec = f"resume file {path}", self.config.n_bins, self.spec
        for k in ("next_chunk", "candidates"):
            if isinstance(meta.get(k), bool) or not isinstance(meta.get(k), int) or meta[k] < 0:
                raise UserError(f"'{k}' must be a count")
        if meta["candidates"] != meta["next_chunk"] * CHUNK:
            raise UserError("'candidates' does not match 'next_chunk'")
        elapsed = meta.get("elapsed")
        if isinstance(elapsed, bool) or not isinstance(elapsed, (int, float)) or not 0 <= elapsed < float("inf"):
            raise UserError("'elapsed' must be a number of seconds")
        th, w = fileio.check_motions(fileio.array(d, "theta_init", where, finite=False),
                                     fileio.array(d, "weights", where, finite=False), spec, where)
        x = fileio.array(d, "landing_x", where, (len(th),))
        seen, count = (fileio.array(d, k, where, (nb,)) for k in ("seen", "count"))
        if not all(np.array_equal(a, np.round(a)) and (a >= 0).all() for a in (seen, count)):
            raise UserError("'seen' and 'count' must be counts")
        if (count > self.quota).any() or (count > seen).any() or \
                not np.array_equal(np.bincount(self.bins(x), minlength=nb), count):
            raise UserError("'count' does not match the motions")
        self.next_chunk, self.candidates, self.elapsed = meta["next_chunk"], meta["candidates"], float(elapsed)
        self.seen, self.count = seen.astype(np.int64), count.astype(np.int64)
        self.th, self.w, self.x = [th], [w], [x]


def diversity(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, weight_range=None, n=2000, seed=0):
    """Spread of a set of motions, in units of the sampling ranges.

    Returns per-dimension standard deviation (mean over the 33 dimensions, and its
    minimum) and the median nearest-neighbour distance of a random subset of n motions.
    """
    weight_range = spec.weight_range if weight_range is None else weight_range
    x = fileio.flatten(theta_init, weights)
    lo = np.r_[spec.array("joint_min"), np.full(x.shape[1] - 3, weight_range[0])]
    hi = np.r_[spec.array("joint_max"), np.full(x.shape[1] - 3, weight_range[1])]
    u = (x - lo) / (hi - lo)
    rng = np.random.default_rng(seed)
    sub = u[rng.choice(len(u), size=min(n, len(u)), replace=False)]
    sq = (sub**2).sum(1)
    d2 = np.maximum(sq[:, None] + sq[None, :] - 2 * sub @ sub.T, 0.0)  # pairwise, without an (n, n, 33) array
    np.fill_diagonal(d2, np.inf)
    std = u.std(axis=0)
    return {"std_mean": float(std.mean()), "std_min": float(std.min()),
            "nn_median": float(np.median(np.sqrt(d2.min(1)))),
            "uniform_std": float(np.sqrt(1 / 12)), "n_subset": int(len(sub))}


def situation_shares(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, names=("l1", "l2"), n=20_000, seed=0):
    """Share of motions whose kinematic objective is zero for each built-in situation
    (estimated on a random subset of at most n motions)."""
    from throwing import objective
    from throwing import situation as situations

    if len(theta_init) > n:
        sel = np.random.default_rng(seed).choice(len(theta_init), n, replace=False)
        theta_init, weights = theta_init[sel], weights[sel]
    out = {}
    for name in names:
        sit = situations.load(name)
        total = np.concatenate([
            sum(objective.kinematic_terms(theta_init[i:i + 4096], weights[i:i + 4096], sit, spec).values())
            for i in range(0, len(theta_init), 4096)]) if len(theta_init) else np.zeros(0)
        out[name] = float((total == 0).mean()) if len(total) else 0.0
    return out


def generate(config: DataConfig, out, workers: int | None = None, spec: TaskSpec = DEFAULT_SPEC,
             progress: bool = True) -> dict:
    """Build the levelled dataset and write it atomically to `out`; returns its metadata."""
    if isinstance(config.size, bool) or not isinstance(config.size, int) or config.size <= 0:
        raise FieldError("size", f"must be a positive integer, got {config.size}")
    if config.n_bins <= 0 or config.size < config.n_bins:
        raise FieldError("size", f"({config.size}) must be at least the number of bins ({config.n_bins})")
    if config.recipe not in RECIPES:
        raise UserError(f"unknown recipe '{config.recipe}' (choose from {', '.join(RECIPES)})")
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise FieldError("workers", f"must be between 1 and {MAX_WORKERS}, got {workers}")
    workers = workers or min(os.cpu_count() or 1, MAX_WORKERS)
    fileio.check_memory(config.size * BYTES_PER_KEPT + workers * BYTES_PER_WORKER,
                        f"a dataset of {config.size:,} motions with {workers} workers")
    out = fileio.check_output(out, extra_suffixes=(".partial.npz", ".lock"))
    partial = out.with_name(out.name + ".partial.npz")
    import threading

    main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt) if main else None
    try:
        with fileio.output_lock(out):
            return _generate(config, out, partial, workers, spec, progress)
    finally:
        if main:
            signal.signal(signal.SIGTERM, old_term)


def _generate(config, out, partial, workers, spec, progress):
    state = _State(config, spec)
    if partial.exists():
        state.load(partial)
    from throwing.progress import bar as progress_bar

    saved = state.done  # a finished state read back needs no second save
    bar = progress_bar(total=config.size, initial=int(state.count.sum()), unit="motion", quiet=not progress,
               desc="dataset", smoothing=0.1, mininterval=0.5)
    t_start, last_save = time.perf_counter() - state.elapsed, time.perf_counter()
    pool = _Workers(workers) if workers > 1 and not state.done else None
    ahead = 2 * workers  # chunks in flight

    def task(c):
        return (config.seed, c, config.weight_range, spec)

    try:
        if pool:
            for c in range(state.next_chunk, state.next_chunk + ahead):
                pool.submit(c, task(c))
        while not state.done:
            if state.candidates >= config.max_candidates and config.level_to_rarest and state.count.min() > 0:
                with _held_signals():
                    state.level_to_rarest()
                break
            if state.candidates >= config.max_candidates:
                raise UserError(f"gave up after {state.candidates} candidates: bins "
                                f"{np.flatnonzero(state.count < state.quota).tolist()} stay short "
                                f"(rarest {int(state.count.min())} of {int(state.quota.max())}; --level-to-rarest "
                                "keeps that many in every bin)")
            c = state.next_chunk
            if pool:
                th, w, x = pool.result(c)
                pool.submit(c + ahead, task(c + ahead))
            else:
                th, w, x = screen_chunk(task(c))
            before = int(state.count.sum())
            state.add(th, w, x)
            state.elapsed = time.perf_counter() - t_start
            bar.update(int(state.count.sum()) - before)
            bar.set_postfix(accept=f"{state.seen.sum() / state.candidates:.2e}",
                            cand_s=f"{state.candidates / max(state.elapsed, 1e-9):.2e}")
            if time.perf_counter() - last_save > SAVE_EVERY and not state.done:
                with _held_signals():
                    state.save(partial)
                last_save = time.perf_counter()
        if not saved:  # every motion is in: keep them before the (slow) final statistics and write
            with _held_signals():
                state.save(partial)
    except BaseException as e:
        if pool:
            pool.close()
            pool = None
        bar.close()
        with _held_signals(reraise=False):  # a second Ctrl-C waits for this save
            state.save(partial)
        if isinstance(e, KeyboardInterrupt):
            raise Interrupted(f"interrupted; progress saved to {partial}, rerun the same command to resume") from None
        raise
    finally:
        if pool:
            pool.close()
        bar.close()
    try:
        meta = _finish(state, out)
    except KeyboardInterrupt:
        raise Interrupted(f"interrupted while writing {out}; every motion is saved in {partial}, rerun the same "
                          "command to finish") from None
    partial.unlink()
    return meta


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _finish(state: _State, out) -> dict:
    config, spec = state.config, state.spec
    th, w, x = state.arrays()
    order = np.random.default_rng([config.seed, 1 << 30]).permutation(len(x))
    th, w, x = th[order], w[order], x[order]
    cand = state.candidates
    meta = {
        "format": DATASET_FORMAT,
        "kind": "throwing-dataset",
        "spec": spec.to_dict(),
        "spec_fingerprint": spec.fingerprint(),
        "config": asdict(config),
        "chunk": CHUNK,
        "recipe": {"name": config.recipe, "weight_range": list(config.weight_range),
                   "theta_init": "uniform in [joint_min, joint_max], at rest",
                   "validity": "landing in target_range, contact at t=0, Table I limits at every sample",
                   "levelling": f"{config.n_bins} equal bins over target_range, equal counts, first come first kept"},
        "size": int(len(x)),
        "candidates": int(cand),
        "valid_rate": float(state.seen.sum() / cand),
        "bins": {"edges": state.edges.tolist(), "count": state.count.tolist(),
                 "acceptance": (state.seen / cand).tolist()},
        "seconds": round(state.elapsed, 2),
        "candidates_per_s": float(cand / max(state.elapsed, 1e-9)),
        "situation_shares": situation_shares(th, w, spec),
        "diversity": diversity(th, w, spec, config.weight_range, seed=config.seed),
    }
    fileio.save_npz(out, meta=meta, theta_init=th, weights=w, landing_x=x)
    return meta


def load_dataset(path, spec: TaskSpec = DEFAULT_SPEC):
    """Read and check a dataset file: returns (theta_init, weights, landing_x, meta)."""
    d = fileio.load_npz(path, "dataset file")
    for key in ("theta_init", "weights", "landing_x", "meta"):
        if key not in d:
            raise UserError(f"dataset file {path} has no '{key}' (not a dataset made by 'throwing data'?)")
    meta = d["meta"]
    if meta.get("kind") != "throwing-dataset" or meta.get("format") != DATASET_FORMAT:
        raise UserError(f"dataset file {path} is not a format-{DATASET_FORMAT} throwing dataset")
    if meta.get("spec_fingerprint") != spec.fingerprint():
        raise UserError(f"dataset file {path} was made for another task spec "
                        f"({meta.get('spec_fingerprint')} != {spec.fingerprint()})")
    where = f"dataset file {path}"
    th, w = fileio.check_motions(d["theta_init"], d["weights"], spec, where=where)
    if len(th) == 0:  # every user of a dataset needs throws: training, lookup, witnesses, distances
        raise UserError(f"{where} holds no throws")
    try:
        x = fileio.array(d, "landing_x", where, (len(th),))
    except UserError as e:
        raise UserError(f"{e} ('landing_x' must be finite with shape ({len(th)},))") from None
    lo, hi = spec.target_range
    if len(x) and not ((x >= lo - 1e-9) & (x <= hi + 1e-9)).all():
        raise UserError(f"{where}: 'landing_x' leaves the target range [{lo}, {hi}] m "
                        f"(from {x.min():.3g} to {x.max():.3g} m): not a dataset of valid throws")
    return th, w, x, meta

