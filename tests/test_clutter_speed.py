"""The screened numpy clutter terms (throwing.objective's screen=True path and the numpy-only helpers
of throwing.geometry it uses) return the exact terms' values: on random motions in random rooms
(boxes in the arm's workspace and over it, fences, tables, shelves, ceilings, baskets), the screened
terms equal the unscreened ones to rounding, and the helpers equal the functions they stand for."""

import numpy as np
import pytest

from throwing import analytic, geometry, kinematics, objective
from throwing import situation as S
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC

RTOL, ATOL = 1e-12, 1e-15
#: The room that made the unscreened-per-box measure slow: a shelf over the arm and a basket.
SHELF_AND_BASKET = {"name": "slow", "box": [{"x": [-0.318, 0.412], "z": [1.16, 1.308]}],
                    "basket": {"x": [1.237, 1.327], "height": 0.108}, "behind_x_min": -0.062,
                    "front_x_max": 0.648, "floor_min_height": 0.269}
FIXED_ROOMS = [
    SHELF_AND_BASKET,
    {"box": [{"x": [0.85, 0.9], "z": [0.0, 0.75]}]},  # a fence
    {"box": [{"x": [0.55, 0.95], "z": [0.0, 0.55]}, {"x": [0.55, 0.95], "z": [1.35, 2.0]}]},  # table + shelf
    {"ceiling_z": 1.12},
    {"box": [{"x": [0.2, 0.5], "z": [0.0, 1.0]}, {"x": [-0.6, -0.15], "z": [0.4, 1.4]}]},  # in the workspace
    {"box": [{"x": [0.3, 0.45], "z": [0.2, 0.4]}, {"x": [0.55, 0.95], "z": [1.45, 2.0]}], "ceiling_z": 1.3,
     "basket": {"x": [1.05, 1.17], "height": 0.25}},
]


def _random_room(rng):
    """A random room: 1-4 boxes in or over the arm's workspace (some on the floor, some thin), maybe
    a ceiling, maybe a basket; drawn again until the situation language accepts it."""
    while True:
        boxes = []
        for _ in range(rng.integers(1, 5)):
            x0 = rng.uniform(-0.9, 1.1)
            z0 = 0.0 if rng.random() < 0.3 else rng.uniform(0.0, 1.8)
            w = rng.choice([rng.uniform(0.005, 0.05), rng.uniform(0.05, 0.6)])
            h = rng.uniform(0.02, 0.8)
            boxes.append({"x": [x0, x0 + w], "z": [z0, z0 + h]})
        d = {"box": boxes}
        if rng.random() < 0.5:
            d["ceiling_z"] = rng.uniform(1.0, 1.9)
        if rng.random() < 0.5:
            x0 = rng.uniform(0.6, 1.6)
            d["basket"] = {"x": [x0, x0 + rng.uniform(0.08, 0.3)], "height": rng.uniform(0.02, 0.3)}
        try:
            return S.from_dict(d)
        except UserError:
            continue


@pytest.fixture(scope="module")
def motions():
    """Uniform candidates (mostly no valid throw: never released, out of the limits) and valid throws
    in one batch, with the analytic backend's release states."""
    rng = np.random.default_rng(7)
    th, w = analytic.sample_candidates(rng, 20_000, DEFAULT_SPEC.weight_range)
    sim = analytic.simulate(th, w)
    pick = np.concatenate([np.flatnonzero(sim["valid"])[:90], np.flatnonzero(~sim["valid"])[:60]])
    th, w = th[pick], w[pick]
    sim = analytic.simulate(th, w)
    q = kinematics.joint_trajectory(th, w, t=DEFAULT_SPEC.times[:-1])[0]
    return q, kinematics.points(q), sim


def _assert_screened_equal_exact(motions, sit):
    q, pts, sim = motions
    tip = pts[:, 2]
    exact = objective.clutter_terms(q, tip, sim, sim["landing_x"], sit, screen=False)
    fast = objective.clutter_terms(q, tip, sim, sim["landing_x"], sit, screen=True)
    given = objective.clutter_terms(q, tip, sim, sim["landing_x"], sit, screen=True, pts=pts)
    assert set(fast) == set(exact) == set(given) == set(objective.clutter_term_names(sit))
    for k in exact:
        np.testing.assert_allclose(fast[k], exact[k], rtol=RTOL, atol=ATOL, err_msg=k)
        np.testing.assert_array_equal(given[k], fast[k], err_msg=k)
    return exact


@pytest.mark.parametrize("room", range(len(FIXED_ROOMS)))
def test_screened_terms_equal_the_exact_ones_in_the_timed_rooms(motions, room):
    exact = _assert_screened_equal_exact(motions, S.from_dict(FIXED_ROOMS[room]))
    assert any((v > 0).any() for v in exact.values())  # the rooms are in the arm's or the ball's way


def test_screened_terms_equal_the_exact_ones_in_random_rooms(motions):
    rng = np.random.default_rng(11)
    touched = 0
    for _ in range(8):
        exact = _assert_screened_equal_exact(motions, _random_room(rng))
        touched += any((v > 0).any() for v in exact.values())
    assert touched >= 4


def test_screened_terms_of_poses_on_and_beside_the_solids():
    """Static poses (all samples alike) whose capsules touch, graze or clear a box and the ceiling
    by a few micrometres: the screens' margins keep every contact."""
    th = np.array([[0.0, 0.0, 0.0], [np.pi / 2, 0.0, 0.0], [0.3, -0.6, 0.9], [-0.4, 1.2, -0.5]])
    w = np.zeros((len(th), 3, DEFAULT_SPEC.n_primitives))
    q = kinematics.joint_trajectory(th, w, t=DEFAULT_SPEC.times[:-1])[0]
    a, b, rad, _ = geometry.arm_capsules(q[:, :, :1], None)
    top = float((np.maximum(a[:, :, 1], b[:, :, 1]) + rad[None, :, None]).max())
    lr = DEFAULT_SPEC.link_radius
    sim = analytic.simulate(th, w)
    for gap in (-1e-3, -1e-6, 0.0, 1e-6, 1e-3):
        sit = S.from_dict({"box": [{"x": [0.40, 0.45], "z": [0.9 + lr + gap, 1.2]},
                                   {"x": [-0.6, -0.3], "z": [0.0, 0.9 - lr - gap]}],
                           "ceiling_z": top + gap})
        pts = kinematics.points(q)
        exact = objective.clutter_terms(q, pts[:, 2], sim, sim["landing_x"], sit, screen=False)
        fast = objective.clutter_terms(q, pts[:, 2], sim, sim["landing_x"], sit, screen=True)
        for k in exact:
            np.testing.assert_allclose(fast[k], exact[k], rtol=RTOL, atol=ATOL, err_msg=f"{k} at {gap}")


# ---------------------------------------------------------------------------- the numpy helpers
def test_capsule_ends_are_arm_capsules_to_the_bit():
    rng = np.random.default_rng(3)
    q = rng.uniform(-4.0, 4.0, (500, 3, 1))
    a, b, rad, _ = geometry.arm_capsules(q, None)
    for x in (True, False):
        ax, az, bx, bz, r = geometry.capsule_ends(q[:, 0, 0], q[:, 1, 0], q[:, 2, 0], x=x)
        np.testing.assert_array_equal(r, rad)
        np.testing.assert_array_equal(az.T, a[:, :, 1, 0])
        np.testing.assert_array_equal(bz.T, b[:, :, 1, 0])
        if x:
            np.testing.assert_array_equal(ax.T, a[:, :, 0, 0])
            np.testing.assert_array_equal(bx.T, b[:, :, 0, 0])


def test_numpy_segment_box_distance_is_the_general_one_to_the_bit():
    rng = np.random.default_rng(5)
    box = (0.2, 0.5, 0.1, 0.4)
    n = 20_000
    ax, az, bx, bz = (rng.uniform(-0.3, 1.0, n) for _ in range(4))
    k = n // 8  # degenerate segments: points, vertical, horizontal, ends on the sides and corners
    bx[:k], bz[:k] = ax[:k], az[:k]
    bx[k:2 * k] = ax[k:2 * k]
    bz[2 * k:3 * k] = az[2 * k:3 * k]
    ax[3 * k:4 * k] = 0.2
    bz[4 * k:5 * k] = 0.4
    ax[5 * k:6 * k], az[5 * k:6 * k] = 0.5, 0.1
    d = geometry._segment_box_distance_numpy(ax, az, bx, bz, box)
    np.testing.assert_array_equal(d, geometry.segment_box_distance(ax, az, bx, bz, box))
    r = rng.uniform(0.001, 0.02, n)
    np.testing.assert_array_equal(geometry.capsule_box_penetration(ax, az, bx, bz, r, box),
                                  np.maximum(r - d, 0.0))


def test_numpy_flight_box_penetration_equals_the_general_one(motions):
    _, _, sim = motions
    r, g = DEFAULT_SPEC.ball_radius, DEFAULT_SPEC.gravity
    rel = sim["release_index"] >= 0
    p0 = np.where(rel[:, None], sim["release_pos"], 0.0)
    v0 = np.where(rel[:, None], sim["release_vel"], 0.0)
    vz, z0 = v0[:, 1], np.maximum(p0[:, 1] - r, 0.0)
    tf = np.where(rel, (vz + np.sqrt(vz * vz + 2 * g * z0)) / g, 0.0)
    hit = 0
    for box in [(0.55, 0.95, 0.0, 0.55), (0.55, 0.95, 1.35, 2.0), (0.85, 0.9, 0.0, 0.75), (1.2, 1.21, 0.0, 0.1),
                (-0.3, 0.4, 1.16, 1.3), (0.3, 1.5, 1.5, 1.6), (0.0, 2.0, 0.0, 0.02)]:
        exact = geometry.flight_box_penetration(p0, v0, tf, box, r, g)
        np.testing.assert_allclose(geometry.flight_box_penetration_numpy(p0, v0, tf, box, r, g), exact,
                                   rtol=RTOL, atol=ATOL, err_msg=str(box))
        hit += (exact > 0).any()
    assert hit >= 4
