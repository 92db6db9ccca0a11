"""``throwing render``: one throw of a motions file drawn off-screen (:func:`throwing.render.render`):
a snapshot sheet (.png) or a real-time video (.mp4, .gif).

:class:`ShownMotion` holds the fields ``render`` and ``view`` share: the motions file, which motion
(``--index`` | ``--near``) and the situation drawn around it.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, backend_param, out_param, param, robot_param


@dataclass(frozen=True)
class ShownMotion(Request):
    """One motion of a motions file, shown in a situation (:func:`throwing.render.pick_motion`,
    :func:`throwing.render.situation_of_args`)."""

    motions: str = param(None, "MOTIONS.npz (theta_init, weights; optional target, landing_x)", "str",
                         positional=True)
    index: int | None = param(None, "motion index (default 0; negative counts from the end, -1 the last)", "int",
                              optional=True, group="motion")
    near: float | None = param(None, "the motion nearest X m by the file's landing_x, else its target, else the "
                                     "analytic landing", "float", optional=True, metavar="X", group="motion")
    situation: str | None = param(None, "draw this situation's walls, floor limit, boxes, basket and ceiling "
                                        "(MuJoCo's ball bounces off the solids; default: the one stored by "
                                        "'throwing search' in the file, if any)", "str", optional=True,
                                  metavar="NAME|PATH")
    behind_x_min: float | None = param(None, "draw a wall at this x [m]", "float", optional=True)
    front_x_max: float | None = param(None, "draw a wall at this x [m]", "float", optional=True)
    floor_min_height: float | None = param(None, "draw a floor limit at this height [m]", "float", optional=True)


@dataclass(frozen=True)
class RenderRequest(ShownMotion):
    """Render one motion of MOTIONS.npz through the MJCF scene: a snapshot sheet (.png) or a real-time
    video (.mp4, .gif)."""

    backend: str = backend_param("both", both=True)
    out: str = out_param("FILE.png, FILE.mp4 or FILE.gif")
    robot: str = robot_param()


def run(req: RenderRequest) -> dict:
    from throwing import fileio, render
    from throwing.situation import path_of

    fileio.check_output(req.out, inputs=[req.motions, path_of(req.situation) if req.situation else None])
    situation = render.situation_of_args(req)
    return render.render(req.motions, req.out, index=req.index, backend=req.backend, near=req.near,
                         situation=situation, robot=req.robot)


def show(s, as_json) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(s)
    lx = ", ".join(f"{k} {v:.3f} m" if v is not None else f"{k} no throw" for k, v in s["landing_x"].items())
    return f"motion {s['index']}: {lx} -> {s['out']} ({s['frames']} frame{'s' if s['frames'] > 1 else ''})"


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "render", RenderRequest, run, show, help="render a throw to PNG / MP4 / GIF (off-screen)")
