"""Levelled training dataset, by the paper's self-supervised recipe.

Random initial poses (uniform in the joint limits, at rest) and random weights (uniform in
the recipe's range) are simulated with the analytic backend; the valid ones are kept and
levelled: the target range is cut into equal bins and every bin gets the same count.

Determinism: candidate chunk c is drawn from ``default_rng([seed, c])`` and chunks are
consumed in order, so the file depends on the seed only (not on the worker count).
Resume: progress is saved atomically to ``OUT.partial.npz`` every few seconds and on
interruption; running the same command again continues from there. The final file
appears atomically (written to a temporary name, then renamed).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import time
from dataclasses import asdict, dataclass

import numpy as np

from throwing import analytic, fileio, primitives
from throwing.analytic import sample_candidates
from throwing.errors import Interrupted, UserError, seed_arg
from throwing.spec import DEFAULT_SPEC, PAPER_WEIGHT_RANGE, TaskSpec

#: Weight ranges by recipe name; "uniform" is the project's default (see docs/reproduction.md).
RECIPES = {"uniform": DEFAULT_SPEC.weight_range, "paper": PAPER_WEIGHT_RANGE}
DEFAULT_SIZE = 60_000
PAPER_SIZE = 282_500
#: Candidates per chunk (one unit of work and of determinism).
CHUNK = 1 << 17
#: Seconds between progress saves.
SAVE_EVERY = 30.0
DATASET_FORMAT = 1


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
        return json.dumps({"config": asdict(self.config), "spec": self.spec.fingerprint(), "chunk": CHUNK},
                          sort_keys=True)

    def bins(self, x):
        return np.clip(np.searchsorted(self.edges, x, side="right") - 1, 0, self.config.n_bins - 1)

    def add(self, th, w, x):
        # Counters and arrays must change together: hold Ctrl-C / SIGTERM until both have.
        blocked = {signal.SIGINT, signal.SIGTERM}
        old = signal.pthread_sigmask(signal.SIG_BLOCK, blocked)
        try:
            self._add(th, w, x)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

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
        if d["meta"].get("key") != self.key():
            raise UserError(f"{path} belongs to a run with other arguments; delete it or rerun those")
        self.next_chunk = d["meta"]["next_chunk"]
        self.candidates = d["meta"]["candidates"]
        self.elapsed = d["meta"]["elapsed"]
        self.seen, self.count = d["seen"], d["count"]
        self.th, self.w, self.x = [d["theta_init"]], [d["weights"]], [d["landing_x"]]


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
    from search import objective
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
    if config.size <= 0:
        raise UserError(f"--size must be positive, got {config.size}")
    if config.n_bins <= 0 or config.size < config.n_bins:
        raise UserError(f"--size ({config.size}) must be at least the number of bins ({config.n_bins})")
    if config.recipe not in RECIPES:
        raise UserError(f"unknown recipe '{config.recipe}' (choose from {', '.join(RECIPES)})")
    out = fileio.check_writable(out)
    workers = max(1, workers or os.cpu_count() or 1)
    partial = out.with_name(out.name + ".partial.npz")
    state = _State(config, spec)
    if partial.exists():
        state.load(partial)
    from throwing.progress import bar as progress_bar

    bar = progress_bar(total=config.size, initial=int(state.count.sum()), unit="motion", quiet=not progress,
               desc="dataset", smoothing=0.1, mininterval=0.5)
    t_start, last_save = time.perf_counter() - state.elapsed, time.perf_counter()
    pool = mp.get_context("spawn").Pool(workers, initializer=_worker_init) if workers > 1 else None
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        while not state.done:
            if state.candidates >= config.max_candidates:
                raise UserError(f"gave up after {state.candidates} candidates: bins "
                                f"{np.flatnonzero(state.count < state.quota).tolist()} stay short")
            batch = [(config.seed, c, config.weight_range, spec)
                     for c in range(state.next_chunk, state.next_chunk + 2 * workers)]
            results = pool.imap(screen_chunk, batch) if pool else map(screen_chunk, batch)
            for th, w, x in results:
                before = int(state.count.sum())
                state.add(th, w, x)
                state.elapsed = time.perf_counter() - t_start
                bar.update(int(state.count.sum()) - before)
                bar.set_postfix(accept=f"{state.seen.sum() / state.candidates:.2e}",
                                cand_s=f"{state.candidates / max(state.elapsed, 1e-9):.2e}")
                if state.done:
                    break
            if time.perf_counter() - last_save > SAVE_EVERY and not state.done:
                state.save(partial)
                last_save = time.perf_counter()
    except KeyboardInterrupt:
        state.save(partial)
        bar.close()
        raise Interrupted(f"interrupted; progress saved to {partial}, rerun the same command to resume") from None
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if pool:
            pool.terminate()
        bar.close()
    meta = _finish(state, out)
    if partial.exists():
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
    th, w = fileio.check_motions(d["theta_init"], d["weights"], spec, where=f"dataset file {path}")
    x = np.asarray(d["landing_x"], dtype=np.float64)
    if x.shape != (len(th),) or not np.isfinite(x).all():
        raise UserError(f"dataset file {path}: 'landing_x' must be finite with shape ({len(th)},)")
    return th, w, x, meta


def cmd_data(args):
    config = DataConfig(size=args.size, seed=args.seed, recipe=args.recipe, n_bins=args.bins)
    meta = generate(config, args.out, workers=args.workers, progress=not args.quiet)
    summary = {k: meta[k] for k in ("size", "candidates", "valid_rate", "seconds", "candidates_per_s",
                                    "situation_shares", "diversity")}
    summary["out"] = str(args.out)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{meta['size']} motions from {meta['candidates']:,} candidates "
              f"(valid rate {meta['valid_rate']:.2e}, {meta['candidates_per_s']:,.0f} candidates/s, "
              f"{meta['seconds']:.1f} s); l1/l2 shares {meta['situation_shares']} -> {args.out}")


def register(sub):
    p = sub.add_parser("data", help="generate a levelled training dataset",
                       description="Generate valid throws by the paper's self-supervised recipe and level "
                                   "them over the target range. Resumes after an interruption.")
    p.add_argument("--size", type=int, default=DEFAULT_SIZE, help=f"number of motions (default {DEFAULT_SIZE}; "
                   f"paper {PAPER_SIZE})")
    p.add_argument("--out", required=True, help="output DATA.npz")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed (default 0)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--recipe", default="uniform", choices=sorted(RECIPES),
                   help="weight range: uniform = spec.weight_range (default), paper = [-2, 2)")
    p.add_argument("--bins", type=int, default=24, help="levelling bins (default 24)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_data)
