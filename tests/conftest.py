import os
import subprocess
import sys

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")

from throwing.spec import DEFAULT_SPEC  # noqa: E402


def run_cli(*args, check=None, timeout=300, env=None, cwd=None):
    """Run `throwing ARGS...` in a subprocess (the one helper every test file uses); `env`: variables
    added to this process's environment. Returns CompletedProcess (text)."""
    proc = subprocess.run([sys.executable, "-m", "throwing", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, env=None if env is None else {**os.environ, **env})
    if check is not None:
        assert proc.returncode == check, proc.stderr + proc.stdout
    return proc


def bad_cli(args, leftover=None):
    """Run `throwing ARGS...` and check the bad-input contract: exit status 2, a one-line error, and
    (with `leftover`) no output file left behind. Returns the error line."""
    r = run_cli(*args, timeout=180)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.strip().count("\n") == 0 and "error" in r.stderr, r.stderr
    if leftover is not None:
        assert not os.path.exists(leftover)
    return r.stderr


@pytest.fixture
def cli():
    return run_cli


def random_motions(n, seed=0, weight_range=None, spec=DEFAULT_SPEC):
    rng = np.random.default_rng(seed)
    wr = spec.weight_range if weight_range is None else weight_range
    th = rng.uniform(spec.array("joint_min"), spec.array("joint_max"), (n, 3))
    w = rng.uniform(wr[0], wr[1], (n, 3, spec.n_primitives))
    return th, w


@pytest.fixture(scope="session")
def valid_motions():
    """A few hundred valid throws (analytic backend), from uniform candidates."""
    from throwing import analytic

    th, w = random_motions(60_000, seed=123)
    r = analytic.simulate(th, w)
    return th[r["valid"]], w[r["valid"]]
