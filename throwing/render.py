"""Off-screen renders of throws through the MJCF scene: snapshot sheets (PNG) and videos.

Both backends render through the same scene (models/scene.xml): for the analytic backend
the joint angles and the ball position are set kinematically from its trajectories, for
MuJoCo from the simulated ones. Rendering is off-screen with OSMesa (``MUJOCO_GL=osmesa``,
the default here; ``MUJOCO_GL=egl`` where an EGL driver exists).

- PNG: a snapshot sheet like the paper's figures: strobe poses of the arm (faded, the
  release pose solid), the ball's path, the landing point (green), the target (red line,
  if the motions file has ``target``), a situation's constraint slabs when given.
- MP4 / GIF: real time at ``FPS`` frames/s, time and landing distance overlaid.

``throwing render MOTIONS.npz --index I --backend {analytic,mujoco,both} --out FILE``
(:mod:`app.commands.render`).
"""

from __future__ import annotations

import contextlib
import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "osmesa"  # before mujoco is imported anywhere

from pathlib import Path

import numpy as np

from . import fileio
from .errors import UserError, check_number
from .situation import Situation, from_dict, load as load_situation
from .spec import DEFAULT_SPEC, TaskSpec

FPS = 50
WIDTH, HEIGHT = 960, 544  # multiples of 16: H.264 needs no resizing
#: Number of strobe poses on a snapshot sheet.
N_STROBE = 7
FORMATS = (".png", ".mp4", ".gif")

GL_HINT = ("install OSMesa (apt-get install libosmesa6) and run with MUJOCO_GL=osmesa, "
           "or use MUJOCO_GL=egl where an EGL driver (libegl1) is present")


# ------------------------------------------------------------------------ trajectories
def throw_of(theta_init, weights, backend: str, spec: TaskSpec = DEFAULT_SPEC, robot: str = "ideal",
             situation=None) -> dict:
    """One motion's trajectory for rendering (arrays for a single throw).

    situation: MuJoCo simulates the throw among its solids (boxes, basket, ceiling: the ball
    bounces off them; :func:`throwing.mujoco_backend.simulate`); the analytic ball flies its
    parabola whatever stands in its way.

    Returns dict: backend, times (K,), q (3, K), ball (2, K) centre of the ball [m],
    landing_x (float or NaN), release_time, ball_at(t) -> (2,) for any t >= 0 (extends past
    T along the free flight and rests on the floor after landing), t_end [s].
    """
    th, w = theta_init[None], weights[None]
    g, r = spec.gravity, spec.ball_radius
    if backend == "analytic":
        from . import analytic

        res = analytic.simulate(th, w, spec, trajectories=True)
        t0 = res["release_time"][0]
        p0, v0 = res["release_pos"][0], res["release_vel"][0]
        plane = 0.0
    elif backend == "mujoco":
        from . import mujoco_backend

        res = mujoco_backend.simulate(th, w, spec, trajectories=True, robot=robot, situation=situation)
        if res["unstable"][0]:
            raise UserError("this motion drives the MuJoCo model unstable; nothing to render")
        t0 = res["clear_time"][0]
        p0, v0 = res["clear_state"][0, :2], res["clear_state"][0, 2:]
        plane = r
    else:
        raise UserError(f"unknown backend '{backend}' (analytic, mujoco or both)")
    times, q, ball = res["times"], res["q"][0], res["ball"][0]
    # Among solids MuJoCo's ball flies (and bounces) in the simulation until its parabola is clear,
    # possibly past T: its simulated path up to then.
    path = res["ball_path"][0] if "ball_path" in res else None
    released = bool(res["released"][0])
    if not np.isfinite(q).all() or (released and not (np.isfinite(p0).all() and np.isfinite(v0).all())):
        # an extreme motion (angles near 1e308): its states overflow, and there is no throw to draw
        raise UserError("this motion's states are not finite numbers (an extreme motion); nothing to render")
    x_land = float(res["landing_x"][0]) if released else float("nan")
    if released:
        tf = (v0[1] + np.sqrt(v0[1] ** 2 + 2 * g * max(p0[1] - plane, 0.0))) / g
        t_land = t0 + tf
    else:
        t_land = spec.duration

    def ball_at(t):
        if released and t >= t0:
            s = min(t - t0, tf)
            p = np.array([p0[0] + v0[0] * s, p0[1] + v0[1] * s - 0.5 * g * s * s])
        else:
            k = int(round(t / spec.dt))
            if path is not None and k < path.shape[1] and np.isfinite(path[0, k]):
                p = path[:, k].copy()
            else:
                k = min(k, len(times) - 1)
                p = ball[:, k].copy()
        p[1] = max(p[1], r)  # the analytic mass point lands at z = 0: draw it on the floor
        return p

    return {"backend": backend, "times": times, "q": q, "released": released,
            "landing_x": x_land, "release_time": float(res["release_time"][0]),
            "t_land": float(t_land), "t_end": float(max(t_land, spec.duration) + 0.3),
            "ball_at": ball_at, "dt": spec.dt}


def rest_ball(theta, spec: TaskSpec = DEFAULT_SPEC) -> np.ndarray:
    """The ball's centre (2,) [m] seated in the bowl (the tip) of the arm at rest at theta (3,)."""
    from . import kinematics

    return kinematics.points(np.asarray(theta, dtype=float).reshape(1, -1), spec)[0, 2]


def replay(throw, fps: float = FPS, t_end: float | None = None) -> dict:
    """The throw's states over time at `fps` frames/s, from t = 0 to `t_end` [s] (default the
    throw's ``t_end``): what the videos draw and ``throwing view`` plays back in MuJoCo.

    Returns dict: times (K,) [s], q (K, 3) joint angles [rad], ball (K, 2) ball centre x, z [m],
    landed (K,) bool (the ball has reached the floor). :func:`set_pose` puts one of them into a
    MuJoCo ``MjData``.
    """
    t_end = throw["t_end"] if t_end is None else float(t_end)
    times = np.arange(0.0, t_end + 1e-9, 1.0 / fps)
    k = np.minimum(np.rint(times / throw["dt"]).astype(int), throw["q"].shape[1] - 1)
    ball = np.array([throw["ball_at"](t) for t in times]).reshape(len(times), 2)
    landed = (times >= throw["t_land"]) & bool(throw["released"])
    return {"times": times, "q": throw["q"][:, k].T.copy(), "ball": ball, "landed": landed}


def set_pose(M, data, q, ball):
    """Set a compiled scene's state (``M``: :class:`throwing.model.Model`, ``data``: its MjData) to
    the arm at q (3,) [rad] and the ball's centre at ball (2,) [m], at rest, and run the kinematics."""
    import mujoco

    data.qpos[M.arm_qpos] = q
    data.qpos[M.ball_qpos] = ball
    data.qvel[:] = 0
    mujoco.mj_forward(M.model, data)


# ------------------------------------------------------------------------ renderer
class Scene:
    """An off-screen renderer of the MJCF scene; use as a context manager (closes GL)."""

    def __init__(self, spec: TaskSpec = DEFAULT_SPEC, situation=None, width=WIDTH, height=HEIGHT):
        from . import model

        self.spec = spec
        self.M = model.build(spec, situation=situation, model_dir=model.model_dir_for(spec))
        import warnings

        import mujoco

        self.mujoco = mujoco
        self.data = mujoco.MjData(self.M.model)
        try:
            with warnings.catch_warnings():  # GLFW's own warnings (MUJOCO_GL=glfw): the error below says it
                warnings.simplefilter("ignore")
                self.renderer = mujoco.Renderer(self.M.model, height=height, width=width)
        except Exception as e:  # ImportError, RuntimeError, mujoco.FatalError from GL
            msg = str(e).strip().splitlines()[0] if str(e).strip() else e.__class__.__name__
            raise UserError(f"off-screen rendering is not available "
                            f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}: {msg}); {GL_HINT}") from None

    def close(self):
        if getattr(self, "renderer", None) is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def pose(self, q, ball):
        """Set the arm to q (3,) and the ball centre to ball (2,) kinematically."""
        set_pose(self.M, self.data, q, ball)

    def _update(self):
        self.renderer.update_scene(self.data, camera="side")
        return self.renderer.scene

    def _add(self, scn, gtype, size, pos, rgba, mat=None):
        if scn.ngeom >= scn.maxgeom:
            return
        mj = self.mujoco
        mj.mjv_initGeom(scn.geoms[scn.ngeom], gtype, np.asarray(size, float), np.asarray(pos, float),
                        np.eye(3).ravel() if mat is None else np.asarray(mat, float).ravel(),
                        np.asarray(rgba, np.float32))
        scn.geoms[scn.ngeom].size[:] = size  # mjv_initGeom normalises sizes per type
        scn.ngeom += 1

    def _line(self, scn, a, b, width, rgba):
        if scn.ngeom >= scn.maxgeom:
            return
        mj = self.mujoco
        mj.mjv_initGeom(scn.geoms[scn.ngeom], mj.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                        np.eye(3).ravel(), np.asarray(rgba, np.float32))
        mj.mjv_connector(scn.geoms[scn.ngeom], mj.mjtGeom.mjGEOM_CAPSULE, width,
                         np.array([a[0], 0.0, a[1]]), np.array([b[0], 0.0, b[1]]))
        scn.ngeom += 1

    def _markers(self, scn, landing_x, target):
        mj = self.mujoco
        if target is not None and np.isfinite(target):
            self._add(scn, mj.mjtGeom.mjGEOM_BOX, [0.004, 0.05, 0.12], [target, 0.0, 0.12],
                      [0.85, 0.1, 0.1, 0.9])
        if np.isfinite(landing_x):
            self._add(scn, mj.mjtGeom.mjGEOM_BOX, [0.03, 0.05, 0.008],
                      [landing_x, 0.0, 0.008], [0.1, 0.7, 0.2, 1.0])

    def frame(self, q, ball, path=None, landing_x=float("nan"), target=None):
        """Render one frame (H, W, 3) uint8 with the ball path so far and the markers."""
        self.pose(q, ball)
        scn = self._update()
        if path is not None:
            for a, b in zip(path[:-1], path[1:]):
                self._line(scn, a, b, 0.004, [0.9, 0.45, 0.1, 0.6])
        self._markers(scn, landing_x, target)
        return self.renderer.render().copy()

    def sheet(self, throw, target=None, overlay=None):
        """A snapshot sheet (H, W, 3) uint8: strobe poses, ball path, landing, target.
        overlay: another throw (e.g. the analytic one) whose ball path and landing are drawn
        over it in blue."""
        mj = self.mujoco
        spec = self.spec
        t_rel = throw["release_time"] if np.isfinite(throw["release_time"]) else spec.duration
        t_strobe = np.unique(np.r_[np.linspace(0.0, t_rel, N_STROBE - 2), t_rel,
                                   min(spec.duration, t_rel + 0.15)])
        ghosts = []
        for t in t_strobe:
            k = min(int(round(t / spec.dt)), throw["q"].shape[1] - 1)
            self.pose(throw["q"][:, k], throw["ball_at"](t))
            scn = self._update()
            alpha = 1.0 if abs(t - t_rel) < 1e-9 else 0.35
            for i in range(scn.ngeom):
                gm = scn.geoms[i]
                if gm.category != mj.mjtCatBit.mjCAT_DYNAMIC or gm.objtype != mj.mjtObj.mjOBJ_GEOM:
                    continue
                rgba = np.array(gm.rgba, np.float32)
                rgba[3] *= alpha
                ghosts.append((int(gm.type), np.array(gm.size), np.array(gm.pos),
                               np.array(gm.mat), rgba))
        # Final scene: the static world at the release pose, then all ghosts on top.
        k = min(int(round(t_rel / spec.dt)), throw["q"].shape[1] - 1)
        self.pose(throw["q"][:, k], throw["ball_at"](t_rel))
        scn = self._update()
        for i in range(scn.ngeom):  # hide the live arm and ball: the ghosts draw them
            if scn.geoms[i].category == mj.mjtCatBit.mjCAT_DYNAMIC:
                scn.geoms[i].rgba[3] = 0.0
        for gt, size, pos, mat, rgba in ghosts:
            self._add(scn, gt, size, pos, rgba, mat)
        ts = np.arange(0.0, throw["t_land"] + 1e-9, spec.dt)
        path = [throw["ball_at"](t) for t in ts]
        for a, b in zip(path[:-1], path[1:]):
            self._line(scn, a, b, 0.004, [0.9, 0.45, 0.1, 0.8])
        if overlay is not None:
            ts = np.arange(0.0, overlay["t_land"] + 1e-9, spec.dt)
            path = [overlay["ball_at"](t) for t in ts]
            for a, b in zip(path[:-1], path[1:]):
                self._line(scn, a, b, 0.003, [0.1, 0.3, 0.95, 0.9])
            if np.isfinite(overlay["landing_x"]):
                self._add(scn, mj.mjtGeom.mjGEOM_BOX, [0.006, 0.05, 0.03],
                          [overlay["landing_x"], 0.0, 0.03], [0.1, 0.3, 0.95, 1.0])
        self._markers(scn, throw["landing_x"], target)
        return self.renderer.render().copy()


# ------------------------------------------------------------------------ output
def label(img, lines):
    """Draw text lines in the top-left corner (PIL), returns a new array."""
    from PIL import Image, ImageDraw, ImageFont

    im = Image.fromarray(img)
    dr = ImageDraw.Draw(im)
    try:
        font = ImageFont.load_default(size=22)
    except TypeError:  # old Pillow
        font = ImageFont.load_default()
    y = 10
    for line in lines:
        dr.text((12, y), line, fill=(20, 20, 20), font=font)
        y += 26
    return np.asarray(im)


def _caption(throw, target):
    x = throw["landing_x"]
    s = f"{throw['backend']}: landing {x:.3f} m" if np.isfinite(x) else f"{throw['backend']}: no throw"
    if target is not None and np.isfinite(target):
        s += f"  (target {target:.3f} m)"
    return s


def render(path_in, out, index: int | None = None, backend: str = "both", near: float | None = None,
           situation=None, spec: TaskSpec = DEFAULT_SPEC, width=WIDTH, height=HEIGHT,
           robot: str = "ideal") -> dict:
    """Render motion `index` (or the one landing nearest `near` m) of a MOTIONS file to `out`.

    Args: out: FILE.png (snapshot sheet), FILE.mp4 or FILE.gif (real-time video);
    backend: 'analytic', 'mujoco' or 'both' (side by side); situation: optional walls /
    floor limit, boxes, basket and ceiling (see :class:`throwing.situation.Situation`), drawn in
    the scene; MuJoCo's ball collides with the solids. Returns a summary dict.
    """

    out = Path(out)
    ext = out.suffix.lower()
    if ext not in FORMATS:
        raise UserError(f"output {out} must end in {', '.join(FORMATS)}")
    if backend not in ("analytic", "mujoco", "both"):
        raise UserError(f"unknown backend '{backend}' (analytic, mujoco or both)")
    fileio.check_output(out, inputs=[path_in])
    th, w, index, target = pick_motion(path_in, index, near, spec)
    backends = ["analytic", "mujoco"] if backend == "both" else [backend]
    throws = [throw_of(th, w, b, spec, robot, situation) for b in backends]
    with Scene(spec, situation, width, height) as sc:
        if ext == ".png":
            panes = [label(sc.sheet(t, target), [_caption(t, target)]) for t in throws]
            img = np.concatenate(panes, axis=1)
            write_png(out, img)
            frames = 1
        else:
            t_end = max(t["t_end"] for t in throws)
            plays = [replay(tr, FPS, t_end) for tr in throws]
            frames = []
            for j, t in enumerate(plays[0]["times"]):
                panes = []
                for tr, r in zip(throws, plays):
                    landed = bool(r["landed"][j])
                    img = sc.frame(r["q"][j], r["ball"][j], r["ball"][:j + 1],
                                   tr["landing_x"] if landed else np.nan, target)
                    lines = [f"t = {t:5.2f} s", _caption(tr, target) if landed else tr["backend"]]
                    panes.append(label(img, lines))
                frames.append(np.concatenate(panes, axis=1))
            _write_video(out, frames)
            frames = len(frames)
    return {"out": str(out), "index": index, "backend": backend, "frames": frames,
            "landing_x": {t["backend"]: (t["landing_x"] if np.isfinite(t["landing_x"]) else None)
                          for t in throws},
            "target": target}


def pick_motion(path_in, index: int | None = None, near: float | None = None, spec: TaskSpec = DEFAULT_SPEC):
    """Motion `index` (default 0) of a MOTIONS file, or the one landing nearest `near` [m] by its
    landing_x, else its target, else the analytic landing. Returns (theta_init (3,), weights (3, J),
    index, target [m] or None); UserError for a bad file or index."""
    th, w, data = fileio.load_motions(path_in, spec)
    n = len(th)
    if n == 0:
        raise UserError(f"motions file {path_in} holds no motions")
    where = f"motions file {path_in}"
    tg = fileio.array(data, "target", where, finite=False, required=False)
    if tg is not None and (tg.shape[:1] != (n,) or tg.ndim > 2 or tg.size < n):
        raise UserError(f"{where}: 'target' must have shape ({n},) or ({n}, 1), got {tg.shape}")
    if near is not None:
        near = check_number(near, "--near")
        key = "landing_x" if "landing_x" in data else "target"
        ref = fileio.array(data, key, where, finite=False, required=False)
        if ref is None:
            from . import analytic

            ref = analytic.simulate(th, w, spec)["landing_x"]
        elif ref.shape[:1] != (n,) or ref.ndim > 2:
            raise UserError(f"{where}: '{key}' must have shape ({n},), got {ref.shape}")
        ref = np.asarray(ref, dtype=float).reshape(n, -1)[:, 0]
        if len(ref) != n or not np.isfinite(ref).any():
            raise UserError(f"motions file {path_in}: no landing distances to choose from")
        index = int(np.nanargmin(np.abs(ref - near)))
    if index is None:
        index = 0
    if not -n <= index < n:
        raise UserError(f"index {index} is out of range: {path_in} holds {n} motions (0..{n - 1}, or -{n}..-1 "
                        "counted from the end)")
    index %= n
    target = None
    if tg is not None:
        target = float(tg.reshape(n, -1)[index, 0])
        if not np.isfinite(target):
            target = None
    return th[index], w[index], index, target


def write_png(out, img):
    """Write the image (H, W, 3) uint8 to `out` as PNG: encoded in memory, then written atomically
    (:func:`throwing.fileio.write_bytes`: a write error is one line and the old file stays)."""
    import imageio.v3 as iio

    fileio.write_bytes(out, iio.imwrite("<bytes>", img, extension=".png"), suffix=".png")


def _write_video(out, frames):
    """Write the frames to `out` (.mp4 or .gif) atomically: a GIF is encoded in memory and written
    by :func:`throwing.fileio.write_bytes`; an MP4 is encoded by ffmpeg into the temporary file
    (:func:`_encode_mp4`, its exit status checked). Either way the file is moved into place only
    when complete; a write error is a one-line UserError and the old file stays."""
    ext = Path(out).suffix.lower()
    if ext == ".gif":
        import imageio.v2 as iio2

        data = iio2.mimwrite("<bytes>", frames, format="GIF", duration=1000.0 / FPS, loop=0)
        fileio.write_bytes(out, data, suffix=ext)
    else:
        fileio.atomic_write(out, lambda tmp: _encode_mp4(tmp, frames, out), suffix=ext)


#: H.264 quality of the videos: ffmpeg's -crf (imageio's quality 7 of 10, what they were written with).
MP4_CRF = 15


def _ffmpeg_failure(returncode, log) -> str:
    """Why ffmpeg failed, in a few words: the signal that killed it or its last line of errors."""
    import signal

    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        if name == "SIGXFSZ":
            return "the file size limit (ulimit -f) was reached"
        return f"ffmpeg was killed by {name}"
    try:  # `log`: the file ffmpeg's stderr went to
        log.seek(max(0, os.fstat(log.fileno()).st_size - 4096))
        lines = [ln.strip() for ln in log.read().decode(errors="replace").splitlines() if ln.strip()]
    except OSError:
        lines = []
    last = lines[-1][:200] if lines else ""
    return f"ffmpeg exited with status {returncode}" + (f": {last}" if last else "")


def _encode_mp4(path, frames, shown):
    """Encode the frames (H, W, 3) uint8 as H.264 into the file `path` by piping them to imageio's
    ffmpeg (the command imageio's writer runs), and check that ffmpeg succeeded: imageio's writer
    ignores ffmpeg's exit status, so a full disk or a file-size limit left a truncated video.
    `shown`: the output's name in the error."""
    import subprocess
    import tempfile

    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as e:
        raise UserError(f"cannot write {shown}: ffmpeg is not available ({str(e).splitlines()[0] if str(e) else e})"
                        ) from None
    h, w = frames[0].shape[:2]
    cmd = [exe, "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{w}x{h}", "-pix_fmt", "rgb24",
           "-r", str(FPS), "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", str(MP4_CRF)]
    if w % 8 or h % 8:  # as imageio's writer (macro_block_size=8): pad the size up to a multiple of 8
        cmd += ["-vf", f"scale={-(-w // 8) * 8}:{-(-h // 8) * 8}"]
    cmd += ["-v", "error", str(path)]
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log)
        try:
            try:
                for f in frames:
                    proc.stdin.write(np.ascontiguousarray(f, dtype=np.uint8).tobytes())
                proc.stdin.close()
            except BrokenPipeError:  # ffmpeg stopped reading: it failed; its status says why
                pass
            returncode = proc.wait()
        finally:
            if proc.poll() is None:  # an interrupt while it runs: stop it (the temporary file is removed)
                proc.kill()
                proc.wait()
            with contextlib.suppress(OSError):
                proc.stdin.close()
        if returncode != 0:
            raise UserError(f"cannot write {shown}: {_ffmpeg_failure(returncode, log)}")
    if os.path.getsize(path) == 0:
        raise UserError(f"cannot write {shown}: ffmpeg wrote an empty file")


# ------------------------------------------------------------------------ the situation shown
def situation_of_args(args):
    """The situation to draw for `args` (a request of ``render`` or ``view``:
    :class:`app.commands.render.ShownMotion`): --situation, else the one a search stored in the
    file (its walls, floor limit and solids), then any --behind-x-min / --front-x-max /
    --floor-min-height over it (None: nothing to draw)."""
    keys = ("behind_x_min", "front_x_max", "floor_min_height")
    stored_keys = keys + ("box", "ceiling_z", "basket")
    if args.situation:
        sit = load_situation(args.situation)
    else:
        meta = fileio.load_npz(args.motions, "motions file").get("meta", {})
        stored = meta.get("situation")
        where = f"{args.motions}: the stored situation"
        if stored is not None and not isinstance(stored, dict):
            raise UserError(f"{where} must be a table of keys, got {type(stored).__name__}")
        sit = (from_dict({k: stored[k] for k in stored_keys if stored.get(k) not in (None, [])}, where=where)
               if stored else Situation())
    flags = {k: getattr(args, k) for k in keys if getattr(args, k) is not None}
    if flags:  # through from_dict: the same checks as a file (walls crossing, ...)
        d = {k: v for k, v in sit.to_dict().items() if v is not None}
        sit = from_dict({**d, **flags}, where="the situation with the --behind-x-min / --front-x-max / "
                                              "--floor-min-height flags")
    return sit if sit.has_geometry() else None
