"""numba kernels of the RGB-D ray caster (see :mod:`scannav.sensors.camera`).

Everything the kernel calls lives in this one file on purpose: numba's on-disk
cache only notices edits to the file of the cached function itself. That is why
the module is longer than the ~450 lines a module is held to: split along its
seams (culling in :func:`prepare_world`, the intersections and shading, the tile
loop), an edit to a callee in another file would leave :func:`render_kernel`'s
cached machine code stale, and the camera would silently render with the old code.

Ray parametrisation: the world ray through a pixel is ``o + t * d`` with
``d = R_world_optical @ (x, y, 1)``; the optical z of ``t * d`` is ``t``, so the
ray parameter *is* the z-depth of the conventions and the range cut is simply
``t <= max_range_m``.

Culling (design notes: "per-8x8-tile frustum culling"), once per world: every
primitive's bounding box (the box itself, or a cylinder's axis-aligned box) is
tested against the near plane (z-depth 0), the far plane (``max_range_m``) and
the two side planes of every tile column and tile row. Those planes pass
through the optical centre and the outermost pixel-centre rays of the tile, so
a ray of the tile can only hit what lies on their inner side; a tile keeps a
primitive iff it passes its column's and its row's planes. Plane normals are
cross products of world ray directions, so the sign tests hold for any
``R_world_optical`` with det > 0, and a relative margin of 1e-6 absorbs
rounding. Survivors are sorted by ``znear``, a lower bound of their z-depth, so
a tile stops once no ray of it can still get closer. Every candidate goes
through the same intersection code as the brute-force path, with the same
lowest-index tie-break, so the culled image equals the brute-force image bit
for bit.

Tables (packed by :class:`scannav.sensors.camera.Camera`):
``primf`` (N, 8) float64: centre xyz (mover offset 0), half extents xyz, cos/sin
yaw (1, 0 for cylinders and unrotated boxes). ``primi`` (N, 6) int32: internal
kind (``KIND_*_K``), mover, texture, r, g, b. Per world, ``loc`` (B, N, 6) holds
the primitive relative to the optical centre in its local frame (p = local
position of the optical centre): boxes ``(-h - p, h - p)`` per axis (slab
bounds, so a slab entry is one multiply); cylinders ``(px, py, -hz - pz, r^2,
0, hz - pz)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_thread_id, njit, prange

TILE = 8
"""Tile edge in pixels."""

SKY_RGB = (135, 206, 235)
"""Colour of pixels whose ray hits nothing within range."""

TEX_GOAL_H_K = 1

# Internal primitive kinds (primi[:, 0]). Yawed boxes need a per-candidate
# rotation of the ray; unrotated boxes and cylinders share per-ray reciprocals.
KIND_BOX_K = 0
KIND_CYL_K = 1
KIND_AABB_K = 2

_ORTHO_TOL = 1e-6
_MARGIN = 1e-6

# Status codes returned by the kernel (mapped to ValueError messages in camera.py).
OK = 0
BAD_POS = 1
BAD_ROT = 2
NOT_ROTATION = 3
BAD_OFFSETS = 4

# Light direction (towards the light), unit length. Chosen so the six axis
# directions all give different shades (edges stay visible) and the -x faces a
# drone flying along +x looks at (the goal sign) are well lit.
_LN = math.sqrt(0.5 ** 2 + 0.3 ** 2 + 0.8 ** 2)
_LX, _LY, _LZ = -0.5 / _LN, 0.3 / _LN, 0.8 / _LN
_AMBIENT = 0.55
_DIFFUSE = 0.45
_INSIDE_SHADE = 0.3
_TINY = 1e-300
_BIG = 1.0 / _TINY  # stands in for 1/0: finite, so 0 * _BIG is 0, never NaN


@njit(cache=True, error_model="numpy")
def check_inputs(pos, rot, offs):
    """(status, world index) of the first non-finite pose, non-rotation or non-finite offset; (OK, -1) if none."""
    for b in range(pos.shape[0]):
        for j in range(3):
            if not math.isfinite(pos[b, j]):
                return BAD_POS, b
        for j in range(3):
            for k in range(3):
                if not math.isfinite(rot[b, j, k]):
                    return BAD_ROT, b
        for j in range(3):
            for k in range(3):
                s = 0.0
                for m in range(3):
                    s += rot[b, m, j] * rot[b, m, k]
                if abs(s - (1.0 if j == k else 0.0)) > _ORTHO_TOL:
                    return NOT_ROTATION, b
        det = (rot[b, 0, 0] * (rot[b, 1, 1] * rot[b, 2, 2] - rot[b, 1, 2] * rot[b, 2, 1])
               - rot[b, 0, 1] * (rot[b, 1, 0] * rot[b, 2, 2] - rot[b, 1, 2] * rot[b, 2, 0])
               + rot[b, 0, 2] * (rot[b, 1, 0] * rot[b, 2, 1] - rot[b, 1, 1] * rot[b, 2, 0]))
        if det <= 0.0:
            return NOT_ROTATION, b
        for m in range(offs.shape[1]):
            for j in range(3):
                if not math.isfinite(offs[b, m, j]):
                    return BAD_OFFSETS, b
    return OK, -1


@njit(cache=True, error_model="numpy")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, error_model="numpy", inline="always")
def _passes(sgn, x, pq, qq, pa0, pa1, pa2, qa0, qa1, qa2, hx, hy, hz, m0):
    """True unless the box lies wholly outside the plane sgn * (P + x Q) (margin m0 scaled)."""
    s = (sgn * (pq + x * qq) + hx * abs(pa0 + x * qa0) + hy * abs(pa1 + x * qa1)
         + hz * abs(pa2 + x * qa2))
    return s >= -m0 * (1.0 + abs(x))


@njit(cache=True, error_model="numpy", inline="always")
def _write_loc(loc, b, i, kind, qx, qy, qz, ca, sa, hx, hy, hz):
    """Local record ``loc[b, i]`` (see module doc) from q = centre - optical centre."""
    # Optical centre in the primitive frame, p = R(-yaw) (o - c).
    px = -(ca * qx + sa * qy)
    py = -(-sa * qx + ca * qy)
    pz = -qz
    if kind == KIND_CYL_K:
        loc[b, i, 0] = px
        loc[b, i, 1] = py
        loc[b, i, 3] = hx * hx
        loc[b, i, 4] = 0.0
    else:
        loc[b, i, 0] = -hx - px
        loc[b, i, 1] = -hy - py
        loc[b, i, 3] = hx - px
        loc[b, i, 4] = hy - py
    loc[b, i, 2] = -hz - pz
    loc[b, i, 5] = hz - pz


@njit(cache=True, error_model="numpy")
def prepare_world(b, pos, rot, offs, primf, primi, cam, colx, rowy, brute,
                   org, rwo, loc, znear, order, vcol, vrow, nvis):
    """Per-world setup: camera pose ``org[b]``, ``rwo[b]``, local records ``loc[b]`` and (unless
    ``brute``) the visible primitives ``order[b, :nvis[b]]`` sorted by ``znear``, with bit masks
    ``vcol`` / ``vrow`` of the tile columns / rows each may be seen in."""
    n = primf.shape[0]
    mr = cam[0]
    # Camera pose: o = pos + R_wb @ mount; R_wo = R_wb @ R_bo.
    for j in range(3):
        org[b, j] = pos[b, j] + rot[b, j, 0] * cam[1] + rot[b, j, 1] * cam[2] + rot[b, j, 2] * cam[3]
        for k in range(3):
            rwo[b, j, k] = (rot[b, j, 0] * cam[4 + k] + rot[b, j, 1] * cam[7 + k]
                            + rot[b, j, 2] * cam[10 + k])
    ox, oy, oz = org[b, 0], org[b, 1], org[b, 2]
    ex0, ex1, ex2 = rwo[b, 0, 0], rwo[b, 1, 0], rwo[b, 2, 0]
    ey0, ey1, ey2 = rwo[b, 0, 1], rwo[b, 1, 1], rwo[b, 2, 1]
    ez0, ez1, ez2 = rwo[b, 0, 2], rwo[b, 1, 2], rwo[b, 2, 2]
    # Plane families (see module doc): column planes n(x) = P + x Q, row planes
    # n(y) = U + y V, built from cross products of world ray directions so the
    # sign tests hold exactly for any R_wo with det > 0; depth functional f with
    # f . d = 1 for every ray d = R_wo (x, y, 1).
    p0, p1, p2 = _cross(ey0, ey1, ey2, ez0, ez1, ez2)
    q0, q1, q2 = _cross(ey0, ey1, ey2, ex0, ex1, ex2)
    u0, u1, u2 = _cross(ez0, ez1, ez2, ex0, ex1, ex2)
    v0, v1, v2 = q0, q1, q2
    f0, f1, f2 = _cross(ex0, ex1, ex2, ey0, ey1, ey2)
    det = f0 * ez0 + f1 * ez1 + f2 * ez2
    f0, f1, f2 = f0 / det, f1 / det, f2 / det
    tcn, trn = colx.shape[0], rowy.shape[0]
    cnt = 0
    for i in range(n):
        cx, cy, cz = primf[i, 0], primf[i, 1], primf[i, 2]
        mv = primi[i, 1]
        if mv >= 0:
            cx += offs[b, mv, 0]
            cy += offs[b, mv, 1]
            cz += offs[b, mv, 2]
        qx, qy, qz = cx - ox, cy - oy, cz - oz
        ca, sa = primf[i, 6], primf[i, 7]
        hx, hy, hz = primf[i, 3], primf[i, 4], primf[i, 5]
        if brute:
            _write_loc(loc, b, i, primi[i, 0], qx, qy, qz, ca, sa, hx, hy, hz)
            continue
        m0 = _MARGIN * (1.0 + abs(qx) + abs(qy) + abs(qz) + hx + hy + hz)
        # Depth interval of the bounding box along f (box axes a0, a1, a2).
        fq = f0 * qx + f1 * qy + f2 * qz
        fs = hx * abs(f0 * ca + f1 * sa) + hy * abs(-f0 * sa + f1 * ca) + hz * abs(f2)
        zn = fq - fs - m0
        if fq + fs < -m0 or zn > mr:
            continue
        # Column planes n(x) = P + x Q and row planes U + y V, dotted with q and the box axes.
        pq, qq = p0 * qx + p1 * qy + p2 * qz, q0 * qx + q1 * qy + q2 * qz
        pa0, pa1, pa2 = p0 * ca + p1 * sa, -p0 * sa + p1 * ca, p2
        qa0, qa1, qa2 = q0 * ca + q1 * sa, -q0 * sa + q1 * ca, q2
        uq, vq = u0 * qx + u1 * qy + u2 * qz, v0 * qx + v1 * qy + v2 * qz
        ua0, ua1, ua2 = u0 * ca + u1 * sa, -u0 * sa + u1 * ca, u2
        va0, va1, va2 = v0 * ca + v1 * sa, -v0 * sa + v1 * ca, v2
        if zn > 0.0:
            # Wholly in front of the camera: test the image-plane extent of the
            # eight corners, x = P.w / F.w and y = U.w / F.w with F = -Q, which
            # is the same test as the planes' and about four times cheaper.
            xmin, xmax, ymin, ymax, dmin = np.inf, -np.inf, np.inf, -np.inf, np.inf
            for c in range(8):
                sx = hx if c & 1 else -hx
                sy = hy if c & 2 else -hy
                sz = hz if c & 4 else -hz
                den = -(qq + sx * qa0 + sy * qa1 + sz * qa2)
                inv = 1.0 / den
                x = (pq + sx * pa0 + sy * pa1 + sz * pa2) * inv
                y = (uq + sx * ua0 + sy * ua1 + sz * ua2) * inv
                xmin, xmax, ymin, ymax = min(xmin, x), max(xmax, x), min(ymin, y), max(ymax, y)
                dmin = min(dmin, den)
            tol = m0 / dmin  # the planes' margin, seen on the image plane
            cmask = 0
            for k in range(tcn):
                xl, xr = colx[k, 0], colx[k, 1]
                if xmax >= xl - tol * (1.0 + abs(xl)) and xmin <= xr + tol * (1.0 + abs(xr)):
                    cmask |= 1 << k
            rmask = 0
            if cmask:
                for k in range(trn):
                    yt, yb = rowy[k, 0], rowy[k, 1]
                    if ymax >= yt - tol * (1.0 + abs(yt)) and ymin <= yb + tol * (1.0 + abs(yb)):
                        rmask |= 1 << k
        else:
            # Straddles the camera plane (floor, walls beside the drone): the planes.
            # The image's outer planes first: most primitives are rejected here.
            if not (_passes(1.0, colx[0, 0], pq, qq, pa0, pa1, pa2, qa0, qa1, qa2, hx, hy, hz, m0)
                    and _passes(-1.0, colx[tcn - 1, 1], pq, qq, pa0, pa1, pa2, qa0, qa1, qa2, hx, hy, hz, m0)
                    and _passes(1.0, rowy[0, 0], uq, vq, ua0, ua1, ua2, va0, va1, va2, hx, hy, hz, m0)
                    and _passes(-1.0, rowy[trn - 1, 1], uq, vq, ua0, ua1, ua2, va0, va1, va2, hx, hy, hz, m0)):
                continue
            cmask = 0
            for k in range(tcn):
                if (_passes(1.0, colx[k, 0], pq, qq, pa0, pa1, pa2, qa0, qa1, qa2, hx, hy, hz, m0)
                        and _passes(-1.0, colx[k, 1], pq, qq, pa0, pa1, pa2, qa0, qa1, qa2, hx, hy, hz, m0)):
                    cmask |= 1 << k
            rmask = 0
            for k in range(trn):
                if (_passes(1.0, rowy[k, 0], uq, vq, ua0, ua1, ua2, va0, va1, va2, hx, hy, hz, m0)
                        and _passes(-1.0, rowy[k, 1], uq, vq, ua0, ua1, ua2, va0, va1, va2, hx, hy, hz, m0)):
                    rmask |= 1 << k
        if cmask == 0 or rmask == 0:
            continue  # outside, or between the pixel-centre rays of neighbouring tiles
        _write_loc(loc, b, i, primi[i, 0], qx, qy, qz, ca, sa, hx, hy, hz)
        zn = max(zn, 0.0)
        znear[b, i] = zn
        # Insertion into the list sorted by znear (tens of entries: cheaper than a sort call).
        j = cnt
        while j > 0 and znear[b, order[b, j - 1]] > zn:
            order[b, j] = order[b, j - 1]
            vcol[b, j] = vcol[b, j - 1]
            vrow[b, j] = vrow[b, j - 1]
            j -= 1
        order[b, j] = i
        vcol[b, j] = cmask
        vrow[b, j] = rmask
        cnt += 1
    nvis[b] = cnt


@njit(cache=True, error_model="numpy", inline="always")
def _recip(x):
    """1 / x, or _BIG where |x| <= 1e-300 (select before the divide, so loops vectorise)."""
    return 1.0 / (x if abs(x) > _TINY else _TINY)


@njit(cache=True, error_model="numpy", inline="always")
def _box_interval(l0, l1, l2, l3, l4, l5, ix, iy, iz):
    """Entry and exit z-depth (tn, tf) of a ray against box record ``l0..l5``; tn > tf on a miss.

    ``ix, iy, iz`` are the reciprocals of the ray direction in the box frame
    (see :func:`_recip`). Branch-free slab test: this is the hot loop.
    """
    x1, x2 = l0 * ix, l3 * ix
    y1, y2 = l1 * iy, l4 * iy
    z1, z2 = l2 * iz, l5 * iz
    tn = max(min(x1, x2), max(min(y1, y2), min(z1, z2)))
    tf = min(max(x1, x2), min(max(y1, y2), max(z1, z2)))
    return tn, tf


@njit(cache=True, error_model="numpy", inline="always")
def _cyl_interval(l0, l1, l2, l3, l5, dx, dy, iz, ia):
    """Entry and exit z-depth (tn, tf) of a ray against cylinder record ``l*``; tn > tf on a miss.

    ``ia`` is the reciprocal of ``dx^2 + dy^2``. The side interval comes from the
    closest approach in x-y, which stays accurate for thin strands seen from afar;
    a vertical ray (``ia`` = _BIG) gets an unbounded side interval when inside.
    """
    z1, z2 = l2 * iz, l5 * iz
    tc = -(l0 * dx + l1 * dy) * ia
    mx = l0 + tc * dx
    my = l1 + tc * dy
    disc = l3 - (mx * mx + my * my)
    s = math.sqrt(max(disc, 0.0) * ia)
    tn = max(min(z1, z2), tc - s)
    tf = min(max(z1, z2), tc + s)
    miss = disc < 0.0
    return (1.0 if miss else tn), (-1.0 if miss else tf)


@njit(cache=True, error_model="numpy", inline="always")
def _face(kind, l0, l1, l2, l3, l4, l5, dx, dy, dz, ix, iy, iz, ia):
    """Face code of the entry point of a local-frame ray that hits record ``l0..l5``.

    Box: ``2 * axis + (1 if the outward normal is -axis)``; cylinder: side 0,
    top 4, bottom 5; -1 when the optical centre is inside (depth 0).
    """
    tzn = min(l2 * iz, l5 * iz)
    fz = 5 if dz > 0.0 else 4
    if kind != KIND_CYL_K:
        txn = min(l0 * ix, l3 * ix)
        tyn = min(l1 * iy, l4 * iy)
        if max(txn, max(tyn, tzn)) < 0.0:
            return -1
        if txn >= tyn and txn >= tzn:
            return 1 if dx > 0.0 else 0
        if tyn >= tzn:
            return 3 if dy > 0.0 else 2
        return fz
    tn, tf = _cyl_interval(l0, l1, l2, l3, l5, dx, dy, iz, ia)
    if tn < 0.0:
        return -1
    return fz if tzn >= tn else 0


@njit(cache=True, error_model="numpy")
def _lit(c, nx, ny, nz):
    """One colour channel ``c`` shaded for world normal n (Lambertian-ish, never black)."""
    shade = _AMBIENT + _DIFFUSE * (nx * _LX + ny * _LY + nz * _LZ)
    return min(255, int(c * shade + 0.5))


@njit(cache=True, error_model="numpy")
def _face_normal(face, ca, sa):
    """World normal of box face code ``face`` for a box yawed by (cos, sin) = (ca, sa)."""
    ax = face // 2
    sg = -1.0 if face % 2 == 1 else 1.0
    if ax == 0:
        return sg * ca, sg * sa, 0.0
    if ax == 1:
        return -sg * sa, sg * ca, 0.0
    return 0.0, 0.0, sg


@njit(cache=True, error_model="numpy")
def face_colors(primf, primi):
    """(N, 7, 3) uint8 shaded colour of every flat face code 0..5 and of 'inside' (index 6).

    Cylinder sides (curved) and the goal sign's "H" are shaded per pixel instead.
    """
    n = primf.shape[0]
    out = np.zeros((n, 7, 3), dtype=np.uint8)
    for i in range(n):
        white = primi[i, 2] == TEX_GOAL_H_K and primi[i, 0] != KIND_CYL_K
        for face in range(7):
            for ch in range(3):
                c = 245 if white else primi[i, 3 + ch]
                if face == 6:
                    out[i, face, ch] = min(255, int(c * _INSIDE_SHADE + 0.5))
                else:
                    nx, ny, nz = _face_normal(face, primf[i, 6], primf[i, 7])
                    out[i, face, ch] = _lit(c, nx, ny, nz)
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _pixel_face(kind, l0, l1, l2, l3, l4, l5, dx, dy, dz, ix, iy, iz, ia, ca, sa):
    """Face code (see :func:`_face`) for world ray d with its world reciprocals."""
    if kind == KIND_BOX_K:
        lx, ly = ca * dx + sa * dy, -sa * dx + ca * dy
        return _face(kind, l0, l1, l2, l3, l4, l5, lx, ly, dz, _recip(lx), _recip(ly), iz, ia)
    return _face(kind, l0, l1, l2, l3, l4, l5, dx, dy, dz, ix, iy, iz, ia)


@njit(cache=True, error_model="numpy")
def _special_rgb(kind, face, t, dx, dy, dz, l0, l1, l2, l4, l5, ca, sa, h0, h1, h2, cr, cg, cb):
    """(r, g, b) of the per-pixel shaded cases: cylinder sides and the goal sign's face.

    Scalar arguments only: called from the per-pixel loop, where array
    arguments (reference counting) would dominate the cost.
    """
    if face < 0:
        c = _INSIDE_SHADE
        if kind != KIND_CYL_K:
            cr, cg, cb = 245, 245, 245
        return min(255, int(cr * c + 0.5)), min(255, int(cg * c + 0.5)), min(255, int(cb * c + 0.5))
    if kind == KIND_CYL_K:
        if face == 0:
            # Curved side: radial normal (cylinders keep ca = 1, sa = 0).
            nx = (l0 + t * dx) / h0
            ny = (l1 + t * dy) / h0
            return _lit(cr, nx, ny, 0.0), _lit(cg, nx, ny, 0.0), _lit(cb, nx, ny, 0.0)
        sg = 1.0 if face == 4 else -1.0
        return _lit(cr, 0.0, 0.0, sg), _lit(cg, 0.0, 0.0, sg), _lit(cb, 0.0, 0.0, sg)
    # Goal sign (TEX_GOAL_H): red "H" on white on the local -x face, in face
    # coordinates (y / hy, z / hz) in [-1, 1]: bars 0.3 <= |y| <= 0.6, crossbar
    # |z| <= 0.12; every other face is plain white.
    cr, cg, cb = 245, 245, 245
    if face == 1:
        py = -0.5 * (l1 + l4)
        pz = -0.5 * (l2 + l5)
        fu = abs((py + t * (-sa * dx + ca * dy)) / h1)
        fv = abs((pz + t * dz) / h2)
        if fu <= 0.6 and fv <= 0.6 and (fu >= 0.3 or fv <= 0.12):
            cr, cg, cb = 230, 20, 20
    nx, ny, nz = _face_normal(face, ca, sa)
    return _lit(cr, nx, ny, nz), _lit(cg, nx, ny, nz), _lit(cb, nx, ny, nz)


@njit(cache=True, error_model="numpy", inline="always")
def _keep(t, tn, tf, i, bt, bi, r):
    """Keep hit (t, i) for ray r if the interval is non-empty, ahead, and beats (bt[r], bi[r])."""
    btr = bt[r]
    bir = bi[r]
    # Lowest index wins ties, so the visiting order never matters. Bitwise
    # operators (no short-circuit) keep the loop branch-free for the vectoriser.
    ok = (tn <= tf) & (tf >= 0.0) & ((t < btr) | ((t == btr) & ((bir < 0) | (i < bir))))
    bt[r] = t if ok else btr
    bi[r] = i if ok else bir


@njit(cache=True, error_model="numpy")
def _render_tile(b, v0, v1, u0, u1, cand, ncand, use_break, xs, ys, rwo, loc, znear,
                 primf, primi, fcol, max_range, depth, rgb, ids, with_ids, buf, bi):
    """Cast the rays of pixel rows v0..v1-1, columns u0..u1-1 of world b against ``cand[:ncand]``.

    Candidate-major: each candidate is tested against all rays of the tile in
    one branch-free loop that LLVM vectorises; the list (sorted by ``znear``)
    stops once no ray of the tile can still get closer. ``buf`` (8, >= tile
    pixels) and ``bi`` are this thread's work arrays.
    """
    tw = u1 - u0
    npx = (v1 - v0) * tw
    dxa, dya, dza, ixa, iya, iza, iaa, bt = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6], buf[7]
    r00, r01, r02 = rwo[b, 0, 0], rwo[b, 0, 1], rwo[b, 0, 2]
    r10, r11, r12 = rwo[b, 1, 0], rwo[b, 1, 1], rwo[b, 1, 2]
    r20, r21, r22 = rwo[b, 2, 0], rwo[b, 2, 1], rwo[b, 2, 2]
    for v in range(v0, v1):
        # Optical ray (x[u], y[v], 1): the y and z terms are shared along the row.
        y = ys[v]
        cx, cy, cz = r01 * y + r02, r11 * y + r12, r21 * y + r22
        base = (v - v0) * tw - u0
        for u in range(u0, u1):
            r = base + u
            x = xs[u]
            dx = r00 * x + cx
            dy = r10 * x + cy
            dz = r20 * x + cz
            dxa[r] = dx
            dya[r] = dy
            dza[r] = dz
    # Per-ray reciprocals shared by every unrotated box and cylinder (one simple
    # loop each, so that LLVM vectorises the divisions).
    for r in range(npx):
        ixa[r] = _recip(dxa[r])
    for r in range(npx):
        iya[r] = _recip(dya[r])
    for r in range(npx):
        iza[r] = _recip(dza[r])
    for r in range(npx):
        iaa[r] = _recip(dxa[r] * dxa[r] + dya[r] * dya[r])
    for r in range(npx):
        bt[r] = max_range
        bi[r] = -1
    lb = loc[b]
    tmax = max_range  # an upper bound of max(bt), refreshed lazily
    for j in range(ncand):
        i = cand[j]
        if use_break and znear[b, i] > tmax:
            tmax = bt[0]
            for r in range(1, npx):
                tmax = max(tmax, bt[r])
            if znear[b, i] > tmax:
                break  # sorted by a depth lower bound: nothing later can be closer
        l0, l1, l2, l3, l4, l5 = lb[i, 0], lb[i, 1], lb[i, 2], lb[i, 3], lb[i, 4], lb[i, 5]
        kind = primi[i, 0]
        if kind == KIND_AABB_K:
            for r in range(npx):
                tn, tf = _box_interval(l0, l1, l2, l3, l4, l5, ixa[r], iya[r], iza[r])
                _keep(max(tn, 0.0), tn, tf, i, bt, bi, r)
        elif kind == KIND_BOX_K:
            ca, sa = primf[i, 6], primf[i, 7]
            for r in range(npx):
                lx = ca * dxa[r] + sa * dya[r]
                ly = -sa * dxa[r] + ca * dya[r]
                tn, tf = _box_interval(l0, l1, l2, l3, l4, l5, _recip(lx), _recip(ly), iza[r])
                _keep(max(tn, 0.0), tn, tf, i, bt, bi, r)
        else:
            for r in range(npx):
                tn, tf = _cyl_interval(l0, l1, l2, l3, l5, dxa[r], dya[r], iza[r], iaa[r])
                _keep(max(tn, 0.0), tn, tf, i, bt, bi, r)
    r = 0
    for v in range(v0, v1):
        for u in range(u0, u1):
            depth[b, v, u] = bt[r]
            i = bi[r]
            if with_ids:
                ids[b, v, u] = i
            if i < 0:
                rgb[b, v, u, 0] = SKY_RGB[0]
                rgb[b, v, u, 1] = SKY_RGB[1]
                rgb[b, v, u, 2] = SKY_RGB[2]
            else:
                kind = primi[i, 0]
                l0, l1, l2, l3, l4, l5 = lb[i, 0], lb[i, 1], lb[i, 2], lb[i, 3], lb[i, 4], lb[i, 5]
                t = bt[r]
                face = _pixel_face(kind, l0, l1, l2, l3, l4, l5, dxa[r], dya[r], dza[r],
                                   ixa[r], iya[r], iza[r], iaa[r], primf[i, 6], primf[i, 7])
                if kind == KIND_CYL_K or primi[i, 2] == TEX_GOAL_H_K:
                    cr, cg, cb = _special_rgb(kind, face, t, dxa[r], dya[r], dza[r], l0, l1, l2, l4, l5,
                                              primf[i, 6], primf[i, 7], primf[i, 3], primf[i, 4],
                                              primf[i, 5], primi[i, 3], primi[i, 4], primi[i, 5])
                    rgb[b, v, u, 0] = cr
                    rgb[b, v, u, 1] = cg
                    rgb[b, v, u, 2] = cb
                else:
                    f = 6 if face < 0 else face
                    rgb[b, v, u, 0] = fcol[i, f, 0]
                    rgb[b, v, u, 1] = fcol[i, f, 1]
                    rgb[b, v, u, 2] = fcol[i, f, 2]
            r += 1


@njit(cache=True, error_model="numpy")
def _tile_job(b, tile, tcn, h, w, brute, n, allidx, xs, ys, rwo, loc, znear, primf, primi, fcol,
              max_range, depth, rgb, ids, with_ids, order, vcol, vrow, nvis, cand, buf, bi):
    """Render tile number ``tile`` (row-major) of world b, against all primitives if ``brute``."""
    tr = tile // tcn
    tc = tile % tcn
    v0, u0 = tr * TILE, tc * TILE
    v1, u1 = min(h, v0 + TILE), min(w, u0 + TILE)
    if brute:
        ncand = n
        for j in range(n):
            cand[j] = allidx[j]
    else:
        # This tile's candidates: the visible list filtered by the tile masks (stays sorted).
        ncand = 0
        cbit, rbit = 1 << tc, 1 << tr
        for j in range(nvis[b]):
            if (vcol[b, j] & cbit) and (vrow[b, j] & rbit):
                cand[ncand] = order[b, j]
                ncand += 1
    _render_tile(b, v0, v1, u0, u1, cand, ncand, not brute, xs, ys, rwo, loc, znear, primf, primi,
                 fcol, max_range, depth, rgb, ids, with_ids, buf, bi)


@njit(parallel=True, cache=True, error_model="numpy")
def render_kernel(pos, rot, offs, primf, primi, fcol, cam, xs, ys, colx, rowy, perm, brute,
                  org, rwo, loc, znear, order, vcol, vrow, nvis, allidx, tcand, tbuf, tbi,
                  depth, rgb, ids, with_ids):
    """Render B worlds (see module doc); returns (status, world index) from :func:`check_inputs`.

    Nothing is written to the outputs unless the inputs are valid.
    """
    status, bad = check_inputs(pos, rot, offs)
    if status != OK:
        return status, bad
    nb = pos.shape[0]
    n = primf.shape[0]
    h, w = ys.shape[0], xs.shape[0]
    tcn = colx.shape[0]
    ntile = tcn * rowy.shape[0]
    # Set the worlds up (a single one serially, saving a parallel region's
    # start-up), then spread all their tiles over the threads.
    if nb == 1:
        prepare_world(0, pos, rot, offs, primf, primi, cam, colx, rowy, brute,
                      org, rwo, loc, znear, order, vcol, vrow, nvis)
    else:
        for b in prange(nb):
            prepare_world(b, pos, rot, offs, primf, primi, cam, colx, rowy, brute,
                          org, rwo, loc, znear, order, vcol, vrow, nvis)
    for k in prange(nb * ntile):
        # perm spreads neighbouring (similar-cost) tiles over the threads' static chunks.
        tid = get_thread_id()
        _tile_job(k // ntile, perm[k % ntile], tcn, h, w, brute, n, allidx, xs, ys, rwo, loc, znear,
                  primf, primi, fcol, cam[0], depth, rgb, ids, with_ids, order, vcol, vrow, nvis,
                  tcand[tid], tbuf[tid], tbi[tid])
    return OK, -1
