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
