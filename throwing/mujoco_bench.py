"""Benchmark of the MuJoCo backend: throws/s of :func:`throwing.mujoco_backend.simulate` (batched
through ``mujoco.rollout``) beside its baseline, one motion at a time with ``mj_step`` in a Python
loop (:func:`python_loop`)."""

from __future__ import annotations

import os
import time

from . import mujoco_backend
from .samplers import sample_valid
from .spec import DEFAULT_SPEC, TaskSpec

__all__ = ["bench", "python_loop"]

#: Motions simulated before timing: the model compile and the rollout's thread pool are not timed.
WARMUP = 8


def python_loop(M, theta_init, weights, spec: TaskSpec = DEFAULT_SPEC):
    """Baseline: one motion at a time, mj_step in a Python loop over the full horizon (T + POST_T)
    of the scene `M` (:func:`throwing.mujoco_backend.get_model`)."""
    import mujoco

    m = M.model
    d = mujoco.MjData(m)
    h = m.opt.timestep
    n_max = int(round((spec.duration + mujoco_backend.POST_T) / h))
    for i in range(len(theta_init)):
        st = mujoco_backend.initial_states(M, theta_init[i:i + 1])[0]
        mujoco.mj_setState(m, d, st, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        qref = mujoco_backend.reference(theta_init[i:i + 1], weights[i:i + 1], spec, 0, n_max, h)
        ctrl = mujoco_backend.controls(qref, h)[0]
        for k in range(n_max):
            d.ctrl[:] = ctrl[k]
            mujoco.mj_step(m, d)


def bench(n: int = 2000, n_loop: int = 20, seed: int = 0, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Throws/s of :func:`throwing.mujoco_backend.simulate` (batched rollout) beside a per-step
    Python loop (:func:`python_loop`).

    Motions: `n` valid dataset-like motions (:func:`throwing.samplers.sample_valid`). Returns dict:
    n, throws_per_s, seconds, n_loop, loop_throws_per_s, loop_seconds, speedup, threads, timestep,
    released.
    """
    th, w = sample_valid(n, seed, spec)
    M = mujoco_backend.get_model(spec)
    mujoco_backend.simulate(th[:WARMUP], w[:WARMUP], spec)
    t0 = time.perf_counter()
    res = mujoco_backend.simulate(th, w, spec)
    dt = time.perf_counter() - t0
    t0 = time.perf_counter()
    python_loop(M, th[:n_loop], w[:n_loop], spec)
    dt_loop = time.perf_counter() - t0
    return {
        "n": int(n),
        "throws_per_s": n / dt,
        "seconds": dt,
        "n_loop": int(n_loop),
        "loop_throws_per_s": n_loop / dt_loop,
        "loop_seconds": dt_loop,
        "speedup": (n / dt) / (n_loop / dt_loop),
        "threads": os.cpu_count() or 1,
        "timestep": M.model.opt.timestep,
        "released": int(res["released"].sum()),
    }
