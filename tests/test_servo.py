"""The `servo` robot (throwing.servo): tracking, torque limits, trial variation; the `ideal`
robot unchanged by it."""

import numpy as np
import pytest

from throwing import model, mujoco_backend as mb, samplers, servo
from throwing.robot import trials
from throwing.spec import DEFAULT_SPEC as S

#: Tolerances of the slow-motion tracking test (docs/reproduction.md, "Servo robot") [rad].
SLOW_TRACK_MAX, SLOW_TRACK_RMS = 3e-3, 1e-3


@pytest.fixture(scope="module")
def motions():
    return samplers.sample_valid(4, seed=5)


def test_servo_model_file_is_the_specs():
    assert model.check_model_files(S) == []
    text = (model.MODELS_DIR / model.SERVO_ARM_FILE).read_text()
    kp, kv = servo.gains(S)
    for v in (*S.servo_armature, *S.servo_damping, *S.servo_friction, *S.servo_link_mass, kp[0], kv[2]):
        assert repr(float(v)) in text
    assert f'forcerange="{-S.servo_torque_limit[0]!r} {S.servo_torque_limit[0]!r}"' in text


def test_servo_tracks_a_slow_motion(motions):
    th, w = motions
    r = mb.simulate(th, 0.3 * w, robot="servo")
    assert not r["saturated"].any() and not r["unstable"].any()
    assert r["track_max"].max() < SLOW_TRACK_MAX
    assert r["track_rms"].max() < SLOW_TRACK_RMS
    # It is a physical arm: it does deviate (the ideal robot's error is ~1e-5 rad).
    assert r["track_max"].max() > 1e-5
    assert (r["torque_peak"] < S.array("servo_torque_limit")).all()


def test_servo_saturates_on_a_motion_beyond_its_limits(motions):
    th, w = motions
    weak = S.replace(servo_torque_limit=(8.0, 4.0, 1.0))
    r = mb.simulate(th, w, weak, robot="servo")
    ok = mb.simulate(th, w, robot="servo")
    assert not ok["saturated"].any()
    assert r["saturated"].all()
    lim = np.array(weak.servo_torque_limit)
    assert np.isclose(r["torque_peak"].max(axis=0), lim).all()  # the applied torque stops at the limit
    assert (r["torque_demand_peak"].max(axis=0) > lim).all()  # the law asked for more
    assert r["track_max"].max(axis=1).min() > 10 * ok["track_max"].max()


def test_trials_reproducible_for_a_seed(motions):
    th, w = motions
    a = trials(th[:2], w[:2], 4, seed=3)
    b = trials(th[:2], w[:2], 4, seed=3)
    c = trials(th[:2], w[:2], 4, seed=4)
    np.testing.assert_array_equal(a["landing"], b["landing"])
    np.testing.assert_array_equal(a["trial_ball_mass"], b["trial_ball_mass"])
    assert not np.allclose(a["landing"], c["landing"], equal_nan=True)
    assert a["landing"].shape == (2, 4) and np.isfinite(a["landing_mean"]).all()


def test_trial_spread_grows_with_the_ranges(motions):
    th, w = motions
    k = 3.0
    wide = S.replace(trial_ball_mass=k * S.trial_ball_mass, trial_ball_radius=k * S.trial_ball_radius,
                     trial_friction=min(0.9, k * S.trial_friction), trial_ball_offset=k * S.trial_ball_offset,
                     trial_noise_q=k * S.trial_noise_q, trial_noise_qd=k * S.trial_noise_qd)
    none = trials(th, w, 6, seed=0, scale=0.0)
    base = trials(th, w, 6, seed=0)
    big = trials(th, w, 6, seed=0, spec=wide)
    assert np.nanmax(none["landing_std"]) < 1e-9  # no variation: every trial the same
    assert np.nanmean(big["landing_std"]) > 1.5 * np.nanmean(base["landing_std"]) > 0
    # The drawn values follow the ranges.
    m = base["trial_ball_mass"]
    assert (np.abs(m / S.ball_mass - 1) <= S.trial_ball_mass + 1e-12).all()


#: Ideal-robot landings [m] and release times [s] of samplers.sample_valid(12, seed=5), recorded with
#: the code before the servo robot existed (commit 9efbf82): the ideal robot must not move.
IDEAL_LANDING = [1.038882910037, 0.808178050157, 0.925921571562, 1.044377826263, 0.923752470722,
                 1.104191174314, 1.01046072811, 0.93159513443, 0.923866104367, 0.988696598835,
                 0.941146768358, 0.994499747945]
IDEAL_RELEASE = [0.58, 0.2975, 0.1575, 0.58, 0.565, 0.635, 0.2, 0.3, 0.5975, 0.3175, 0.6575, 0.5]


def test_ideal_robot_unchanged():
    th, w = samplers.sample_valid(12, seed=5)
    r = mb.simulate(th, w)
    np.testing.assert_allclose(r["landing_x"], IDEAL_LANDING, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r["release_time"], IDEAL_RELEASE, rtol=0, atol=1e-12)
    assert int(r["mj_steps"]) == 2800
    assert not r["saturated"].any()  # no torque limit on the ideal robot


def test_feedforward_at_rest_is_the_gravity_torque(motions):
    """mj_inverse of a still reference is the torque that holds the links (masses and centres
    from the spec) against gravity: tau_i = g sum_j>=i m_j (x of link j's centre - x of joint i)."""
    th, _ = motions
    zero = np.zeros((len(th), 1, 3))
    tau = servo.feedforward(th[:, None, :], zero, zero, S)[:, 0]
    L, m, c = S.array("link_lengths"), S.array("servo_link_mass"), S.array("servo_link_com")
    a = np.cumsum(th, axis=1)
    joint_x = np.concatenate([np.zeros((len(th), 1)), np.cumsum(L * np.cos(a), axis=1)[:, :2]], axis=1)
    com_x = joint_x + c * L * np.cos(a)
    expect = np.stack([S.gravity * (m[i:] * (com_x[:, i:] - joint_x[:, i:i + 1])).sum(axis=1)
                       for i in range(3)], axis=1)
    np.testing.assert_allclose(tau, expect, atol=1e-9)


def test_robot_option_and_trials_cli(tmp_path, cli):
    th, w = samplers.sample_valid(2, seed=1)
    from throwing import fileio

    f = tmp_path / "m.npz"
    fileio.save_npz(f, theta_init=th, weights=w)
    out = tmp_path / "r.npz"
    p = cli("simulate", f, "--backend", "mujoco", "--robot", "servo", "--trials", 3, "--seed", 2,
            "--out", out, "--json", check=0)
    import json

    s = json.loads(p.stdout)
    assert s["trials"] == 3 and len(s["motions"]) == 2 and s["motions"][0]["landing_x_std"] is not None
    assert out.exists()
    bad = cli("simulate", f, "--backend", "mujoco", "--robot", "wobbly", "--out", tmp_path / "x.npz")
    assert bad.returncode == 2 and not (tmp_path / "x.npz").exists()
    bad = cli("simulate", f, "--trials", 3, "--out", tmp_path / "y.npz")
    assert bad.returncode == 2 and "--trials" in bad.stderr and not (tmp_path / "y.npz").exists()


def test_trials_do_not_depend_on_the_batch_size(motions, monkeypatch):
    th, w = motions
    a = trials(th[:2], w[:2], 3, seed=7)
    monkeypatch.setattr(mb, "BATCH", 4)  # 6 rows in batches of 4 and 2
    b = trials(th[:2], w[:2], 3, seed=7)
    np.testing.assert_array_equal(a["landing"], b["landing"])
