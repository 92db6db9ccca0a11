import contextlib
import io
import logging
import os
import signal
import subprocess
import sys
import tempfile
import traceback
import warnings

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")

from throwing.errors import UserError  # noqa: E402
from throwing.spec import DEFAULT_SPEC  # noqa: E402


# ---------------------------------------------------------------- the command line, two ways
def run_cli(*args, check=None, timeout=300, env=None, cwd=None):
    """Run `throwing ARGS...` in a subprocess (``python -m throwing``); `env`: variables added to this
    process's environment (None: removed from it). Returns CompletedProcess (text).

    Only for what a real process proves: signals, the exit status of the interpreter, start-up
    imports and time, closed pipes, variables read at import, process-wide state, runs in the
    background. Everything else uses :func:`main_cli` (the same code without 1-2 s of imports)."""
    if env is not None:
        env = {k: str(v) for k, v in {**os.environ, **env}.items() if v is not None}
    proc = subprocess.run([sys.executable, "-m", "throwing", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, env=env)
    if check is not None:
        assert proc.returncode == check, proc.stderr + proc.stdout
    return proc


_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)
#: Python's own warnings filters at start-up (a subprocess's; pytest's differ).
_STARTUP_FILTERS = (("default", DeprecationWarning, "__main__"), ("ignore", DeprecationWarning, None),
                    ("ignore", PendingDeprecationWarning, None), ("ignore", ImportWarning, None),
                    ("ignore", ResourceWarning, None))


def _exit_status(code):
    """The exit status of a process ending in ``sys.exit(code)``."""
    if code is None:
        return 0
    return code % 256 if isinstance(code, int) else 1


@contextlib.contextmanager
def _fd_to(fd, f):
    """File descriptor `fd` points at the file `f` meanwhile (what C code such as MuJoCo or OSMesa
    prints is captured too, as a subprocess's pipe would)."""
    saved = os.dup(fd)
    try:
        os.dup2(f.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _text_on_fd(fd, errors):
    """An unbuffered text stream on `fd` (not a terminal, as a pipe is not)."""
    return io.TextIOWrapper(open(fd, "wb", buffering=0, closefd=False), encoding="utf-8", errors=errors,
                            write_through=True)


def _print_warning(message, category, filename, lineno, file=None, line=None):
    """Python's default warnings.showwarning: the warning on (the current) sys.stderr."""
    (sys.stderr if file is None else file).write(warnings.formatwarning(message, category, filename, lineno, line))


def _restore_environ(saved):
    for k in [k for k in os.environ if k not in saved]:
        del os.environ[k]
    for k, v in saved.items():
        if os.environ.get(k) != v:
            os.environ[k] = v


def main_cli(*args, check=None, env=None, cwd=None, timeout=None):
    """Run `throwing ARGS...` in this process, as ``python -m throwing`` does (``sys.exit(app.cli.main(ARGS))``).
    Returns subprocess.CompletedProcess (text) with the exit status a process would have (SystemExit's
    code; an uncaught exception: its traceback on stderr and 1) and what was written to stdout and
    stderr, Python's and C's (file descriptors 1 and 2; neither is a terminal); warnings print to
    stderr under Python's start-up filters and WARNING log records reach stderr, as in a process
    with no logging configured.

    `env`: variables added to os.environ for the call (None: removed); `cwd`: the working directory for the call.
    Afterwards os.environ (whatever the command set: MUJOCO_GL, say), the working directory, the
    warnings filters and torch's thread count are as before. A command that leaves a signal handler
    or a root logging handler behind fails the test (it would leak into anything run after it in
    the same process). `timeout` is accepted, as run_cli takes it, and not enforced."""
    from app import cli

    argv = [str(a) for a in args]
    saved_env, saved_cwd = dict(os.environ), os.getcwd()
    saved_signals = {s: signal.getsignal(s) for s in _SIGNALS}
    root = logging.getLogger()
    saved_handlers = list(root.handlers)
    torch = sys.modules.get("torch")
    saved_threads = torch.get_num_threads() if torch is not None else None
    code = None
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as out_f, tempfile.TemporaryFile() as err_f:
        out, err = _text_on_fd(1, "strict"), _text_on_fd(2, "backslashreplace")
        last_resort = logging.StreamHandler(err)  # under pytest the root logger holds pytest's handlers
        last_resort.setLevel(logging.WARNING)
        try:
            for k, v in (env or {}).items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = str(v)
            if cwd is not None:
                os.chdir(cwd)
            with _fd_to(1, out_f), _fd_to(2, err_f), contextlib.redirect_stdout(out), \
                    contextlib.redirect_stderr(err), warnings.catch_warnings():
                warnings.resetwarnings()
                for action, category, module in reversed(_STARTUP_FILTERS):
                    warnings.filterwarnings(action, category=category, module=module or "")
                warnings.showwarning = _print_warning
                root.addHandler(last_resort)
                try:
                    code = cli.main(argv)
                except SystemExit as e:
                    code = e.code
                except Exception:  # what the interpreter does with an uncaught exception
                    traceback.print_exc(file=err)
                    code = 1
                finally:
                    root.removeHandler(last_resort)
                if code is not None and not isinstance(code, int):  # sys.exit("message")
                    print(code, file=err)
                out.flush()
                err.flush()
        finally:
            os.chdir(saved_cwd)
            _restore_environ(saved_env)
            if saved_threads is not None:
                torch.set_num_threads(saved_threads)
            left_signals = {s.name: signal.getsignal(s) for s in _SIGNALS if signal.getsignal(s) != saved_signals[s]}
            for s in _SIGNALS:
                signal.signal(s, saved_signals[s])
            left_handlers = [h for h in root.handlers if h not in saved_handlers]
            for h in left_handlers:
                root.removeHandler(h)
        out_f.seek(0)
        err_f.seek(0)
        proc = subprocess.CompletedProcess(["throwing", *argv], _exit_status(code), out_f.read().decode("utf-8"),
                                           err_f.read().decode("utf-8", "backslashreplace"))
    assert not left_signals, f"`throwing {' '.join(argv)}` left signal handlers changed: {left_signals}"
    assert not left_handlers, f"`throwing {' '.join(argv)}` left root logging handlers: {left_handlers}"
    if check is not None:
        assert proc.returncode == check, proc.stderr + proc.stdout
    return proc


# ---------------------------------------------------------------- refusals: one helper per surface
def bad_cli(args, leftover=None, *, env=None, spawn=False):
    """Run `throwing ARGS...` (in this process; with `spawn`, in a subprocess) and check the bad-input
    contract: exit status 2, one line on stderr that says "error" (no traceback, no second line of
    any kind), and (with `leftover`) no output file left behind. Returns the error line; a test
    checks its words with `assert "WORDS" in bad_cli([...])`."""
    r = run_cli(*args, env=env, timeout=180) if spawn else main_cli(*args, env=env)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.strip().count("\n") == 0 and "error" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    if leftover is not None:
        assert not os.path.exists(leftover)
    return r.stderr


def refused(call, *words):
    """Call `call()` and check the Python API's bad-input contract: a UserError whose message is one
    line holding each of `words`. Returns the message."""
    with pytest.raises(UserError) as e:
        call()
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg
    return msg


@pytest.fixture
def no_warnings():
    """The test runs with every warning (numpy's included) as an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.fixture
def cli():
    """The command line in this process (:func:`main_cli`)."""
    return main_cli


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


# ---------------------------------------------------------------- small files the tests build
def save_motions(path, n=6, seed=0, **extra):
    """`n` random motions (:func:`random_motions`, and the arrays `extra`) saved to `path`; returns `path`."""
    th, w = random_motions(n, seed)
    np.savez(path, theta_init=th, weights=w, **extra)
    return path


def data_config(**kw):
    """A small dataset's DataConfig: 48 throws in 2 bins, seed 3, with `kw` changed."""
    from training import dataset

    return dataset.DataConfig(**{"size": 48, "n_bins": 2, "seed": 3, **kw})


def dataset_file(path, size=24, **change):
    """A dataset of `size` throws (:func:`data_config`) written to `path`, with the arrays of `change`
    replaced; returns `path`."""
    from training import dataset

    dataset.generate(data_config(size=size), path, workers=1, progress=False)
    d = dict(np.load(path))
    d.update(change)
    np.savez(path, **d)
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A 400-throw dataset (seed 5), made once per test file that asks for it (shared within the file)."""
    from training.dataset import DataConfig, generate

    path = tmp_path_factory.mktemp("data") / "d.npz"
    generate(DataConfig(size=400, seed=5), path, workers=1, progress=False)
    return path


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """A 300-throw dataset made by `throwing data` (shared: copy it before changing it)."""
    path = tmp_path_factory.mktemp("tiny") / "d.npz"
    subprocess.run([sys.executable, "-m", "throwing", "data", "--size", "300", "--quiet", "--out", str(path)],
                   check=True, capture_output=True)
    return path


def tiny_suite(out, data):
    """`throwing suite` of one cell, one method, one seed and 64 evaluations into `out`, in a subprocess."""
    return subprocess.run([sys.executable, "-m", "throwing", "suite", "--cells", "l1@1.00", "--methods",
                           "action-centre", "--seeds", "1", "--budget", "64", "--out-dir", str(out), "--data",
                           str(data), "--no-verify", "--quiet", "--json", "--workers", "1"],
                          capture_output=True, text=True, timeout=300)


#: The columns of a cWGAN-GP run's losses.csv.
LOSS_FIELDS = ("step", "epoch", "loss_d", "loss_g", "wasserstein", "seconds")


def tensorboard_available():
    """Whether the optional package tensorboard is installed (for a `skipif`)."""
    from training import runs

    return runs.tensorboard_available()


def fake_run(folder, tb=True, steps=(10, 20, 30)):
    """A run folder `losses` reads: a generator.pt (only its presence is checked), losses.csv and,
    with `tb`, TensorBoard event files written by the run's own logger."""
    from training import runs

    folder.mkdir()
    (folder / "generator.pt").write_bytes(b"")
    rows = [(s, s / 10, 0.5, -0.2, 0.1, float(s)) for s in steps]
    runs.write_csv(folder / "losses.csv", rows, LOSS_FIELDS)
    if tb:
        log = runs.TrainLog(folder, LOSS_FIELDS)
        for r in rows:
            log.row(r)
        log.close()
    return folder


#: A finite but extreme motion schemathesis found: the analytic backend releases it with an infinite
#: velocity, so its flight had no end to draw (500: "arange: cannot compute length").
EXTREME_MOTION = '{"theta_init": [1.0161745191110142e+177, -7.104338486649588e-190, 7.08651590772935e+257], "weights": [[-1.7976931348623155e+308, 9453034743773424.0, 3.8564093928039163e-236, 29874416.44834627, -4.045001971424554e+92, 4234004066563313.0, -1.2056252931494616e+16, 8.112405095288694e+282, 2.8303944723834575e+97, 2.7364985796981115e+298], [5.8240307733544616e+16, -2.066138592610883e+16, 4.2025921513784744e+16, -2.00001, 2.9386978881326576e+16, -8525649563133973.0, 4.606227104181468e+16, 3.213617361932511e+16, 4.454386078894523e+16, 6.992740216973774e+16], [-6.925030053058128e+16, 7.274244860603712e-41, 2.6899169304238544e+16, -10000000.0, -9007199254740992.0, -2.4513353084850446e+123, -1.9461641108259584e+16, -5.444727404949974e-33, -1.7976931348623157e+308, -1.5168459913001478e+97]]}'
