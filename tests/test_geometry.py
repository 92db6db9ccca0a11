"""The clutter geometry and terms (throwing.geometry, throwing.objective): each term is 0 exactly when
the geometry is clear, on hand-made cases; the torch terms equal the numpy ones; the situation
language's keys, round trip and one-line errors."""

import math
import tomllib

import numpy as np
import pytest

from throwing import analytic, geometry, kinematics, objective
from throwing import situation as S
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC

FENCE = {"name": "fence", "box": [{"x": [0.85, 0.90], "z": [0.0, 0.75]}], "target_role": "condition"}


# ---------------------------------------------------------------------------- distances
def test_point_box_distance_is_signed():
    box = (0.0, 1.0, 0.0, 2.0)
    d = geometry.point_box_distance(np.array([2.0, 0.5, 0.5, -3.0]), np.array([1.0, 1.0, 0.1, -4.0]), box)
    assert d == pytest.approx([1.0, -0.5, -0.1, 5.0])


def _brute(ax, az, bx, bz, box, n=20001):
    t = np.linspace(0, 1, n)
    return geometry.point_box_distance(ax + t * (bx - ax), az + t * (bz - az), box).min()


def test_segment_box_distance_is_exact_where_disjoint_and_negative_where_crossing():
    rng = np.random.default_rng(0)
    box = (0.2, 0.5, 0.1, 0.4)
    for _ in range(300):
        ax, az, bx, bz = rng.uniform(-0.5, 1.0, 4)
        d = float(geometry.segment_box_distance(ax, az, bx, bz, box))
        ref = _brute(ax, az, bx, bz, box)
        if ref > 1e-4:
            assert d == pytest.approx(ref, abs=1e-6)
        elif ref < -1e-4:
            assert d < 0
    # crossing through the middle is deeper than through a corner
    mid = geometry.segment_box_distance(0.0, 0.25, 0.7, 0.25, box)
    corner = geometry.segment_box_distance(0.18, 0.35, 0.26, 0.43, box)
    assert mid < corner < 0


# ---------------------------------------------------------------------------- arm terms
def _static(theta):
    th = np.asarray([theta], dtype=float)
    return th, np.zeros((1, 3, DEFAULT_SPEC.n_primitives))


def test_arm_box_term_is_zero_when_clear_and_positive_when_touching():
    th, w = _static([0.0, 0.0, 0.0])  # the arm stretched forward at the shoulder's height (z = 0.9)
    reach = DEFAULT_SPEC.reach
    far = S.from_dict({"target_role": "condition", "box": [{"x": [reach + 0.1, reach + 0.2], "z": [0.8, 1.0]}]})
    touch = S.from_dict({"target_role": "condition", "box": [{"x": [0.40, 0.45], "z": [0.9 + DEFAULT_SPEC.link_radius - 0.002, 1.2]}]})
    just = S.from_dict({"target_role": "condition", "box": [{"x": [0.40, 0.45], "z": [0.9 + DEFAULT_SPEC.link_radius + 0.002, 1.2]}]})
    k = DEFAULT_SPEC.n_samples - 1
    assert objective.evaluate(th, w, far)[1]["box"][0] == 0
    assert objective.evaluate(th, w, just)[1]["box"][0] == 0
    # the link's capsule pokes 2 mm into the box at every one of the K samples
    assert objective.evaluate(th, w, touch)[1]["box"][0] == pytest.approx(0.002 * k, rel=1e-6)


def test_arm_ceiling_term():
    th, w = _static([math.pi / 2, 0.0, 0.0])  # straight up: the top capsule reaches 0.9 + 0.6 + ...
    q = th[:, :, None]
    a, b, rad, _ = geometry.arm_capsules(q, None)
    top = float((np.maximum(a[:, :, 1], b[:, :, 1]) + rad[None, :, None]).max())
    high = S.from_dict({"target_role": "condition", "ceiling_z": top + 0.001})
    low = S.from_dict({"target_role": "condition", "ceiling_z": top - 0.01})
    assert objective.evaluate(th, w, high)[1]["ceiling"][0] == 0
    assert objective.evaluate(th, w, low)[1]["ceiling"][0] > 0


# ---------------------------------------------------------------------------- ball terms
def _flight(p0, v0):
    return np.array([p0], dtype=float), np.array([v0], dtype=float)


def test_flight_box_penetration_zero_when_clear():
    g, r = DEFAULT_SPEC.gravity, DEFAULT_SPEC.ball_radius
    p0, v0 = _flight([0.5, 1.3], [2.0, 1.0])
    tf = np.array([1.0])
    x_at = lambda t: 0.5 + 2.0 * t
    z_at = lambda t: 1.3 + 1.0 * t - 0.5 * g * t * t
    t_box = 0.3
    zb = z_at(t_box)
    below = (x_at(t_box) - 0.01, x_at(t_box) + 0.01, 0.0, zb - r - 0.06)  # the ball passes above it
    hit = (x_at(t_box) - 0.01, x_at(t_box) + 0.01, 0.0, zb + 0.05)  # in its way
    assert geometry.flight_box_penetration(p0, v0, tf, below, r, g)[0] == 0
    assert geometry.flight_box_penetration(p0, v0, tf, hit, r, g)[0] > 0
    assert not geometry.flight_may_touch(p0, v0, tf, below, r, g)[0]
    assert geometry.flight_may_touch(p0, v0, tf, hit, r, g)[0]
    # the samples of one throw do not depend on the others in the batch
    p2, v2 = np.vstack([p0, [[0.0, 1.0]]]), np.vstack([v0, [[0.01, 0.0]]])
    both = geometry.flight_box_penetration(p2, v2, np.array([1.0, 0.5]), hit, r, g)
    assert both[0] == geometry.flight_box_penetration(p0, v0, tf, hit, r, g)[0]
    assert geometry.flight_apex(p0, v0, tf, g)[0] == pytest.approx(1.3 + 1.0 / (2 * g))


@pytest.fixture(scope="module")
def throws(valid_motions):
    th, w = valid_motions
    th, w = th[:600], w[:600]
    return th, w, analytic.simulate(th, w)


def test_fence_terms_match_a_brute_force_flight(throws):
    th, w, sim = throws
    fence = S.from_dict(FENCE)
    _, terms = objective.evaluate(th, w, fence, sim=sim)
    r, g = DEFAULT_SPEC.ball_radius, DEFAULT_SPEC.gravity
    box = fence.box[0].as_tuple()
    rel = sim["released"]
    p0, v0 = sim["release_pos"][rel], sim["release_vel"][rel]
    tf = (v0[:, 1] + np.sqrt(v0[:, 1] ** 2 + 2 * g * (p0[:, 1] - r))) / g
    t = np.linspace(0, 1, 4001)[None, :] * tf[:, None]
    d = geometry.point_box_distance(p0[:, :1] + v0[:, :1] * t, p0[:, 1:] + v0[:, 1:] * t - 0.5 * g * t * t, box)
    tip = kinematics.points(kinematics.joint_trajectory(th, w, t=DEFAULT_SPEC.times[:-1])[0])[:, 2]
    carry = geometry.point_box_distance(tip[:, 0], tip[:, 1], box).min(axis=1)[rel]
    clear_brute = (d.min(axis=1) > r + 2e-3) & (carry > r)
    touch_brute = (d.min(axis=1) < r - 2e-3) | (carry < r - 1e-6)
    assert (terms["ball_box"][rel][clear_brute] == 0).all()
    assert (terms["ball_box"][rel][touch_brute] > 0).all()
    assert clear_brute.sum() > 50 and touch_brute.sum() > 50  # both kinds occur


def test_basket_term(throws):
    th, w, sim = throws
    x = sim["landing_x"]
    basket = S.from_dict({"basket": {"x": [1.0, 1.3], "height": 0.02}})
    _, terms = objective.evaluate(th, w, basket, sim=sim)
    lo, hi = geometry.basket_inside(basket.basket)
    outside = (x < lo - 0.05) | (x > hi + 0.05)
    assert (terms["basket"][outside] > 0).all()
    assert (terms["basket"] == 0).any()
    assert ((x[terms["basket"] == 0] >= lo) & (x[terms["basket"] == 0] <= hi)).all()


def test_screened_numpy_terms_equal_the_exact_ones(throws):
    th, w, sim = throws
    sit = S.from_dict({"box": [{"x": [0.55, 0.95], "z": [0, 0.55]}, {"x": [0.55, 0.95], "z": [1.35, 2.0]},
                               {"x": [0.3, 0.5], "z": [0.3, 0.55]}], "ceiling_z": 1.4,
                       "basket": {"x": [1.05, 1.17], "height": 0.25}})
    q = kinematics.joint_trajectory(th, w, t=DEFAULT_SPEC.times[:-1])[0]
    tip = kinematics.points(q)[:, 2]
    a = objective.clutter_terms(q, tip, sim, sim["landing_x"], sit, screen=True)
    b = objective.clutter_terms(q, tip, sim, sim["landing_x"], sit, screen=False)
    assert set(a) == {"box", "ceiling", "ball_box", "ball_ceiling", "basket"}
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=1e-12)
        assert (a[k] > 0).any()


def test_torch_terms_equal_the_numpy_terms(throws):
    torch = pytest.importorskip("torch")
    from throwing.torchsim import TorchSim

    th, w, sim = throws
    sit = S.from_dict({"box": [{"x": [0.85, 0.9], "z": [0, 0.75]}, {"x": [0.3, 0.5], "z": [0.3, 0.55]}],
                       "ceiling_z": 1.4, "floor_min_height": 0.2, "landing_tolerance": 0.03})
    _, terms = objective.evaluate(th, w, sit, sim=sim, landing_x=sim["landing_x"], target=1.0)
    T = torch.tensor(th, requires_grad=True)
    W = torch.tensor(w, requires_grad=True)
    out = TorchSim(dtype=torch.float64)(T, W)
    tt = objective.torch_terms(out, sit, target=1.0)
    assert set(tt) == set(terms)
    for k in terms:
        np.testing.assert_allclose(tt[k].detach().numpy(), terms[k], atol=1e-8)
    sum(tt.values()).sum().backward()
    assert torch.isfinite(W.grad).all() and W.grad.abs().sum() > 0


# ---------------------------------------------------------------------------- the language
def test_toml_round_trip_and_defaults():
    sit = S.from_dict({"name": "room", "box": [{"x": [0.85, 0.9], "z": [0, 0.75]}], "ceiling_z": 1.5,
                       "basket": {"x": [1.05, 1.17], "height": 0.25}, "behind_x_min": -0.1})
    back = S.from_dict(tomllib.loads(sit.to_toml()))
    assert back == sit
    assert sit.has_clutter and sit.default_target == pytest.approx(1.11)
    assert not S.load("l1").has_clutter  # the old files keep their meaning
    assert S.from_dict({k: v for k, v in S.load("l2").to_dict().items() if v is not None}) == S.load("l2")


@pytest.mark.parametrize("d, words", [
    ({"box": [{"x": [0.9, 0.85], "z": [0, 0.75]}]}, "zero or negative size"),
    ({"box": [{"x": [0.85, 0.85], "z": [0, 0.75]}]}, "zero or negative size"),
    ({"box": [{"x": [-0.1, 0.1], "z": [0.5, 1.0]}]}, "contains the shoulder"),
    ({"box": [{"x": [0.5, 0.6], "z": [0, 0.5], "y": [0, 1]}]}, "unknown key 'y'"),
    ({"box": [{"x": [0.5, float("nan")], "z": [0, 0.5]}]}, "finite"),
    ({"box": [{"x": [0.5, 0.6]}]}, "needs the key 'z'"),
    ({"ceiling_z": 0.8}, "not above the shoulder"),
    ({"ceiling_z": float("nan")}, "finite"),
    ({"basket": {"x": [1.05, 1.17], "height": 0.2}, "landing_tolerance": 0.03}, "replaces landing_tolerance"),
    ({"basket": {"x": [1.05, 1.07], "height": 0.2}}, "no room for the ball"),
    ({"basket": {"x": [1.05, 1.17], "height": -1}}, "must be positive"),
    ({"name": "../../escaped"}, "key 'name'"),
    ({"name": "/abs"}, "key 'name'"),
])
def test_bad_clutter_keys_are_one_line_errors(d, words):
    with pytest.raises(UserError) as e:
        S.from_dict(d)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_bad_situation_file_through_the_cli(tmp_path):
    from conftest import bad_cli

    f = tmp_path / "bad.toml"
    f.write_text('[[box]]\nx = [0.9, 0.85]\nz = [0.0, 0.75]\n')
    err = bad_cli(["search", "--situation", f, "--target", "1.0", "--out", tmp_path / "m.npz"],
                  leftover=tmp_path / "m.npz")
    assert "zero or negative size" in err
