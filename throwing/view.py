"""`throwing view`: replay a throw in MuJoCo's interactive viewer (``mujoco.viewer``, passive).

The replay is :func:`throwing.render.replay`, the same states over time the videos of
``throwing render`` draw, played in real time (``--speed`` scales it) in the MJCF scene with the
situation's walls and solids (MuJoCo's ball bounces off them). Without a display it says so in
one line (exit status 2) and points to ``throwing render``.

``throwing view MOTION.npz [--index I | --near X] [--situation NAME|PATH] [--loop] [--speed 0.5]``
(:mod:`app.commands.view`).
"""

from __future__ import annotations

import os
import sys
import time

from .errors import UserError
from .spec import DEFAULT_SPEC, TaskSpec


def has_display() -> bool:
    """Whether a window can be opened: an X11 or Wayland display on Linux (macOS and Windows have one)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def display_problem() -> str | None:
    """None when a viewer window can be opened here, else why not (one line). GLFW is asked first,
    quietly: the viewer itself would print GLFW warnings, exit with status 1 and leave a
    MUJOCO_LOG.TXT behind when a display is set but unusable."""
    if not has_display():
        return "no display to open the viewer on (DISPLAY / WAYLAND_DISPLAY unset)"
    import warnings

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import glfw

            ok = glfw.init()
    except Exception as e:  # noqa: BLE001 -- a missing or broken GLFW library comes in many types
        return f"the viewer's window library GLFW is not usable ({e.__class__.__name__})"
    if ok:
        glfw.terminate()
        return None
    shown = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    why = str(caught[-1].message).strip() if caught else "GLFW could not be initialised"
    return f"the display {shown!r} cannot be opened ({why})"[:300]


def no_viewer(motions, why) -> UserError:
    """The one-line error of a viewer that cannot open (`why`), pointing to ``throwing render``."""
    return UserError(f"{why}; to watch this throw without one, render it: "
                     f"'throwing render {motions} --out throw.mp4' (or .gif / .png)")


def play(viewer, M, data, states, speed=1.0, loop=False, clock=time.perf_counter, sleep=time.sleep):
    """Play `states` (:func:`throwing.render.replay`) into a running passive `viewer` in real time
    divided by `speed`; again and again with `loop`, else hold the last state until the window
    closes. Returns the number of states shown."""
    from .render import set_pose

    shown = 0
    while viewer.is_running():
        t0 = clock()
        for t, q, ball in zip(states["times"], states["q"], states["ball"]):
            if not viewer.is_running():
                return shown
            with viewer.lock():
                set_pose(M, data, q, ball)
            viewer.sync()
            shown += 1
            wait = t0 + t / speed - clock()
            if wait > 0:
                sleep(wait)
        if not loop:
            break
    while viewer.is_running():  # keep the last pose on screen until the window is closed
        sleep(0.05)
        viewer.sync()
    return shown


def view(motions, index=None, near=None, situation=None, backend="mujoco", loop=False, speed=1.0,
         spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Open the viewer on one motion of a MOTIONS file (see :func:`throwing.render.pick_motion`)."""
    from . import model, render

    problem = display_problem()
    if problem:
        raise no_viewer(motions, problem)
    th, w, index, target = render.pick_motion(motions, index, near, spec)
    throw = render.throw_of(th, w, backend, spec, situation=situation)
    states = render.replay(throw)
    M = model.build(spec, situation=situation, model_dir=model.model_dir_for(spec))
    import mujoco

    data = mujoco.MjData(M.model)
    try:
        import mujoco.viewer

        viewer = mujoco.viewer.launch_passive(M.model, data)
    except Exception as e:  # noqa: BLE001 -- GLFW / GL errors come in many types
        msg = str(e).strip().splitlines()[0] if str(e).strip() else e.__class__.__name__
        raise no_viewer(motions, f"the viewer cannot open a window ({msg})") from None
    with viewer:
        if M.camera >= 0:
            viewer.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            viewer.cam.fixedcamid = M.camera
        shown = play(viewer, M, data, states, speed=speed, loop=loop)
    return {"index": index, "backend": backend, "landing_x": throw["landing_x"], "target": target,
            "states": shown}
