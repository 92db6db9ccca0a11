"""The scene's geometry in one place: the arm's collision shapes, the situation's solids, the
distances between them and the ball's flight.

Everything that asks "does the arm or the ball touch something" reads this module: the objective's
clutter terms (:mod:`throwing.objective`), the MuJoCo scene's geoms (:mod:`throwing.model`), the
MuJoCo backend's look-ahead, the renderer, the environments and the batteries.

The same functions run on numpy arrays and on torch tensors (:func:`ops_for` picks the array
namespace), so the torch terms that gradient search differentiates are the numpy terms, not a copy
(``tests/test_geometry.py`` checks both on the same motions).

Shapes. A capsule is a segment a-b [m] (x, z on axis -2 or as separate arrays) with a radius; a
box is (x0, x1, z0, z1) [m]. Distances are *signed*: negative inside a box (minus the depth). A
shape of radius r penetrates a box by ``relu(r - signed distance)``: 0 exactly when it is clear.
"""

from __future__ import annotations

import math

import numpy as np

from .spec import DEFAULT_SPEC, TaskSpec

__all__ = ["FLIGHT_DT", "CEILING_THICKNESS", "SCENE_X", "bowl_segments", "bowl_half_width", "bowl_extent",
           "bowl_euler", "tip_reach", "arm_capsules", "joint_points", "point_box_distance", "segment_box_distance", "segment_distance",
           "solid_boxes", "basket_walls", "basket_inside", "ceiling_box", "arm_box_penetration",
           "arm_ceiling_excess", "arm_can_reach", "flight_box_penetration", "flight_apex", "ops_for",
           "capsule_ends", "capsule_reach", "capsule_box_penetration", "flight_box_penetration_numpy"]

#: Time step of the ball's flight samples for the box terms [s] (the issue asks for 1 ms or finer).
FLIGHT_DT = 0.001
#: Thickness of the slab that stands for a ceiling in MuJoCo and in drawings [m].
CEILING_THICKNESS = 0.05
#: x extent of ceilings and floors in the scene [m] (from behind the arm to beyond the targets).
SCENE_X = (-1.0, 2.5)
#: Squared-length floor inside the square roots: keeps torch's gradients finite at zero distance
#: (its effect on a distance is below 1e-9 m).
_TINY = 1e-18
#: Stands for +-infinity in the slab clipping (finite, so that torch's gradients stay finite).
_BIG = 1e9
#: Elements per block of the numpy-only exact measures (:func:`capsule_box_penetration`): a block's
#: temporaries stay in the core's cache, which makes the same arithmetic 2-3x faster than on whole arrays.
_BLOCK = 16384


# ---------------------------------------------------------------------------- array namespaces
class _NumpyOps:
    where = staticmethod(np.where)
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    sqrt = staticmethod(np.sqrt)
    abs = staticmethod(np.abs)

    @staticmethod
    def clip(x, lo, hi):
        return np.clip(x, lo, hi)

    @staticmethod
    def relu(x):
        return np.maximum(x, 0.0)


class _TorchOps:
    @staticmethod
    def _t(x, like):
        import torch

        return x if isinstance(x, torch.Tensor) else torch.as_tensor(x, dtype=like.dtype, device=like.device)

    @staticmethod
    def where(c, a, b):
        import torch

        if not isinstance(a, torch.Tensor) and not isinstance(b, torch.Tensor):
            return torch.where(c, a, b)  # python scalars: the default float dtype, promoted later
        like = a if isinstance(a, torch.Tensor) else b
        return torch.where(c, _TorchOps._t(a, like), _TorchOps._t(b, like))

    @staticmethod
    def maximum(a, b):
        import torch

        like = a if isinstance(a, torch.Tensor) else b
        return torch.maximum(_TorchOps._t(a, like), _TorchOps._t(b, like))

    @staticmethod
    def minimum(a, b):
        import torch

        like = a if isinstance(a, torch.Tensor) else b
        return torch.minimum(_TorchOps._t(a, like), _TorchOps._t(b, like))

    @staticmethod
    def sqrt(x):
        import torch

        return torch.sqrt(x)

    @staticmethod
    def abs(x):
        return x.abs()

    @staticmethod
    def clip(x, lo, hi):
        import torch

        if isinstance(lo, torch.Tensor) or isinstance(hi, torch.Tensor):
            return torch.minimum(torch.maximum(x, _TorchOps._t(lo, x)), _TorchOps._t(hi, x))
        return x.clamp(lo, hi)

    @staticmethod
    def relu(x):
        return x.clamp(min=0.0)


def ops_for(*arrays):
    """The array namespace of `arrays`: torch's where any is a tensor, else numpy's."""
    for a in arrays:
        if type(a).__module__.startswith("torch"):
            return _TorchOps
    return _NumpyOps


def _norm(dx, dz, xp):
    return xp.sqrt(dx * dx + dz * dz + _TINY)


# ---------------------------------------------------------------------------- the bowl
def bowl_segments(spec: TaskSpec = DEFAULT_SPEC):
    """Box segments of the bowl in the bowl frame (local +z = opening normal n_e).

    The half circle below the opening is split into ``bowl_segments`` equal arcs; each
    box's inner face is tangent to the circle of radius ``bowl_radius`` at the arc's
    middle, so the inner faces form a regular polygon whose normals point at its centre.
    The circle's centre sits (bowl_radius - ball_radius) above the tip along n_e, so a
    seated ball's centre is exactly the tip (the analytic mass point).
    Returns a list of (pos (3,), euler_y [rad], half_size (3,)).
    """
    m = spec.bowl_segments
    r_in, t = spec.bowl_radius, spec.bowl_wall
    arc = 2 * spec.bowl_arc / m
    half_chord = (r_in + t) * math.tan(arc / 2)  # covers the outer corners, no gaps
    out = []
    for i in range(m):
        g = -spec.bowl_arc + (i + 0.5) * arc  # from -bowl_arc to +bowl_arc around -z
        u = (math.sin(g), 0.0, -math.cos(g))
        d = r_in + t / 2
        pos = (d * u[0], 0.0, d * u[2] + r_in - spec.ball_radius)
        # A rotation about +y by b maps local z to (sin b, 0, cos b) = u  ->  b = pi - g.
        out.append((pos, math.pi - g, (half_chord, bowl_half_width(spec), t / 2)))
    return out


def bowl_half_width(spec: TaskSpec = DEFAULT_SPEC) -> float:
    """Half-width of the bowl's rim across the plane (y) [m]: round when seen from above."""
    return (spec.bowl_radius + spec.bowl_wall) * math.sin(spec.bowl_arc)


def bowl_extent(spec: TaskSpec = DEFAULT_SPEC) -> float:
    """Largest distance of a bowl-segment corner from the tip in the x-z plane [m]."""
    best = 0.0
    for (px, _, pz), b, (hx, _, hz) in bowl_segments(spec):
        c, s = math.cos(b), math.sin(b)
        for sx in (-hx, hx):
            for sz in (-hz, hz):
                # Rotation about +y by b: (x, z) -> (x c + z s, -x s + z c).
                best = max(best, math.hypot(px + sx * c + sz * s, pz - sx * s + sz * c))
    return best


def tip_reach(spec: TaskSpec = DEFAULT_SPEC) -> float:
    """How far any collision shape of the arm's last link reaches from the tip [m]: the bowl's
    corners, and link 3's capsule, which ends under the bowl (:func:`arm_capsules`), with its radius."""
    d3 = spec.ball_radius + spec.bowl_wall + spec.link_radius
    return max(bowl_extent(spec), d3 + spec.link_radius)


def bowl_euler(spec: TaskSpec = DEFAULT_SPEC) -> float:
    """Rotation about +y of the bowl frame in link 3's frame so that local +z is n_e [rad].

    In link 3's frame n_e = (cos o, 0, sin o) with o = bowl_normal_offset (the hinge axis is
    -y, so CCW in the x-z plane is a negative rotation about +y): b = pi / 2 - o.
    """
    return math.pi / 2 - spec.bowl_normal_offset


# ---------------------------------------------------------------------------- the arm
def arm_capsules(q, qd=None, spec: TaskSpec = DEFAULT_SPEC):
    """The arm's collision geometry in the x-z plane as G = 3 + bowl_segments capsules, exactly the
    MuJoCo model's collision geoms (links 1-3, link 3 ending under the bowl; the bowl's boxes as
    capsules of half their wall thickness along their mid-lines).

    Args: q: (N, 3, S) joint angles [rad] (numpy or torch); qd: (N, 3, S) joint velocities or None.
    Returns: (a (N, G, 2, S), b (N, G, 2, S), radius (G,) numpy, speed (N, G, S) or None): the
    capsules from a to b and, with qd, a bound on the speed of their points [m/s].
    """
    xp = ops_for(q)
    L = spec.link_lengths
    ang = q.cumsum(1) if xp is _TorchOps else np.cumsum(q, axis=1)
    if xp is _TorchOps:
        import torch

        cos, sin, stack = torch.cos, torch.sin, lambda v, d: torch.stack(v, dim=d)
    else:
        cos, sin, stack = np.cos, np.sin, lambda v, d: np.stack(v, axis=d)
    c, s = cos(ang), sin(ang)
    sh = 0.0 * q[:, 0]
    ex, ez = sh + L[0] * c[:, 0], sh + spec.shoulder_height + L[0] * s[:, 0]
    wx, wz = ex + L[1] * c[:, 1], ez + L[1] * s[:, 1]
    tx, tz = wx + L[2] * c[:, 2], wz + L[2] * s[:, 2]
    psi = ang[:, 2] + spec.bowl_normal_offset
    nx, nz = cos(psi), sin(psi)
    bxa = ang[:, 2] - bowl_euler(spec)  # the bowl frame's x axis angle
    bx_x, bx_z = cos(bxa), sin(bxa)
    d3 = spec.ball_radius + spec.bowl_wall + spec.link_radius
    A = [(sh, sh + spec.shoulder_height), (ex, ez), (wx, wz)]
    B = [(ex, ez), (wx, wz), (tx - d3 * nx, tz - d3 * nz)]
    rad = [spec.link_radius] * 3
    for (px, _, pz), b, (hx, _, hz) in bowl_segments(spec):
        # Box mid-line in the bowl frame (rotation about +y by b maps local x to (cos b, -sin b)).
        ends = []
        for sgn in (-1.0, 1.0):
            lx, lz = px + sgn * hx * math.cos(b), pz - sgn * hx * math.sin(b)
            ends.append((tx + lx * bx_x + lz * nx, tz + lx * bx_z + lz * nz))
        A.append(ends[0])
        B.append(ends[1])
        rad.append(hz)
    a = stack([stack(list(p), 1) for p in A], 1)
    bb = stack([stack(list(p), 1) for p in B], 1)
    speed = None
    if qd is not None:
        w = qd.cumsum(1) if xp is _TorchOps else np.cumsum(qd, axis=1)
        v_e = xp.abs(w[:, 0]) * L[0]
        v_w = v_e + xp.abs(w[:, 1]) * L[1]
        v_t = v_w + xp.abs(w[:, 2]) * L[2]
        v_b = v_t + xp.abs(w[:, 2]) * bowl_extent(spec)
        speed = stack([v_e, v_w, v_t] + [v_b] * (len(rad) - 3), 1)
    return a, bb, np.array(rad), speed


def capsule_ends(q0, q1, q2, spec: TaskSpec = DEFAULT_SPEC, x: bool = True):
    """:func:`arm_capsules` of single poses, numpy only, one contiguous row per capsule (the screened
    clutter terms measure poses picked from many motions, where the stacked (N, G, 2, S) layout
    costs more than the arithmetic).

    Args: q0, q1, q2: (M,) the joint angles of M poses [rad]; x: False for the heights only (what
    the ceiling needs: half the cosines and sines, which are most of the cost). Returns: (ax, az,
    bx, bz) each (G, M) (ax, bx None without x) and radius (G,): the capsules of
    ``arm_capsules(q[:, :, None])``, by the same arithmetic, so the same values to the last bit (a
    term summed from many capsules would otherwise move by many roundings of the coordinates, more
    than the terms' own rounding).
    """
    L = spec.link_lengths
    a0 = q0
    a1 = a0 + q1
    a2 = a1 + q2  # np.cumsum's sums, in its order
    psi = a2 + spec.bowl_normal_offset  # the opening normal n_e's angle
    bxa = a2 - bowl_euler(spec)  # the bowl frame's x axis angle
    d3 = spec.ball_radius + spec.bowl_wall + spec.link_radius
    bowl = []  # each bowl segment's mid-line ends (lx, lz) in the bowl frame, and its radius
    for (px, _, pz), b, (hx, _, hz) in bowl_segments(spec):
        bowl.append([(px + sgn * hx * math.cos(b), pz - sgn * hx * math.sin(b)) for sgn in (-1.0, 1.0)] + [hz])
    g = 3 + len(bowl)
    out = []
    for trig, base in (((np.cos, 0.0),) if x else ()) + ((np.sin, spec.shoulder_height),):
        # x from the cosines, z from the sines (and the shoulder's height): the same expressions
        start, end = np.empty((g, len(a0))), np.empty((g, len(a0)))
        e = base + L[0] * trig(a0) if base else L[0] * trig(a0)
        w = e + L[1] * trig(a1)
        t = w + L[2] * trig(a2)
        n_e, b_x = trig(psi), trig(bxa)
        start[0], end[0] = base, e
        start[1], end[1] = e, w
        start[2], end[2] = w, t - d3 * n_e
        for k, ((lx0, lz0), (lx1, lz1), _) in enumerate(bowl, start=3):
            start[k], end[k] = t + lx0 * b_x + lz0 * n_e, t + lx1 * b_x + lz1 * n_e
        out += [start, end]
    rad = np.array([spec.link_radius] * 3 + [hz for _, _, hz in bowl])
    if not x:
        return None, out[0], None, out[1], rad
    return out[0], out[2], out[1], out[3], rad


def capsule_reach(spec: TaskSpec = DEFAULT_SPEC):
    """How far the capsules of :func:`arm_capsules` reach beyond the arm's joint segments [m], for
    bounding tests, as (link 1, link 2, link 3, bowl): links 1 and 2 (shoulder to elbow, elbow to
    wrist) by their radius; link 3 (wrist to tip) by its radius and its end's inset under the bowl;
    the bowl's capsules from the tip. Every capsule of a group lies within its reach of its segment."""
    d3 = spec.ball_radius + spec.bowl_wall + spec.link_radius
    bowl = 0.0
    for (px, _, pz), b, (hx, _, hz) in bowl_segments(spec):
        for sgn in (-1.0, 1.0):  # the mid-line's ends in the bowl frame, whose origin is the tip
            bowl = max(bowl, math.hypot(px + sgn * hx * math.cos(b), pz - sgn * hx * math.sin(b)) + hz)
    return spec.link_radius, spec.link_radius, d3 + spec.link_radius, bowl


def joint_points(q, spec: TaskSpec = DEFAULT_SPEC):
    """Elbow, wrist and tip positions (N, 3, 2, S) [m] of joint angles q (N, 3, S), numpy or torch
    (:func:`throwing.kinematics.points`, whose numpy code it equals)."""
    xp = ops_for(q)
    if xp is _NumpyOps:
        from . import kinematics

        return kinematics.points(q, spec)
    import torch

    a = q.cumsum(1)
    L = xp._t(spec.array("link_lengths").reshape(1, 3, 1), q)
    dx = (L * torch.cos(a)).cumsum(1)
    dz = (L * torch.sin(a)).cumsum(1) + spec.shoulder_height
    return torch.stack([dx, dz], 2)


# ---------------------------------------------------------------------------- distances
def segment_distance(px, pz, ax, az, bx, bz):
    """Distance from points p to segments a-b [m], all broadcast together (numpy or torch)."""
    xp = ops_for(px, ax, bx)
    dx, dz = bx - ax, bz - az
    L2 = dx * dx + dz * dz
    u = xp.clip(((px - ax) * dx + (pz - az) * dz) / xp.maximum(L2, 1e-12), 0.0, 1.0)
    return _norm(px - ax - u * dx, pz - az - u * dz, xp)


def point_box_distance(px, pz, box):
    """Signed distance [m] from points to a box (x0, x1, z0, z1): negative inside (minus the depth)."""
    x0, x1, z0, z1 = box
    xp = ops_for(px, pz, x0)
    dx = xp.maximum(x0 - px, px - x1)
    dz = xp.maximum(z0 - pz, pz - z1)
    outside = xp.where((dx > 0) | (dz > 0), _norm(xp.relu(dx), xp.relu(dz), xp), 0.0 * dx)
    return outside + xp.minimum(xp.maximum(dx, dz), 0.0)


def _slab(a, d, lo, hi, xp):
    """Parameter interval [t_lo, t_hi] where a + t d lies in [lo, hi] (empty: t_lo > t_hi)."""
    flat = xp.abs(d) < 1e-12
    safe = xp.where(flat, 1.0, d)
    t1, t2 = (lo - a) / safe, (hi - a) / safe
    inside = (a >= lo) & (a <= hi)
    t_lo = xp.where(flat, xp.where(inside, -_BIG, _BIG), xp.minimum(t1, t2))
    t_hi = xp.where(flat, xp.where(inside, _BIG, -_BIG), xp.maximum(t1, t2))
    return t_lo, t_hi


def segment_box_distance(ax, az, bx, bz, box):
    """Signed distance [m] from segments a-b to a box (x0, x1, z0, z1), broadcast (numpy or torch).

    Exact where they are disjoint: the least of the end points' distances to the box and the box
    corners' distances to the segment (the closest pair of two disjoint convex polygons has a vertex
    of one of them). Where the segment crosses the box it is minus the depth of the deepest of its
    end points and the middle of the part inside (<= 0; 0 where it only touches), a graded
    measure that grows continuously from the touching contact.
    """
    x0, x1, z0, z1 = box
    xp = ops_for(ax, bx)
    d = xp.minimum(point_box_distance(ax, az, box), point_box_distance(bx, bz, box))
    for cx, cz in ((x0, z0), (x0, z1), (x1, z0), (x1, z1)):
        d = xp.minimum(d, segment_distance(cx, cz, ax, az, bx, bz))
    dx, dz = bx - ax, bz - az
    tx0, tx1 = _slab(ax, dx, x0, x1, xp)
    tz0, tz1 = _slab(az, dz, z0, z1, xp)
    t0 = xp.maximum(xp.maximum(tx0, tz0), 0.0)
    t1 = xp.minimum(xp.minimum(tx1, tz1), 1.0)
    hit = t0 <= t1
    tm = xp.clip(0.5 * (t0 + t1), 0.0, 1.0)
    inner = point_box_distance(ax + tm * dx, az + tm * dz, box)
    inner = xp.minimum(xp.minimum(inner, d), 0.0)
    return xp.where(hit, inner, d)


def _box_distance_from_offsets(ex0, ex1, ez0, ez1):
    """:func:`point_box_distance` of points p from (x0 - px, x1 - px, z0 - pz, z1 - pz), numpy, by
    the same arithmetic (of its ``outside + min(max(dx, dz), 0)`` one term is 0, so the sum is the
    other exactly)."""
    dx = np.maximum(ex0, -ex1)
    dz = np.maximum(ez0, -ez1)
    m = np.maximum(dx, dz)
    np.maximum(dx, 0.0, out=dx)
    np.maximum(dz, 0.0, out=dz)
    dx *= dx
    dz *= dz
    dx += dz
    dx += _TINY
    np.sqrt(dx, out=dx)
    return np.where(m > 0, dx, m)


def _slab_numpy(e0, e1, d, inside):
    """:func:`_slab` from (lo - a, hi - a), numpy, where `inside` says lo <= a <= hi."""
    flat = np.abs(d) < 1e-12
    safe = np.where(flat, 1.0, d)
    t1, t2 = e0 / safe, e1 / safe
    t_lo, t_hi = np.minimum(t1, t2), np.maximum(t1, t2)
    if flat.any():
        t_lo[flat] = np.where(inside[flat], -_BIG, _BIG)
        t_hi[flat] = np.where(inside[flat], _BIG, -_BIG)
    return t_lo, t_hi


def _segment_box_distance_numpy(ax, az, bx, bz, box):
    """:func:`segment_box_distance` of 1-d numpy arrays, the same values bit for bit, in about half
    the operations: the offsets to the box's sides are shared by the end points, the corners and the
    slabs, and each of its two cases is measured only where it applies (the corners cannot be the
    least where the segment crosses the box: they are >= 0 there and the result is <= 0; the middle
    of the inner part counts only where it crosses)."""
    x0, x1, z0, z1 = box
    ex0, ex1, ez0, ez1 = x0 - ax, x1 - ax, z0 - az, z1 - az
    dx, dz = bx - ax, bz - az
    d = _box_distance_from_offsets(ex0, ex1, ez0, ez1)
    np.minimum(d, _box_distance_from_offsets(x0 - bx, x1 - bx, z0 - bz, z1 - bz), out=d)
    t0, t1 = _slab_numpy(ex0, ex1, dx, (ax >= x0) & (ax <= x1))
    tz0, tz1 = _slab_numpy(ez0, ez1, dz, (az >= z0) & (az <= z1))
    np.maximum(t0, tz0, out=t0)
    np.maximum(t0, 0.0, out=t0)
    np.minimum(t1, tz1, out=t1)
    np.minimum(t1, 1.0, out=t1)
    hit = t0 <= t1
    out = d.copy()
    h = np.flatnonzero(hit)
    if len(h):
        tm = 0.5 * (t0[h] + t1[h])
        np.clip(tm, 0.0, 1.0, out=tm)
        px, pz = ax[h] + tm * dx[h], az[h] + tm * dz[h]
        inner = _box_distance_from_offsets(x0 - px, x1 - px, z0 - pz, z1 - pz)
        np.minimum(inner, d[h], out=inner)
        np.minimum(inner, 0.0, out=inner)
        out[h] = inner
    o = np.flatnonzero(~hit)
    if len(o):
        # the corners' distances to the segment (:func:`segment_distance`, its arithmetic)
        sx, sz = dx[o], dz[o]
        L2 = np.maximum(sx * sx + sz * sz, 1e-12)
        cx, cz = (ex0[o], ex1[o]), (ez0[o], ez1[o])
        px, pz = (cx[0] * sx, cx[1] * sx), (cz[0] * sz, cz[1] * sz)
        best = out[o]
        for a in (0, 1):
            for b in (0, 1):
                u = px[a] + pz[b]
                u /= L2
                np.clip(u, 0.0, 1.0, out=u)
                vx, vz = cx[a] - u * sx, cz[b] - u * sz
                vx *= vx
                vz *= vz
                vx += vz
                vx += _TINY
                np.sqrt(vx, out=vx)
                np.minimum(best, vx, out=best)
        out[o] = best
    return out


# ---------------------------------------------------------------------------- the situation's solids
def basket_walls(basket, spec: TaskSpec = DEFAULT_SPEC):
    """The basket's two walls as boxes [(x0, x1, z0, z1)] (near, far), ``basket_wall`` thick."""
    h = spec.basket_wall / 2
    return [(basket.x0 - h, basket.x0 + h, 0.0, basket.height), (basket.x1 - h, basket.x1 + h, 0.0, basket.height)]


def basket_inside(basket, spec: TaskSpec = DEFAULT_SPEC):
    """The landing x range [m] where the ball lies between the walls without touching them."""
    h = spec.basket_wall / 2 + spec.ball_radius
    return basket.x0 + h, basket.x1 - h


def solid_boxes(situation, spec: TaskSpec = DEFAULT_SPEC, basket: bool = True):
    """The situation's solids as boxes [(x0, x1, z0, z1)]: its ``[[box]]`` in order, then (with
    `basket`) the basket's walls. The ceiling is not among them (:func:`ceiling_box`)."""
    if situation is None:
        return []
    out = [b.as_tuple() for b in situation.box]
    if basket and situation.basket is not None:
        out += basket_walls(situation.basket, spec)
    return out


def ceiling_box(ceiling_z: float):
    """The slab that stands for a ceiling in MuJoCo and in drawings: (x0, x1, z0, z1) [m]."""
    return (SCENE_X[0], SCENE_X[1], float(ceiling_z), float(ceiling_z) + CEILING_THICKNESS)


# ---------------------------------------------------------------------------- penetration terms
def arm_box_penetration(a, b, radius, boxes):
    """Sum over capsules and boxes of relu(radius - signed distance), per sample: (N, S).

    Args: a, b: (N, G, 2, S) capsules (:func:`arm_capsules`); radius (G,); boxes [(x0, x1, z0, z1)].
    Numpy callers with many samples should use :func:`throwing.objective` (it screens first).
    """
    xp = ops_for(a)
    r = radius.reshape(1, -1, 1)
    if xp is _TorchOps:
        r = xp._t(r, a)
    total = 0.0 * a[:, 0, 0]
    for box in boxes:
        d = segment_box_distance(a[:, :, 0], a[:, :, 1], b[:, :, 0], b[:, :, 1], box)
        total = total + xp.relu(r - d).sum(1)
    return total


def capsule_box_penetration(ax, az, bx, bz, radius, box):
    """relu(radius - signed distance) of capsules to `box`, numpy only: ax, az, bx, bz, radius 1-d
    arrays of one length (each capsule its own radius). The terms of :func:`arm_box_penetration`,
    the same values, measured block by block (:data:`_BLOCK`) for the screened clutter terms."""
    out = np.empty(len(ax))
    for s in range(0, len(ax), _BLOCK):
        e = slice(s, s + _BLOCK)
        d = _segment_box_distance_numpy(ax[e], az[e], bx[e], bz[e], box)
        np.subtract(radius[e], d, out=d)
        np.maximum(d, 0.0, out=out[e])
    return out


def arm_ceiling_excess(a, b, radius, ceiling_z):
    """Sum over capsules of how far each rises above the ceiling, per sample: (N, S) [m]."""
    xp = ops_for(a)
    r = radius.reshape(1, -1, 1)
    if xp is _TorchOps:
        r = xp._t(r, a)
    top = xp.maximum(a[:, :, 1], b[:, :, 1]) + r
    return xp.relu(top - ceiling_z).sum(1)


def flight_apex(p0, v0, flight_time, gravity):
    """Highest centre height of the ball on its parabola within [0, flight_time], (N,) [m]."""
    xp = ops_for(p0, v0)
    t = xp.clip(v0[:, 1] / gravity, 0.0, xp.maximum(flight_time, 0.0))
    return p0[:, 1] + v0[:, 1] * t - 0.5 * gravity * t * t


def _below(p0, v0, ta, tb, h, gravity, xp):
    """[ta, tb] trimmed to where the parabola z(t) = z0 + vz t - g t^2 / 2 is at or below h, where
    that part is one interval (else [ta, tb] as it is): the samples above h touch nothing, so the
    trimmed window only places the samples where the ball can touch."""
    z0, vz = p0[:, 1], v0[:, 1]
    disc = vz * vz - 2.0 * gravity * (h - z0)  # z(t) = h has real roots where >= 0
    root = xp.sqrt(xp.maximum(disc, 0.0) + _TINY)
    t_up, t_down = (vz - root) / gravity, (vz + root) / gravity
    never_above = disc <= 0  # the apex is at or below h: every t qualifies
    # after the ascending root only: [max(ta, t_down), tb]; before the descending one: [ta, min(tb, t_up)]
    late = ta >= t_up
    early = tb <= t_down
    ta2 = xp.where(never_above | ~late, ta, xp.maximum(ta, t_down))
    tb2 = xp.where(never_above | late | ~early, tb, xp.minimum(tb, t_up))
    return ta2, tb2


def flight_box_penetration(p0, v0, flight_time, box, radius, gravity, n_samples=None):
    """Sum of the ball's penetration into `box` over its flight sampled every :data:`FLIGHT_DT` (from
    where its x first comes within `radius` of the box to where it leaves, and at that end), (N,)
    [m]. At a sample where the ball touches the box by a depth p = relu(radius - signed distance) > 0
    it counts p plus min(p / radius, 1) times the height it lacks to pass over the box (or, for a box
    off the floor, to pass under it, whichever is less); elsewhere 0. Exactly 0 where the flight is
    clear, and continuous.

    Args: p0, v0: (N, 2) release position and velocity; flight_time (N,) [s] (NaN or <= 0: no
    flight); box (x0, x1, z0, z1); n_samples: the number of samples per throw (default: enough
    for the longest window in the batch; every throw's own samples are the same whatever the batch).
    Numpy callers should screen first (:func:`throwing.objective.ball_terms` does).
    """
    xp = ops_for(p0, v0)
    x0, x1, z0, z1 = box
    tf = xp.where(flight_time == flight_time, flight_time, 0.0)  # NaN -> no flight
    tf = xp.maximum(tf, 0.0)
    ta, tb = _slab(p0[:, 0], v0[:, 0], x0 - radius, x1 + radius, xp)
    ta, tb = xp.maximum(ta, 0.0), xp.minimum(tb, tf)
    ta, tb = _below(p0, v0, ta, tb, z1 + radius, gravity, xp)
    has = ta < tb
    span = xp.where(has, tb - ta, 0.0)
    if n_samples is None:
        longest = float(span.max().detach() if hasattr(span, "detach") else span.max()) if len(span) else 0.0
        n_samples = int(math.floor(longest / FLIGHT_DT + 1e-9)) + 2
    if xp is _TorchOps:
        import torch

        k = torch.arange(n_samples, dtype=p0.dtype, device=p0.device)[None, :]
    else:
        k = np.arange(n_samples, dtype=np.float64)[None, :]
    steps = xp.where(has, span, 0.0)[:, None]
    t = ta[:, None] + k * FLIGHT_DT
    last = k == (n_samples - 1)
    keep = (t < tb[:, None]) & has[:, None] & ~last
    t = xp.where(last, tb[:, None], xp.minimum(t, tb[:, None]))
    keep = keep | (last & has[:, None] & (steps > 0))
    px = p0[:, :1] + v0[:, :1] * t
    pz = p0[:, 1:] + v0[:, 1:] * t - 0.5 * gravity * t * t
    pen = _flight_sample_penetration(px, pz, box, radius, xp)
    return xp.where(keep, pen, 0.0 * pen).sum(1)


def _flight_sample_penetration(px, pz, box, radius, xp):
    """The ball's penetration term at flight samples (px, pz) (:func:`flight_box_penetration`): its
    depth p = relu(radius - signed distance) plus min(p / radius, 1) times the height it lacks to
    pass the box. Exactly 0 wherever the ball is `radius` or more from the box."""
    x0, x1, z0, z1 = box
    pen = xp.relu(radius - point_box_distance(px, pz, box))
    # Where it touches, also how far the ball would have to rise over the box (or, for a box off
    # the floor, sink under it), whichever is less: the signed distance alone points at the nearest
    # face, which for a thin fence is a side face, and moving sideways does not clear a fence.
    over = xp.relu(z1 + radius - pz)
    escape = over if z0 <= 0 else xp.minimum(over, xp.relu(pz - (z0 - radius)))
    # (weighted by the depth up to a radius, so that the term stays continuous where contact begins)
    return pen + escape * xp.minimum(pen / radius, 1.0)


#: Margin of :func:`flight_box_penetration_numpy`'s choice of samples, in samples on each side of
#: the stretch where the parabola is high enough to touch (a root's rounding is far below 1 ms).
_FLIGHT_SAMPLE_MARGIN = 2
#: Height margin of the same choice [m]: samples this far below the box's inflated bottom are clear.
_FLIGHT_HEIGHT_MARGIN = 1e-6


def flight_box_penetration_numpy(p0, v0, flight_time, box, radius, gravity):
    """:func:`flight_box_penetration`, numpy only, measuring only its samples that can touch: those
    where the parabola is no lower than `radius` (and a margin) under the box, one stretch of the
    window (a parabola is above a height on one interval), with every other sample exactly 0. The
    samples are the same times (ta + k FLIGHT_DT where before tb, and tb), so the same values, summed
    in another order (equal to rounding); the work follows the touching part of each flight instead
    of the batch's longest window, which for a box off the floor is mostly spent under it.

    Args: as :func:`flight_box_penetration` (p0, v0 (N, 2), flight_time (N,), box, radius, gravity).
    """
    x0, x1, z0, z1 = box
    n = len(p0)
    tf = np.maximum(np.where(flight_time == flight_time, flight_time, 0.0), 0.0)  # NaN -> no flight
    ta, tb = _slab(p0[:, 0], v0[:, 0], x0 - radius, x1 + radius, _NumpyOps)
    ta, tb = np.maximum(ta, 0.0), np.minimum(tb, tf)
    ta, tb = _below(p0, v0, ta, tb, z1 + radius, gravity, _NumpyOps)
    zp, vz = p0[:, 1], v0[:, 1]
    disc = vz * vz - 2.0 * gravity * (z0 - radius - _FLIGHT_HEIGHT_MARGIN - zp)
    root = np.sqrt(np.maximum(disc, 0.0))
    lo = np.maximum(ta, (vz - root) / gravity)  # within [t_up, t_down] the ball is high enough
    hi = np.minimum(tb, (vz + root) / gravity)
    live = np.flatnonzero((ta < tb) & (disc >= 0) & (lo <= hi))
    if not len(live):
        return np.zeros(n)
    ta, tb, lo, hi = ta[live], tb[live], lo[live], hi[live]
    k_lo = np.maximum(np.floor((lo - ta) / FLIGHT_DT) - _FLIGHT_SAMPLE_MARGIN, 0.0)
    k_hi = np.ceil((hi - ta) / FLIGHT_DT) + _FLIGHT_SAMPLE_MARGIN
    count = (k_hi - k_lo).astype(np.int64) + 1
    row = np.repeat(np.arange(len(live)), count)
    start = np.cumsum(count) - count
    k = k_lo[row] + (np.arange(len(row)) - start[row])
    t = ta[row] + k * FLIGHT_DT
    kept = np.flatnonzero(t < tb[row])
    row = np.concatenate([row[kept], np.arange(len(live))])  # the samples before tb, then tb itself
    t = np.concatenate([t[kept], tb])
    rows = live[row]
    px = p0[rows, 0] + v0[rows, 0] * t
    pz = p0[rows, 1] + v0[rows, 1] * t - 0.5 * gravity * t * t
    return np.bincount(rows, weights=_flight_sample_penetration(px, pz, box, radius, _NumpyOps), minlength=n)


def arm_can_reach(box, spec: TaskSpec = DEFAULT_SPEC) -> bool:
    """Whether any collision shape of the arm can touch `box` (x0, x1, z0, z1) in some pose: the box
    comes within the arm's reach, the tip's shapes and a link's radius (plus 1 cm) of the shoulder."""
    r = spec.reach + tip_reach(spec) + spec.link_radius + 0.01
    return float(point_box_distance(0.0, spec.shoulder_height, box)) < r


def flight_may_touch(p0, v0, flight_time, box, radius, gravity):
    """Whether the flight can come within `radius` of `box` at all (numpy, (N,) bool): its x
    window and the parabola's height range over that window both meet the inflated box. A
    necessary condition for :func:`flight_box_penetration` > 0, used to screen."""
    x0, x1, z0, z1 = box
    tf = np.maximum(np.nan_to_num(flight_time, nan=0.0), 0.0)
    ta, tb = _slab(p0[:, 0], v0[:, 0], x0 - radius, x1 + radius, _NumpyOps)
    ta, tb = np.maximum(ta, 0.0), np.minimum(tb, tf)
    has = ta < tb
    z = lambda t: p0[:, 1] + v0[:, 1] * t - 0.5 * gravity * t * t
    tc = np.clip(v0[:, 1] / gravity, ta, tb)
    zmax = np.maximum(np.maximum(z(ta), z(tb)), z(tc))
    zmin = np.minimum(z(ta), z(tb))
    return has & (zmax >= z0 - radius) & (zmin <= z1 + radius)
