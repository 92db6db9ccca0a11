"""Property tests (Hypothesis, issue 11): malformed input to the npz loader, the TOML situation loader
and the argument types raises a UserError naming the problem, never another exception."""

import argparse
import dataclasses
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from app.commands import add_arguments
from throwing import errors, fileio, situation
from throwing.contract import Request, param, refine_steps_param, seed_param, temperature_param
from throwing.errors import SEED_MAX, UserError

# Fixed examples by default (a CI run is repeatable); THROWING_HYPOTHESIS_EXAMPLES=N explores N random ones.
_EXPLORE = int(os.environ.get("THROWING_HYPOTHESIS_EXAMPLES", "0"))
SETTINGS = settings(max_examples=_EXPLORE or 60, derandomize=not _EXPLORE, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
FIELDS = [f for f in situation.Situation.__dataclass_fields__]

json_scalars = (st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.floats(allow_nan=True, allow_infinity=True)
                | st.text(max_size=8))
json_values = st.recursive(json_scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=5), c, max_size=3),
                           max_leaves=8)


def _tmpdir():
    return Path(tempfile.mkdtemp(prefix="throwing-prop-"))


# ------------------------------------------------------------------ argument types
def _cli_type(p):
    """The argparse type the command line builds for declaration `p` (app.commands.add_arguments)."""
    parser = argparse.ArgumentParser()
    add_arguments(parser, dataclasses.make_dataclass("One", [("v", object, p)], bases=(Request,), frozen=True))
    return parser._option_string_actions["--v"].type


@SETTINGS
@given(st.text(max_size=30) | st.sampled_from(["nan", "inf", "-inf", "1e400", "-0", "1e-300", "4294967", "4294968",
                                                "18446744073709551616", "-1", "0x10", " 7 ", "1_000"]))
def test_argument_types(text):
    for decl, lo, hi, lo_open in [(param(0.0, "x", "float"), -math.inf, math.inf, False),
                                  (param(1.0, "x", "float", lo=0, lo_open=True), 0, math.inf, True),
                                  (param(0.5, "x", "float", lo=0, hi=1), 0, 1, False),
                                  (temperature_param(), 0, errors.MAX_TEMPERATURE, True)]:
        try:
            v = _cli_type(decl)(text)
        except argparse.ArgumentTypeError as e:
            assert str(e)
        else:
            assert math.isfinite(v) and lo <= v <= hi and not (lo_open and v <= lo)
    for decl, lo, hi in [(seed_param(), 0, SEED_MAX), (param(0, "x", "int", lo=0, hi=errors.COUNT_MAX), 0, errors.COUNT_MAX),
                         (param(1, "x", "int", lo=1, hi=errors.COUNT_MAX), 1, errors.COUNT_MAX),
                         (refine_steps_param(), 0, errors.MAX_REFINE_STEPS)]:
        try:
            v = _cli_type(decl)(text)
        except argparse.ArgumentTypeError as e:
            assert str(e)
        else:
            assert isinstance(v, int) and lo <= v <= hi


def test_seed_bound_is_what_pycma_takes():
    import cma

    for seed in (0, SEED_MAX):  # the search hands pycma seed * 1000 + restart + 1
        cma.CMAEvolutionStrategy([0.0, 0.0], 0.5, {"seed": seed * 1000 + errors.MAX_RESTARTS + 1, "verbose": -9})
    with pytest.raises(ValueError):
        cma.CMAEvolutionStrategy([0.0, 0.0], 0.5, {"seed": (SEED_MAX + 1) * 1000 + 1, "verbose": -9})


# ------------------------------------------------------------------ situations
def _check_situation(load, arg):
    """load(arg) either raises a UserError with a message or returns a sound Situation."""
    try:
        s = load(arg)
    except UserError as e:
        assert str(e)
        return
    assert isinstance(s, situation.Situation)
    assert s.joint_angle_weight >= 0 and situation.impossibility(s) is None
    for k in ("floor_min_height", "behind_x_min", "front_x_max", "landing_tolerance"):
        v = getattr(s, k)
        assert v is None or math.isfinite(v)


numbers = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**400, 10**400)
situation_values = numbers | st.lists(numbers, min_size=0, max_size=4) | json_values


@SETTINGS
@given(st.dictionaries(st.sampled_from(FIELDS), situation_values, max_size=4)
       | st.dictionaries(st.sampled_from(FIELDS) | st.text(max_size=6), json_values, max_size=6))
def test_situation_from_dict(d):
    _check_situation(situation.from_dict, d)


toml_values = (st.integers(-10**18, 10**18).map(str) | st.floats(allow_nan=True, allow_infinity=True).map(
    lambda f: "nan" if f != f else ("inf" if f == math.inf else "-inf" if f == -math.inf else repr(f)))
    | st.text(max_size=6).map(json.dumps) | st.sampled_from(["true", "[1, 2, 3]", "[0.5, 0.5, 0.5]", "[]", "{a = 1}",
                                                             "[1e-300, 1e-300, 1e-300]", "1979-05-27", '"x"',
                                                             "[" * 3000 + "]" * 3000]))


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(FIELDS) | st.text(max_size=6), toml_values), max_size=6) | st.binary(max_size=60))
def test_situation_toml_files(content):
    path = _tmpdir() / "s.toml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text("".join(f"{json.dumps(k)} = {v}\n" for k, v in content))
    _check_situation(situation.load, path)


# ------------------------------------------------------------------ npz files
dtypes = (hnp.floating_dtypes() | hnp.integer_dtypes() | hnp.boolean_dtypes() | hnp.complex_number_dtypes()
          | hnp.unicode_string_dtypes(max_len=3) | hnp.datetime64_dtypes())
arrays = hnp.arrays(dtypes, hnp.array_shapes(min_dims=0, max_dims=3, max_side=4))
KEYS = ["theta_init", "weights", "landing_x", "target", "meta", "seen", "count"]


def _load_all(path):
    from training import dataset

    for load in (fileio.load_npz, fileio.load_motions, dataset.load_dataset):
        try:
            out = load(path)
        except UserError as e:
            assert str(e)
        else:
            if load is fileio.load_motions:
                th, w, _ = out
                assert th.shape[1:] == (3,) and w.shape[1:] == (3, 10) and np.isfinite(w).all()


@SETTINGS
@given(st.dictionaries(st.sampled_from(KEYS) | st.text("abc", min_size=1, max_size=3), arrays, max_size=5),
       st.booleans())
def test_npz_with_arbitrary_arrays(d, motions):
    if motions:  # often the right keys with arbitrary contents around them
        d.setdefault("theta_init", np.zeros((2, 3)))
        d.setdefault("weights", np.zeros((2, 3, 10)))
    path = _tmpdir() / "x.npz"
    np.savez(path, **d)
    _load_all(path)


@SETTINGS
@given(json_values)
def test_npz_with_arbitrary_meta(meta):
    path = _tmpdir() / "x.npz"
    np.savez(path, theta_init=np.zeros((2, 3)), weights=np.zeros((2, 3, 10)), landing_x=np.ones(2),
             meta=np.array(json.dumps(meta)))
    _load_all(path)


@SETTINGS
@given(st.data())
def test_npz_with_corrupt_bytes(data):
    path = _tmpdir() / "x.npz"
    np.savez(path, theta_init=np.zeros((4, 3)), weights=np.zeros((4, 3, 10)), landing_x=np.ones(4))
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        raw = raw[:data.draw(st.integers(0, len(raw)))]
    path.write_bytes(bytes(raw))
    _load_all(path)


def _npy(shape, descr, payload):
    header = repr({"descr": descr, "fortran_order": False, "shape": tuple(shape)}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + payload


@SETTINGS
@given(st.lists(st.integers(0, 10**15), max_size=3), st.sampled_from(["<f8", "<i4", "|b1", "<U4", "|O", "<c16"]),
       st.binary(max_size=200))
def test_npz_with_lying_headers(shape, descr, payload):
    path = _tmpdir() / "x.npz"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("theta_init.npy", _npy(shape, descr, payload))
        z.writestr("weights.npy", _npy((1, 3, 10), "<f8", b"\0" * 240))
    _load_all(path)


# ------------------------------------------------------------------ output paths
@SETTINGS
@given(st.text(max_size=300))
def test_output_paths(name):
    d = _tmpdir()
    for check in (fileio.check_output, fileio.check_output_dir):
        try:
            p = check(d / name.lstrip("/").replace("..", "_") if name else name)
        except UserError as e:
            assert str(e)
        else:
            assert isinstance(p, Path)
