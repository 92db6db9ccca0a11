"""`throwing view`: the display-less path and the replay it shares with `throwing render`."""

import numpy as np
import pytest

from conftest import main_cli
from throwing import analytic, model, render, samplers, view
from throwing.spec import DEFAULT_SPEC as S


@pytest.fixture(scope="module")
def motions(tmp_path_factory):
    th, w = samplers.sample_valid(3, seed=5)
    p = tmp_path_factory.mktemp("v") / "motions.npz"
    lx = analytic.simulate(th, w)["landing_x"]
    np.savez(p, theta_init=th, weights=w, landing_x=lx)
    return p, th, w, lx


def test_without_display_one_line_exit_2(motions, tmp_path):
    p = main_cli("view", motions[0], "--loop", "--speed", 0.5, env={"DISPLAY": None, "WAYLAND_DISPLAY": None},
                 cwd=tmp_path)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "throwing render" in lines[0]
    assert not any(tmp_path.iterdir())


def test_bad_speed_is_a_usage_error(motions):
    p = main_cli("view", motions[0], "--speed", 0)
    assert p.returncode == 2 and "--speed" in p.stderr


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_replay_states(motions, backend):
    _, th, w, lx = motions
    throw = render.throw_of(th[0], w[0], backend)
    r = render.replay(throw, fps=50)
    t = r["times"]
    assert np.allclose(np.diff(t), 1 / 50) and t[0] == 0 and t[-1] <= throw["t_end"] + 1e-9
    assert r["q"].shape == (len(t), 3) and r["ball"].shape == (len(t), 2)
    assert np.allclose(r["q"][0], th[0])  # starts at the initial pose, the ball in the bowl
    assert np.allclose(r["ball"][0], render.rest_ball(th[0]), atol=2e-3)
    landed = r["landed"]
    assert landed[-1] and not landed[0] and np.all(np.diff(landed.astype(int)) >= 0)  # lands once, stays
    assert np.allclose(r["ball"][landed][:, 1], S.ball_radius, atol=1e-9)  # resting on the floor
    assert r["ball"][-1, 0] == pytest.approx(throw["landing_x"], abs=1e-6)
    if backend == "analytic":
        assert throw["landing_x"] == pytest.approx(lx[0])


def test_video_frames_are_the_replay(motions, tmp_path, monkeypatch):
    """`throwing render` draws exactly the replay's states: one video frame per state."""
    p, th, w, _ = motions
    drawn, written = [], []

    def frame(self, q, ball, path=None, landing_x=float("nan"), target=None):
        drawn.append((np.array(q), np.array(ball)))
        return np.zeros((96, 160, 3), np.uint8)

    monkeypatch.setattr(render.Scene, "frame", frame)
    monkeypatch.setattr(render, "_write_video", lambda out, frames: written.append(len(frames)))
    s = render.render(p, tmp_path / "t.mp4", index=1, backend="analytic", width=160, height=96)
    r = render.replay(render.throw_of(th[1], w[1], "analytic"))
    assert s["frames"] == written[0] == len(drawn) == len(r["times"])
    assert np.allclose([q for q, _ in drawn], r["q"]) and np.allclose([b for _, b in drawn], r["ball"])


class FakeViewer:
    """A passive viewer stand-in: runs for `frames` syncs, records the poses it was shown."""

    def __init__(self, M, data, frames):
        self.M, self.data, self.left, self.poses = M, data, frames, []

    def is_running(self):
        return self.left > 0

    def lock(self):
        import contextlib

        return contextlib.nullcontext()

    def sync(self):
        self.poses.append(self.data.qpos.copy())
        self.left -= 1


def test_play_shows_the_states_in_real_time(motions):
    import mujoco

    _, th, w, _ = motions
    states = render.replay(render.throw_of(th[2], w[2], "analytic"))
    M = model.build(S, model_dir=model.model_dir_for(S))
    data = mujoco.MjData(M.model)
    now = [0.0]
    slept = []

    def sleep(dt):
        slept.append(dt)
        now[0] += dt

    n = len(states["times"])
    v = FakeViewer(M, data, n + 3)
    shown = view.play(v, M, data, states, speed=0.5, clock=lambda: now[0], sleep=sleep)
    assert shown == n
    assert np.allclose([p[M.arm_qpos] for p in v.poses[:n]], states["q"])
    assert np.allclose([p[M.ball_qpos] for p in v.poses[:n]], states["ball"])
    assert now[0] >= states["times"][-1] / 0.5 - 1e-9  # half speed: twice the throw's duration
    v = FakeViewer(M, data, 2 * n + 1)
    assert view.play(v, M, data, states, loop=True, clock=lambda: now[0], sleep=sleep) == 2 * n + 1
