"""`throwing bench`: throughput of each stage beside a baseline measured in the same run.

Every row reports a rate and the rate of its baseline (a naive per-motion Python loop,
a per-step MuJoCo loop, ...) measured now, on this machine, so the ratio is meaningful
even on a noisy shared machine. Goals are checked here, never in timed tests.
"""

from __future__ import annotations

import os
import time

import numpy as np

from throwing import analytic, kinematics
from throwing.spec import DEFAULT_SPEC, TaskSpec


def naive_simulate(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC):
    """Baseline: the same equations, one motion at a time (numpy over the time axis only)."""
    out = np.full(len(theta_init), np.nan)
    for i in range(len(theta_init)):
        q, qd, qdd = kinematics.joint_trajectory(theta_init[i:i + 1], weights[i:i + 1], spec)
        m = kinematics.contact_margin(q, qd, qdd, spec)[0]
        neg = np.flatnonzero(m < 0)
        if len(neg):
            k = neg[0]
            p, v, _ = kinematics.tip_state(q[..., k], qd[..., k], qdd[..., k], spec)
            out[i] = analytic.landing(p, v, spec.gravity)[0][0]
    return out


def _rate(fn, n, min_seconds=0.5):
    """Items per second of fn() processing n items, repeated for at least min_seconds."""
    fn()  # warm up
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        el = time.perf_counter() - t0
        if el >= min_seconds:
            return n * reps / el


def _candidates(n, weight_range, seed=0, spec=DEFAULT_SPEC):
    return analytic.sample_candidates(np.random.default_rng(seed), n, weight_range, spec)


def bench_analytic(n=100_000, n_naive=300):
    th, w = _candidates(n, DEFAULT_SPEC.weight_range)
    fast = _rate(lambda: analytic.simulate(th, w), n)
    naive = _rate(lambda: naive_simulate(th[:n_naive], w[:n_naive]), n_naive)
    return {"name": "analytic simulate", "unit": "motions/s", "rate": fast, "baseline": naive,
            "baseline_name": "per-motion Python loop", "goal": 200_000, "n": n}


#: The clutter row's 4-box situation: a fence, a table, a shelf and a box in the arm's workspace.
CLUTTER_BOXES = ({"x": [0.85, 0.90], "z": [0.0, 0.75]}, {"x": [0.55, 0.95], "z": [0.0, 0.35]},
                 {"x": [0.55, 0.95], "z": [1.45, 2.0]}, {"x": [0.30, 0.45], "z": [0.20, 0.40]})


def bench_clutter(quick=False):
    """The search's evaluation (analytic simulate + the objective) of valid throws for a situation with
    4 boxes beside the same for the paper's l1 (flat keys only): the flight check must not dominate
    (goal: at least half the plain rate)."""
    from throwing import objective, situation

    n = 5_000 if quick else 20_000
    th, w = _candidates(n * 70, DEFAULT_SPEC.weight_range, seed=1)
    v = analytic.simulate(th, w)["valid"]
    th, w = th[v][:n], w[v][:n]
    plain = situation.load("l1")
    boxes = situation.from_dict({**{k: v for k, v in plain.to_toml_dict().items() if k != "name"},
                                 "name": "four_boxes", "box": list(CLUTTER_BOXES)})

    def evaluate(sit):
        sim = analytic.simulate(th, w)
        objective.evaluate(th, w, sit, landing_x=sim["landing_x"], target=1.0, sim=sim)

    return {"name": "evaluate, 4 boxes vs l1", "unit": "motions/s", "rate": _rate(lambda: evaluate(boxes), len(th)),
            "baseline": _rate(lambda: evaluate(plain), len(th)), "baseline_name": "the same for l1 (no solids)",
            "goal_ratio": 0.5, "n": len(th)}


def bench_screen(n_chunks=None, workers=None):
    """Dataset screening with the generator's own worker pool, and valid motions/s per recipe."""
    import multiprocessing as mp

    from training import dataset

    workers = workers or os.cpu_count() or 1
    n_chunks = n_chunks or 4 * workers
    rows = []
    th, w = _candidates(2000, DEFAULT_SPEC.weight_range)
    naive = _rate(lambda: naive_simulate(th[:300], w[:300]), 300)
    with mp.get_context("spawn").Pool(workers, initializer=dataset._worker_init) as pool:
        for recipe, wr in dataset.RECIPES.items():
            jobs = [(0, c, wr, DEFAULT_SPEC) for c in range(n_chunks)]
            pool.map(dataset.screen_chunk, jobs[:workers])  # warm up the workers
            t0 = time.perf_counter()
            valid = sum(len(x) for _, _, x in pool.map(dataset.screen_chunk, jobs))
            el = time.perf_counter() - t0
            cand = n_chunks * dataset.CHUNK / el
            if recipe == "uniform":
                rows.append({"name": "dataset screening", "unit": "candidates/s", "rate": cand,
                             "baseline": naive, "baseline_name": "per-motion Python loop",
                             "goal": 1_000_000, "n": n_chunks * dataset.CHUNK})
            rows.append({"name": f"valid motions ({recipe} recipe)", "unit": "motions/s",
                         "rate": valid / el, "baseline": naive * valid / (n_chunks * dataset.CHUNK),
                         "baseline_name": "per-motion Python loop", "goal": None,
                         "valid_rate": valid / (n_chunks * dataset.CHUNK)})
    return rows


def bench_mujoco(quick=False):
    """MuJoCo throws/s through mujoco.rollout beside a per-step Python loop."""
    from throwing import mujoco_bench

    r = mujoco_bench.bench(n=200 if quick else 2000, n_loop=5 if quick else 20)
    return {"name": "MuJoCo simulate", "unit": "throws/s", "rate": r["throws_per_s"],
            "baseline": r["loop_throws_per_s"], "baseline_name": "per-step Python loop",
            "goal": 500, "n": r["n"], "threads": r["threads"]}


def bench_vector_env(quick=False, n_envs=None):
    """Throw-v0 steps/s (one throw per sub-environment per step) of the batched vector env
    (``vector_entry_point``) beside gymnasium's SyncVectorEnv over the same N single envs."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    from throwing import envs  # noqa: F401 - registers the environments

    n = n_envs or (64 if quick else 1024)
    rates = {}
    for mode in ("vector_entry_point", "sync"):
        kw = {"vector_kwargs": {"autoreset_mode": AutoresetMode.SAME_STEP}} if mode == "sync" else {}
        env = gym.make_vec("throwing/Throw-v0", num_envs=n, vectorization_mode=mode, **kw)
        env.reset(seed=0)
        env.action_space.seed(0)
        actions = env.action_space.sample()
        rates[mode] = _rate(lambda: env.step(actions), n, min_seconds=0.3 if quick else 1.0)
        env.close()
    return {"name": f"Throw-v0 vector env (N={n})", "unit": "env steps/s", "rate": rates["vector_entry_point"],
            "baseline": rates["sync"], "baseline_name": f"SyncVectorEnv, N={n}", "goal": None, "n": n}
def bench_servo(quick=False):
    """The servo robot's throws/s (computed torque, mj_inverse feed-forward) beside the ideal
    robot's on the same motions, in the same run."""
    import time

    from throwing import mujoco_backend, samplers

    n = 100 if quick else 1000
    th, w = samplers.sample_valid(n, 0)
    rates = {}
    for robot in ("ideal", "servo"):
        mujoco_backend.simulate(th[:4], w[:4], robot=robot)  # warm-up: model compile, threads
        t0 = time.perf_counter()
        mujoco_backend.simulate(th, w, robot=robot)
        rates[robot] = n / (time.perf_counter() - t0)
    return {"name": "MuJoCo simulate, servo robot", "unit": "throws/s", "rate": rates["servo"],
            "baseline": rates["ideal"], "baseline_name": "ideal robot (same motions)", "goal": None, "n": n}


def _wall(args, reps=3) -> float:
    """Median wall time [s] of a fresh process `args` (stdout and stderr discarded)."""
    import subprocess
    import sys

    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       env=dict(os.environ, THROWING_THREADS="1"), check=False)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


#: Cold commands and their wall-time goals [s] on a quiet 2-core machine (issue 21; the search's 1.0 s: issue 28).
COLD = (("throwing --help", ["--help"], 0.3), ("throwing config", ["config"], 0.3),
        ("throwing search l1 1.0", ["search", "--situation", "l1", "--target", "1.0", "--quiet"], 1.0))


def bench_cold(quick=False):
    """Cold start of a command: runs/s of a fresh `python -m throwing ...` beside `python -c pass`
    measured in the same run; goal: the issue's wall time (as runs/s)."""
    reps = 1 if quick else 3
    base = _wall(["-c", "pass"], reps)
    torch_s = _wall(["-c", "import torch"], reps)  # the floor of any command that runs a generator
    rows = [{"name": "cold python -c 'import torch'", "unit": "runs/s", "rate": 1 / torch_s, "baseline": 1 / base,
             "baseline_name": "python -c pass", "goal": None, "seconds": torch_s, "baseline_seconds": base}]
    for name, args, goal_s in COLD:
        s = _wall(["-m", "throwing", *args], reps)
        rows.append({"name": f"cold {name}", "unit": "runs/s", "rate": 1 / s, "baseline": 1 / base,
                     "baseline_name": "python -c pass", "goal": 1 / goal_s, "seconds": s, "goal_seconds": goal_s,
                     "baseline_seconds": base})
    return rows


def bench_service(quick=False):
    """Warm /plan throughput of the planning service (8 clients, situation l1 at 1.0 m) beside the
    cold command line doing the same plan (one process per plan)."""
    import fastapi  # noqa: F401 -- ImportError: the row is skipped (the optional [serve] extra)

    from .load import run

    res = run(clients=2 if quick else 8, plans=5 if quick else 50, max_seconds=120, mixed=False, hostile_phases=False)
    w = res["warm_l1"]
    cold = _wall(["-m", "throwing", "search", "--situation", "l1", "--target", "1.0", "--quiet", "--no-verify"],
                 1 if quick else 3)
    return {"name": "service warm /plan (l1, 1.0 m)", "unit": "plans/s", "rate": w["throughput_per_s"],
            "baseline": 1 / cold, "baseline_name": "cold 'throwing search' per plan", "goal": None,
            "p50_ms": w["p50_ms"], "p99_ms": w["p99_ms"], "errors": w["errors"], "clients": w["clients"]}


#: Extra benchmark rows from later stages: name -> "module:function" returning a row or rows.
EXTRA = {
    "mujoco": "app.bench:bench_mujoco",
    "envs": "app.bench:bench_vector_env",
    "servo": "app.bench:bench_servo",
    "search": "search.bench:bench_search",
    "planner": "search.bench:bench_planner",
    "cold": "app.bench:bench_cold",
    "service": "app.bench:bench_service",
}


#: The row groups `throwing bench --only` names: the first three, then :data:`EXTRA`'s.
GROUPS = ("analytic", "clutter", "screen", *EXTRA)


def run(quick=False, only=None):
    """Every row group's rows (`only`: the names of :data:`GROUPS` to run; None: all)."""
    only = set(GROUPS if only is None else only)
    rows = []
    if "analytic" in only:
        rows.append(bench_analytic(n=20_000 if quick else 100_000, n_naive=100 if quick else 300))
    if "clutter" in only:
        rows.append(bench_clutter(quick))
    if "screen" in only:
        rows += bench_screen(n_chunks=2 if quick else None)
    for name, target in EXTRA.items():
        if name not in only:
            continue
        mod, fn = target.split(":")
        import importlib

        try:
            res = getattr(importlib.import_module(mod), fn)(quick=quick)
        except ImportError as e:  # a stage that is not installed
            res = {"name": name, "error": str(e)}
        rows += res if isinstance(res, list) else [res]
    for r in rows:
        if r.get("baseline"):
            r["ratio"] = r["rate"] / r["baseline"]
        if r.get("goal"):
            r["meets_goal"] = bool(r["rate"] >= r["goal"])
        if r.get("goal_ratio"):
            r["meets_goal"] = bool(r["ratio"] >= r["goal_ratio"])
    return {"machine": {"cpus": os.cpu_count()}, "quick": quick, "rows": rows}


def _num(x) -> str:
    return f"{x:,.1f}" if abs(x) >= 10 else f"{x:.3g}"


def format_table(result) -> str:
    lines = [f"{'benchmark':<34} {'rate':>14} {'baseline':>12} {'ratio':>8} {'goal':>10}  unit / baseline"]
    for r in result["rows"]:
        if "error" in r:
            lines.append(f"{r['name']:<34} skipped: {r['error']}")
            continue
        goal = f"{r['goal']:,.0f}" if r.get("goal") else (f"{r['goal_ratio']:g}x" if r.get("goal_ratio") else "-")
        if r.get("goal_seconds"):  # a cold command: its goal is a wall time, its rate 1 / seconds
            goal = f"<= {r['goal_seconds']:g} s"
        mark = "" if "meets_goal" not in r else (" ok" if r["meets_goal"] else " MISSED")
        lines.append(f"{r['name']:<34} {_num(r['rate']):>14} {_num(r['baseline']):>12} "
                     f"{r.get('ratio', float('nan')):>7.1f}x {goal:>10}{mark}  {r['unit']} / {r['baseline_name']}")
    return "\n".join(lines)
