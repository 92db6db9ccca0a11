import math

import numpy as np
import pytest

from throwing import analytic, kinematics
from throwing.spec import DEFAULT_SPEC, TaskSpec

from conftest import random_motions

S = DEFAULT_SPEC


def test_spec_json_round_trip_and_reach():
    assert TaskSpec.from_dict(S.to_dict()) == S
    assert S.reach == pytest.approx(0.78)
    assert S.n_samples == round(S.duration / S.dt) + 1
    with pytest.raises(ValueError):
        TaskSpec.from_dict({**S.to_dict(), "spec_version": 999})


def test_kinematics_match_finite_differences():
    th, w = random_motions(5, seed=1)
    t = np.linspace(0.05, 0.95, 50)
    h = 1e-5
    q, qd, qdd = kinematics.joint_trajectory(th, w, t=t)
    p, v, a = kinematics.tip_state(q, qd, qdd)
    qp, qdp, qddp = kinematics.joint_trajectory(th, w, t=t + h)
    qm, qdm, qddm = kinematics.joint_trajectory(th, w, t=t - h)
    pp, vp, _ = kinematics.tip_state(qp, qdp, qddp)
    pm, vm, _ = kinematics.tip_state(qm, qdm, qddm)
    np.testing.assert_allclose((pp - pm) / (2 * h), v, atol=1e-6)
    np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-4)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, atol=1e-6)
    # the tip of points() is tip_state's position
    np.testing.assert_allclose(kinematics.points(q)[:, 2], p, atol=1e-12)


def test_points_of_a_straight_arm():
    q = np.array([[[0.0], [0.0], [0.0]], [[math.pi / 2], [0.0], [0.0]]])
    pts = kinematics.points(q)[..., 0]
    L = np.cumsum(S.link_lengths)
    np.testing.assert_allclose(pts[0, :, 0], L)
    np.testing.assert_allclose(pts[0, :, 1], S.shoulder_height)
    np.testing.assert_allclose(pts[1, :, 0], 0, atol=1e-12)
    np.testing.assert_allclose(pts[1, :, 1], S.shoulder_height + L)


def test_contact_margin_is_normal_dot_relative_acceleration():
    th, w = random_motions(20, seed=2)
    q, qd, qdd = kinematics.joint_trajectory(th, w)
    _, _, a = kinematics.tip_state(q, qd, qdd)
    n = kinematics.bowl_normal(q)
    g = np.array([0, -S.gravity])[None, :, None]
    np.testing.assert_allclose(kinematics.contact_margin(q, qd, qdd), (n * (a - g)).sum(1), atol=1e-9)


def test_bowl_normal_convention():
    # link 3 pointing backwards (-x) with offset -pi/2: the opening faces up (+z)
    q = np.array([[[math.pi], [0.0], [0.0]]])
    np.testing.assert_allclose(kinematics.bowl_normal(q)[0, :, 0], [0, 1], atol=1e-12)


def test_release_rule_hand_made_cases():
    # at rest with the bowl facing up: never released, no throw
    up = np.array([[math.pi / 2, math.pi / 2, 0.0]])  # link 3 points to -x
    r = analytic.simulate(up, np.zeros((1, 3, S.n_primitives)))
    assert not r["released"][0] and np.isnan(r["landing_x"][0]) and r["contact_at_start"][0]
    assert not r["valid"][0]
    # bowl facing down at t = 0: released immediately, dropped from the tip at rest
    down = np.array([[0.0, 0.0, 0.0]])  # link 3 along +x, normal -z
    r = analytic.simulate(down, np.zeros((1, 3, S.n_primitives)))
    assert r["released"][0] and r["release_index"][0] == 0 and not r["contact_at_start"][0]
    assert r["landing_x"][0] == pytest.approx(S.reach)
    assert r["flight_time"][0] == pytest.approx(math.sqrt(2 * S.shoulder_height / S.gravity))


def test_first_negative():
    m = np.array([[1, 2, -1, -2], [1, 1, 1, 1], [-1, 1, 1, 1], [0, 0, -0.0, -1e-12]])
    np.testing.assert_array_equal(analytic.first_negative(m), [2, -1, 0, 3])


def test_fast_path_matches_reference_equations():
    th, w = random_motions(4000, seed=3)
    r = analytic.simulate(th, w)
    q, qd, qdd = kinematics.joint_trajectory(th, w)
    m = kinematics.contact_margin(q, qd, qdd)
    idx = analytic.first_negative(m)
    np.testing.assert_array_equal(r["release_index"], idx)
    np.testing.assert_array_equal(r["within_limits"], analytic.limits_ok(q, qd))
    np.testing.assert_array_equal(r["contact_at_start"], m[:, 0] >= 0)
    rel = idx >= 0
    k = idx[rel]
    p, v, _ = kinematics.tip_state(q[rel, :, k], qd[rel, :, k], qdd[rel, :, k])
    np.testing.assert_allclose(r["release_pos"][rel], p, atol=1e-12)
    np.testing.assert_allclose(r["release_vel"][rel], v, atol=1e-12)
    np.testing.assert_allclose(r["release_time"][rel], k * S.dt)
    assert np.isnan(r["landing_x"][~rel]).all()
    np.testing.assert_array_equal(r["valid"], analytic.is_valid(r["landing_x"], r["contact_at_start"],
                                                                r["within_limits"]))
    assert r["valid"].sum() > 20
    # the dataset screen agrees with the simulator
    valid, x = analytic.screen(th, w)
    np.testing.assert_array_equal(valid, r["valid"])
    np.testing.assert_allclose(x[valid], r["landing_x"][valid])
    # threads and blocks do not change results
    r1 = analytic.simulate(th, w, threads=1)
    np.testing.assert_array_equal(r1["landing_x"], r["landing_x"])


def test_landing_matches_stepped_ballistic_flight():
    rng = np.random.default_rng(4)
    p0 = np.c_[rng.uniform(-0.5, 0.5, 50), rng.uniform(0.2, 1.6, 50)]
    v0 = rng.uniform(-3, 3, (50, 2))
    x, tf = analytic.landing(p0, v0, S.gravity)
    dt = 1e-5
    for i in range(0, 50, 7):
        p, v = p0[i].copy(), v0[i].copy()
        t = 0.0
        while True:
            pn = p + v * dt + 0.5 * np.array([0, -S.gravity]) * dt**2
            v = v + np.array([0, -S.gravity]) * dt
            t += dt
            if pn[1] <= 0:
                frac = p[1] / (p[1] - pn[1])
                xl = p[0] + frac * (pn[0] - p[0])
                break
            p = pn
        assert x[i] == pytest.approx(xl, abs=1e-4)
        assert tf[i] == pytest.approx(t, abs=2 * dt)


def test_limits_flag_catches_a_single_sample_violation():
    th = np.array([[S.joint_max[0] - 1e-3, 0.0, 0.0]])
    w = np.zeros((1, 3, S.n_primitives))
    assert analytic.simulate(th, w)["within_limits"][0]
    w[0, 0, -1] = 2e-3  # the final angle exceeds joint 0's limit by 1 mrad
    assert not analytic.simulate(th, w)["within_limits"][0]


def test_trajectories_ball_path():
    th, w = random_motions(3000, seed=5)
    r = analytic.simulate(th, w)
    sel = np.flatnonzero(r["valid"])[:5]
    rt = analytic.simulate(th[sel], w[sel], trajectories=True)
    ball, tip = rt["ball"], rt["points"][:, 2]
    for i in range(len(sel)):
        k = rt["release_index"][i]
        np.testing.assert_allclose(ball[i, :, : k + 1], tip[i, :, : k + 1])
        assert ball[i, 1].min() >= -1e-9
        assert ball[i, 0, -1] == pytest.approx(rt["landing_x"][i]) or ball[i, 1, -1] > 0
