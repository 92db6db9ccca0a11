"""Inputs of the Python API and of rooms: every public constructor checks its arguments once, with the
rules of the file readers; absurd but finite geometry is refused so that both simulators model every
accepted room (issue 30, classes 8 and 10)."""

import math

import numpy as np
import pytest

from conftest import bad_cli
from throwing import situation as S
from throwing.errors import UserError
from throwing.spec import TaskSpec


@pytest.mark.parametrize("body, words", [
    ({"box": [{"x": [1.5, 1e20], "z": [0, 1]}]}, "outside the workspace"),
    ({"box": [{"x": [-1e300, -0.4], "z": [0, 1]}]}, "outside the workspace"),
    ({"ceiling_z": 1e308}, "outside the workspace"),
    ({"box": [{"x": [1.0, 1.1], "z": [0, 5e-324]}]}, "at least 1 mm"),
    ({"basket": {"x": [1.0, 1e9], "height": 0.1}}, "outside the workspace"),
    ({"floor_min_height": -1e30}, "outside the workspace"),
])
def test_absurd_rooms_are_refused(body, words, tmp_path):
    with pytest.raises(UserError, match=words):
        S.from_dict(body)
    toml = tmp_path / "r.toml"
    toml.write_text(S.to_toml(body))
    assert words.split()[0] in bad_cli(["search", "--situation", str(toml), "--target", "1.1", "--quiet"])


def test_a_situation_built_directly_is_checked():
    for kw, words in (({"name": "../../etc"}, "name"), ({"landing_tolerance": -5}, "landing_tolerance"),
                      ({"joint_angle_weight": -1.0}, "joint_angle_weight"), ({"velocity_max": (1.0, 0.0, 1.0)}, "velocity"),
                      ({"target_role": "maybe"}, "target_role"), ({"floor_min_height": float("nan")}, "finite"),
                      ({"box": ((0.5, 0.4, 0.0, 1.0),)}, "at least"), ({"name": 3}, "string")):
        with pytest.raises(UserError, match=words):
            S.Situation(**kw)
    with pytest.raises(UserError, match="box"):
        S.Box(0.0, 1.0, 0.0, math.inf)
    with pytest.raises(UserError, match="basket"):
        S.Basket(1.0, 1.0, 0.1)
    assert S.Situation(box=(S.Box(0.5, 0.6, 0.0, 0.5),)).box[0].x1 == 0.6


@pytest.mark.parametrize("kw, words", [({"dt": 0}, "dt"), ({"dt": -0.005}, "dt"), ({"duration": 1e9}, "duration"),
                                       ({"n_primitives": 0}, "n_primitives"), ({"gravity": 0.0}, "gravity"),
                                       ({"gravity": float("nan")}, "gravity"), ({"link_lengths": (0.3, -0.3, 0.18)}, "link")])
def test_a_task_spec_is_checked(kw, words):
    with pytest.raises(UserError, match=words):
        TaskSpec(**kw)


def test_tensors_that_require_grad_are_taken_as_their_values():
    torch = pytest.importorskip("torch")
    from throwing import analytic

    th = torch.zeros(2, 3, requires_grad=True)
    w = torch.zeros(2, 3, 10, requires_grad=True)
    r = analytic.simulate(th, w)
    ref = analytic.simulate(np.zeros((2, 3)), np.zeros((2, 3, 10)))
    np.testing.assert_array_equal(r["valid"], ref["valid"])


def test_a_checkpoint_name_too_long_is_one_line():
    from training.generators import load_generator

    with pytest.raises(UserError, match="too long"):
        load_generator("a" * 5000)


@pytest.mark.parametrize("kw, words", [
    ({"bowl_segments": 0}, "bowl_segments"), ({"bowl_segments": -2}, "bowl_segments"),
    ({"bowl_segments": 2.5}, "bowl_segments"), ({"target_range": (1.0,)}, "target_range"),
    ({"target_range": (1.4, 0.8)}, "target_range"), ({"joint_min": (2, 2, 2)}, "joint_min must lie below joint_max"),
    ({"joint_max": (1.0, 1.0)}, "joint_max must be 3"), ({"velocity_min": (5.0, 5.0, 5.0)}, "velocity_min"),
    ({"weight_range": (0.6, -0.6)}, "weight_range"), ({"weight_range": 0.6}, "weight_range"),
    ({"gravity": 10 ** 400}, "gravity"), ({"joint_min": (10 ** 5000, 0, 0)}, "joint_min"),
    ({"contact_solref": (0.005,)}, "contact_solref"),
])
def test_a_task_spec_refuses_what_the_simulators_cannot_take(kw, words):
    """Accepted before, these failed later (ZeroDivisionError in the MuJoCo bowl, "not enough values to
    unpack", an empty joint range) or raised a raw OverflowError: now one line naming the field."""
    with pytest.raises(UserError, match=words) as e:
        TaskSpec(**kw)
    assert "\n" not in str(e.value) and len(str(e.value)) < 300
    assert TaskSpec(joint_min=[-0.5, -0.5, -1.0]).joint_min == (-0.5, -0.5, -1.0)  # a list is its tuple


@pytest.mark.parametrize("kw, words", [
    ({"box": "abc"}, "key 'box'"), ({"box": ("abc",)}, r"box\[0\]"), ({"basket": "abc"}, "key 'basket'"),
    ({"targets": (5.0,)}, "target range"), ({"targets": ()}, "targets"), ({"ceiling_z": 0.0}, "not above the shoulder"),
    ({"ceiling_z": 10 ** 5000}, "ceiling_z"), ({"description": "\ud800"}, "description"),
    ({"box": ({"x": [-0.1, 0.1], "z": [0.5, 1.0]},)}, "contains the shoulder"),
    ({"box": (S.Box(0.5, 0.6, -0.5, -0.1),)}, "below the floor"), ({"basket": S.Basket(1.05, 1.07, 0.2)}, "no room"),
    ({"basket": {"x": [1.0, 1.2], "height": 0.1}, "landing_tolerance": 0.03}, "replaces landing_tolerance"),
    ({"target_role": "condition", "landing_tolerance": 0.03}, "has no landing window"),
])
def test_a_situation_built_directly_keeps_the_file_readers_rules(kw, words):
    """The constructor applies the rules of from_dict (one check, :func:`throwing.situation._check`): what
    it accepts, its own TOML reads back; what it refuses is one line naming the field, also through
    from_dict (each was accepted, or a raw TypeError, before)."""
    with pytest.raises(UserError, match=words) as e:
        S.Situation(**kw)
    assert "\n" not in str(e.value)
    if not any(isinstance(v, (S.Box, S.Basket)) or isinstance(v, tuple) and v and isinstance(v[0], S.Box)
               for v in kw.values()):  # the same keys as a file's: refused there too, naming the key
        body = {k: list(v) if isinstance(v, tuple) else v for k, v in kw.items()}
        with pytest.raises(UserError, match=sorted(kw)[0]) as e:
            S.from_dict(body, where="t")
        assert str(e.value).startswith("t")


def test_what_a_situation_accepts_its_toml_reads_back():
    """Every shape the constructor takes (lists, tables, 4 numbers, ints) is stored as from_dict stores it."""
    basket = S.Situation(name="b", description="ünïcode ✓", basket={"x": [1.0, 1.12], "height": 0.1},
                         ceiling_z=2, targets=[1.0, 1.1], box=[(0.3, 0.4, 0.0, 0.2)], velocity_max=[3, 3, 3])
    for s in (basket, S.Situation(landing_tolerance=0.05, floor_min_height=0.1), S.load("l1"), S.load("l2")):
        assert S.from_dict(S.parse_toml(s.to_toml())) == s == S.Situation(**s.to_dict())
    assert basket.box == (S.Box(0.3, 0.4, 0.0, 0.2),) and basket.targets == (1.0, 1.1) and basket.ceiling_z == 2.0
    # one [box] table, as a file may hold it (a raw error before)
    assert S.Situation(box={"x": [0.3, 0.4], "z": [0, 0.2]}).box == basket.box


@pytest.mark.parametrize("text", [
    "a" + ".a" * 16 + " = 1\n",
    "[" + ".".join(["t"] * 17) + "]\nx = 1\n",
    "[[" + " . ".join(["t"] * 17) + "]]\nx = 1\n",
    ".".join(['"q.\\"r"', "'l.i.t'", "bare"] * 6) + " = 1\n",
    "x = {" + ".".join(["k"] * 17) + " = 1}\n",
    "s = '''it's'''''\n" + ".".join(["k"] * 17) + " = 1\n",
])
def test_deep_keys_are_refused_before_tomllib(text):
    with pytest.raises(UserError, match="nested more than 16 levels"):
        S.parse_toml(text)
    assert S.key_depth_exceeded(text)


@pytest.mark.parametrize("text", [
    'description = "' + ".".join(["a"] * 40) + '"\n',
    "description = '" + " . ".join(["a"] * 40) + "'\n",
    'description = """\n' + ".".join(["a"] * 40) + '\n"""\n',
    "# " + ".".join(["a"] * 40) + "\nname = \"x\"\n",
    "".join(f"a{i}.b.c = 1\nx{i} = [1.5, 2.5, 3.5, 4.5]\n" for i in range(20)),
])
def test_dotted_values_and_comments_are_no_deep_keys(text):
    """Strings and comments are skipped: a dotted description is a value (the old pattern refused these)."""
    assert not S.key_depth_exceeded(text)
    S.parse_toml(text)


def test_the_key_depth_check_is_linear():
    """The old pattern took ~13 s on a 24,000-character bare run and grew with its square (minutes at
    200,000 characters, holding the GIL): these texts of 200,000 characters would not finish. No time is
    asserted; the test simply finishes. Within the file size, a 30,000-character description and comment parse."""
    for text in ("# " + "a" * 200_000, "a" * 200_000 + "= 1", 'description = "' + "a" * 200_000 + '"',
                 'description = "' + "a." * 100_000 + '"', "a." * 15 + "a" * 200_000 + " = 1", '"' * 200_000,
                 "'" * 200_000, '"\\' * 100_000, "x = '''" + "a." * 100_000):
        assert not S.key_depth_exceeded(text)
    assert S.key_depth_exceeded("a. " * 16 + "a" * 200_000 + " = 1")
    long = "a" * 30_000
    assert S.parse_toml(f'description = "{long}"\n# {long}\n')["description"] == long


@pytest.mark.parametrize("text", [
    "ceiling_z = " + "9" * 5000 + "\n",
    "targets = [" + "1" * 5000 + "]\n",
    "[[box]]\nx = [1, " + "7" * 5000 + "]\nz = [0, 1]\n",
])
def test_integers_python_cannot_convert_are_not_valid_toml(text, tmp_path):
    """tomllib raised a bare ValueError for more than 4,300 digits: the service answered 500, the command
    printed a traceback and exited 1. Now the file readers' one-line error, exit status 2."""
    with pytest.raises(UserError, match="is not valid TOML: .*4300 digits") as e:
        S.parse_toml(text, "the TOML")
    assert "\n" not in str(e.value) and str(e.value).startswith("the TOML")
    f = tmp_path / "bigint.toml"
    f.write_text(text)
    assert "not valid TOML" in bad_cli(["search", "--situation", f, "--target", "1.0"])


def test_a_huge_hexadecimal_integer_is_one_line(tmp_path):
    """0x and 4,000 digits pass tomllib (a power-of-two base has no limit) but cannot be printed in
    decimal: the message about it could not be made (a ValueError), now it names its size."""
    f = tmp_path / "hex.toml"
    f.write_text("ceiling_z = 0x" + "f" * 4000 + "\n")
    with pytest.raises(UserError, match="key 'ceiling_z' must be finite, got an integer of about 4817 digits"):
        S.load(f)
    assert "ceiling_z" in bad_cli(["search", "--situation", f, "--target", "1.0"])


def test_a_solid_of_exactly_the_least_size_as_written_is_taken():
    """x = [1.5, 1.501] is 1 mm as written, and the schema's "at least 0.001 m", but 1.501 - 1.5 is
    0.000999999... in floating point: it was refused."""
    from throwing.situation import Basket, Box, from_dict

    assert Box(1.5, 1.501, 0.0, 1.0).x1 == 1.501
    assert Basket(1.0, 1.2, 0.001).height == 0.001
    assert from_dict({"box": [{"x": [1.5, 1.501], "z": [0.0, 0.301]}]}).box[0].z1 == 0.301
    with pytest.raises(ValueError, match="at least 1 mm"):
        Box(1.5, 1.5009, 0.0, 1.0)
