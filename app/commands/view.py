"""``throwing view``: one throw of a motions file replayed in MuJoCo's interactive viewer
(:func:`throwing.view.view`), in real time, with the situation's walls and solids. Without a display
it answers in one line (exit status 2) and points to ``throwing render``.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import backend_param, param

from .render import ShownMotion


@dataclass(frozen=True)
class ViewRequest(ShownMotion):
    """Replay one motion of MOTIONS.npz in mujoco.viewer, in real time, with the situation's walls.
    Without a display: exit 2; use 'throwing render'."""

    backend: str = backend_param("mujoco", doc="whose trajectory to replay")
    loop: bool = param(False, "replay until the window is closed", "bool")
    speed: float = param(1.0, "playback speed (1 = real time)", "float", lo=0, lo_open=True)


def run(req: ViewRequest) -> dict:
    from throwing import view
    from throwing.render import situation_of_args

    situation = situation_of_args(req)
    problem = view.display_problem()  # before any simulation: the one-line answer comes at once
    if problem:
        raise view.no_viewer(req.motions, problem)
    return view.view(req.motions, index=req.index, near=req.near, situation=situation, backend=req.backend,
                     loop=req.loop, speed=req.speed)


def show(s, as_json) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(s)
    return f"motion {s['index']} ({s['backend']}): {s['states']} states shown"


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "view", ViewRequest, run, show,
                       help="replay a throw in MuJoCo's interactive viewer (needs a display)")
