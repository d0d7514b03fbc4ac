"""numba kernels of the onboard obstacle detector (paper §3, Algorithm 1 steps 1-4).

Everything here works in the *gravity-aligned frame centred at the drone body
origin*: the world frame's axes (z up) translated so the body origin is at 0.
A point seen at pixel (u, v) with z-depth ``z`` is ``t + z * (R @ ray_uv)``
where ``R = rot_world_body @ rot_body_optical`` and ``t = rot_world_body @
mount_pos_body_m`` (see ``docs/conventions.md``), so the height of the drone
above a plane ``n . p + d = 0`` (unit ``n`` pointing up) is simply ``d``.

Ground plane (design notes, "Caution: plain RANSAC picked the floor in only
about 40% of frames"): the attitude is known, so

* only points whose *local* surface is near horizontal take part (normal from
  the neighbouring points of the strided RANSAC grid, within ``max_local_tilt``
  of gravity). Without this a horizontal band cut through walls and pillars at
  one height is a perfect planar consensus with a vertical normal, and it wins
  whenever the floor is a small share of the image;
* each hypothesis is the *gravity-aligned* plane through one point sampled
  from those points below the drone. A 3-point hypothesis hits the floor with
  probability f^3 when a share f of the points is floor, a 1-point one with
  probability f, so 32 hypotheses almost surely include the floor even at
  f = 10%.

Each of the best few hypotheses is then refined by weighted least squares
(z = a x + b y + c on its inliers, Tukey-biweighted, which lets the normal tilt
away from the assumed gravity and absorbs attitude error), and kept only if

* it has enough inliers,
* its normal is within ``max_tilt`` of vertical,
* it lies at least ``min_below_m`` below the drone (a plane above is a ceiling),
* its inliers are not (nearly) collinear in x-y (``min_extent``).

Valid planes with at least ``min_share`` of the largest one's inliers are
floors (staircase treads, the two storeys of a course). The *supporting* floor,
the one reported, is the plane whose inliers come nearest to the drone
horizontally (a low quantile of their x-y distance): the camera cannot see
straight down, and the floor under the drone is the one whose visible part
starts closest, while a lower storey or a higher tread ahead often has more
points. The supporting floor and the largest others, ``max_floors`` in all,
are removed.

Randomness: the kernels take the uniform draws ``u_hyp`` (B, n_hyp) in [0, 1)
from the caller, which owns the seeded ``numpy.random.Generator``.

Every kernel :func:`detect_batch_kernel` calls lives in this one file on purpose,
although it is a little over the ~450 lines a module is held to: numba's on-disk
cache (``cache=True``) only notices edits to the file of the cached function
itself, so moving the plane refinement or the obstacle pass into another module
would let an edit there leave the detector's cached machine code stale.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

STATUS_OK = 0
STATUS_BAD_ROT = 1
STATUS_BAD_DEPTH = 2

# Packed integer parameters (``ip``), float parameters (``fp``), rows of the
# float work array and output columns: see :func:`detect_batch_kernel`.
I_STRIDE, I_MIN_INLIERS, I_N_REFINE, I_MAX_CANDIDATES, I_MAX_FLOORS = range(5)
(F_MAX_DEPTH, F_TOL0, F_TOL2, F_MIN_BELOW, F_COS2_LOCAL, F_TAN2_TILT, F_MIN_EXTENT2,
 F_MIN_SHARE, F_NEAR_Q) = range(9)
S_GX, S_GY, S_GZ, S_X, S_Y, S_Z, S_TOL, S_R = range(8)
_N_SCRATCH_ROWS = 8
O_MIN_DIST, O_N_OBS, O_FOUND, O_NX, O_NY, O_NZ, O_HEIGHT = range(7)


@nb.njit(cache=True)
def _refine_plane(xs, ys, zs, tol, n, nx, ny, nz, d, n_refine, tan2_tilt, min_extent2, fit_frac=0.5):
    """Weighted least-squares refits of a near-horizontal plane on its inliers.

    Fits ``z = a x + b y + c`` with weights 1/tol^2 (noise grows with depth),
    then, from the second fit on, times Tukey's biweight of the residual on a
    band of ``fit_frac * tol``; up to ``n_refine`` fits, re-collecting inliers
    each time and stopping once they no longer change. Returns
    ``(ok, nx, ny, nz, d)`` with a unit, upward normal; ``ok`` is False when the
    inliers are too few, do not span an area, or the fit tilts past the limit.
    """
    prev_cnt = -1
    prev_sw = -1.0
    for it in range(n_refine):
        # The hypothesis may sit anywhere within tol of the floor: the first fit
        # takes every inlier at weight 1/tol^2; later fits use Tukey's biweight
        # on a narrower band so that points near the tolerance (the feet of
        # walls, box edges) barely pull the plane.
        scale = 1.0 if it == 0 else fit_frac
        sw = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sxx = 0.0
        sxy = 0.0
        syy = 0.0
        sxz = 0.0
        syz = 0.0
        cnt = 0
        for i in range(n):
            x = xs[i]
            y = ys[i]
            z = zs[i]
            r = (nx * x + ny * y + nz * z + d) / (scale * tol[i])
            if abs(r) < 1.0:
                w = 1.0 / (tol[i] * tol[i])
                if it > 0:
                    w *= (1.0 - r * r) ** 2
                sw += w
                sx += w * x
                sy += w * y
                sz += w * z
                sxx += w * x * x
                sxy += w * x * y
                syy += w * y * y
                sxz += w * x * z
                syz += w * y * z
                cnt += 1
        if cnt < 3:
            return False, nx, ny, nz, d
        if cnt == prev_cnt and sw == prev_sw:
            break  # same weighted inliers as the last fit: converged
        prev_cnt = cnt
        prev_sw = sw
        mx = sx / sw
        my = sy / sw
        mz = sz / sw
        cxx = sxx / sw - mx * mx
        cxy = sxy / sw - mx * my
        cyy = syy / sw - my * my
        cxz = sxz / sw - mx * mz
        cyz = syz / sw - my * mz
        det = cxx * cyy - cxy * cxy
        tr = cxx + cyy
        lam_min = 0.5 * (tr - math.sqrt(max(tr * tr - 4.0 * det, 0.0)))
        if lam_min < min_extent2 or det <= 0.0:
            return False, nx, ny, nz, d
        a = (cyy * cxz - cxy * cyz) / det
        b = (cxx * cyz - cxy * cxz) / det
        c = mz - a * mx - b * my
        if a * a + b * b > tan2_tilt:
            return False, nx, ny, nz, d
        norm = math.sqrt(a * a + b * b + 1.0)
        nx = -a / norm
        ny = -b / norm
        nz = 1.0 / norm
        d = -c / norm
    return True, nx, ny, nz, d


@nb.njit(cache=True)
def _tri_horizontal(x0, y0, z0, x1, y1, z1, x2, y2, z2, cos2_local):
    """True if the triangle of three points has a near-vertical normal.

    Scalars only: numba array arguments cost reference-count traffic per call,
    which made a per-cell helper taking the grid arrays 20x slower.
    """
    ax = x1 - x0
    ay = y1 - y0
    az = z1 - z0
    bx = x2 - x0
    by = y2 - y0
    bz = z2 - z0
    nx = ay * bz - az * by
    ny = az * bx - ax * bz
    nz = ax * by - ay * bx
    nn = nx * nx + ny * ny + nz * nz
    return nn > 0.0 and nz * nz >= cos2_local * nn


@nb.njit(cache=True)
def _detect_one(depth, rot_wb, rot_bo, mount, rays_x, rays_y, u_hyp, ip, fp, fscr, gok, pool,
                hscr, cand, d2, out):
    """Detect one frame into ``out`` (7,) (columns ``O_*``).

    Returns the status: ``STATUS_OK``, ``STATUS_BAD_ROT`` (not a proper
    rotation) or ``STATUS_BAD_DEPTH`` (NaN, inf or negative depth), in which
    case ``out`` is meaningless. Parameters come packed in ``ip`` / ``fp``
    (indices ``I_*`` / ``F_*``), work arrays in ``fscr`` (rows ``S_*``).
    """
    stride, min_inliers, n_refine = ip[I_STRIDE], ip[I_MIN_INLIERS], ip[I_N_REFINE]
    max_candidates, max_floors = ip[I_MAX_CANDIDATES], ip[I_MAX_FLOORS]
    max_depth_m, tol0, tol2, min_below_m = fp[F_MAX_DEPTH], fp[F_TOL0], fp[F_TOL2], fp[F_MIN_BELOW]
    cos2_local, tan2_tilt, min_extent2 = fp[F_COS2_LOCAL], fp[F_TAN2_TILT], fp[F_MIN_EXTENT2]
    min_share, near_q = fp[F_MIN_SHARE], fp[F_NEAR_Q]
    gx, gy, gz = fscr[S_GX], fscr[S_GY], fscr[S_GZ]
    xs, ys, zs, tol, rbuf = fscr[S_X], fscr[S_Y], fscr[S_Z], fscr[S_TOL], fscr[S_R]
    seeds, counts = hscr[0], hscr[1]
    h, w = depth.shape
    # Validate the attitude here rather than in numpy: per-call numpy checks
    # cost more than the detection itself at B = 16.
    err = 0.0
    for i in range(3):
        for j in range(3):
            dot = rot_wb[0, i] * rot_wb[0, j] + rot_wb[1, i] * rot_wb[1, j] + rot_wb[2, i] * rot_wb[2, j]
            e = abs(dot - (1.0 if i == j else 0.0))
            if not e <= err:  # also catches NaN
                err = e if e == e else np.inf
    det = (rot_wb[0, 0] * (rot_wb[1, 1] * rot_wb[2, 2] - rot_wb[1, 2] * rot_wb[2, 1])
           - rot_wb[0, 1] * (rot_wb[1, 0] * rot_wb[2, 2] - rot_wb[1, 2] * rot_wb[2, 0])
           + rot_wb[0, 2] * (rot_wb[1, 0] * rot_wb[2, 1] - rot_wb[1, 1] * rot_wb[2, 0]))
    if not (err < 1e-5 and det > 0.0):
        return STATUS_BAD_ROT
    # Optical -> gravity-aligned rotation R = rot_wb @ rot_bo, optical centre t.
    rot = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            rot[i, j] = rot_wb[i, 0] * rot_bo[0, j] + rot_wb[i, 1] * rot_bo[1, j] + rot_wb[i, 2] * rot_bo[2, j]
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    t0 = rot_wb[0, 0] * mount[0] + rot_wb[0, 1] * mount[1] + rot_wb[0, 2] * mount[2]
    t1 = rot_wb[1, 0] * mount[0] + rot_wb[1, 1] * mount[1] + rot_wb[1, 2] * mount[2]
    t2 = rot_wb[2, 0] * mount[0] + rot_wb[2, 1] * mount[1] + rot_wb[2, 2] * mount[2]

    # 1. Re-project a strided grid of pixels for RANSAC (the full image is only
    #    needed for the final obstacle pass).
    hs = (h + stride - 1) // stride
    ws = (w + stride - 1) // stride
    for gi in range(hs):
        for gj in range(ws):
            g = gi * ws + gj
            z = depth[gi * stride, gj * stride]
            if not (z > 0.0 and z < max_depth_m):
                gok[g] = False  # no return (max range) or dropout (0)
                continue
            rx = rays_x[gi * stride * w + gj * stride]
            ry = rays_y[gi * stride * w + gj * stride]
            gok[g] = True
            gx[g] = t0 + z * (r00 * rx + r01 * ry + r02)
            gy[g] = t1 + z * (r10 * rx + r11 * ry + r12)
            gz[g] = t2 + z * (r20 * rx + r21 * ry + r22)

    # 1b. Keep only points whose local surface (normal from the neighbouring
    #     grid points) is near horizontal: a horizontal band cut through walls
    #     and pillars at one height is otherwise a perfect "floor" consensus.
    n = 0
    n_pool = 0
    for gi in range(hs):
        for gj in range(ws):
            g = gi * ws + gj
            if not gok[g]:
                continue
            # Any of the four one-sided neighbour triangles near horizontal?
            # (Not central differences: a floor point next to a wall or an
            # occluding edge still has a triangle lying on the floor, while a
            # point inside a vertical surface has none.)
            x0 = gx[g]
            y0 = gy[g]
            z0 = gz[g]
            horiz = False
            for k in range(4):
                gu = (g - 1 if gj > 0 else -1) if k % 2 == 0 else (g + 1 if gj < ws - 1 else -1)
                gv = (g - ws if gi > 0 else -1) if k < 2 else (g + ws if gi < hs - 1 else -1)
                if gu >= 0 and gv >= 0 and gok[gu] and gok[gv]:
                    if _tri_horizontal(x0, y0, z0, gx[gu], gy[gu], gz[gu], gx[gv], gy[gv], gz[gv],
                                       cos2_local):
                        horiz = True
                        break
            if not horiz:
                continue
            z = depth[gi * stride, gj * stride]
            xs[n] = gx[g]
            ys[n] = gy[g]
            zs[n] = gz[g]
            tol[n] = tol0 + tol2 * z * z
            if zs[n] < -min_below_m:
                pool[n_pool] = n
                n_pool += 1
            n += 1

    # 2. Gravity-aligned 1-point hypotheses z = z_seed, scored by inlier count.
    n_hyp = u_hyp.shape[0]
    n_cand = 0
    if n_pool >= min_inliers:
        for j in range(n_hyp):
            k = int(u_hyp[j] * n_pool)
            if k >= n_pool:
                k = n_pool - 1
            s = pool[k]
            seeds[j] = s
            c = zs[s]
            cnt = 0
            for i in range(n):
                cnt += abs(zs[i] - c) < tol[i]  # branch-free: vectorises
            counts[j] = cnt
        # 3. Best unsuppressed hypothesis -> refine -> validate; hypotheses whose
        #    seed is an inlier of the refined plane are the same plane: suppress.
        for _ in range(max_candidates):
            best = -1
            best_cnt = min_inliers - 1
            for j in range(n_hyp):
                if counts[j] > best_cnt:
                    best_cnt = counts[j]
                    best = j
            if best < 0:
                break
            counts[best] = -1
            ok, nx, ny, nz, d = _refine_plane(xs, ys, zs, tol, n, 0.0, 0.0, 1.0, -zs[seeds[best]],
                                              n_refine, tan2_tilt, min_extent2)
            if not ok:
                continue  # only this hypothesis is spent: a failed fit says nothing about others
            for j in range(n_hyp):
                s = seeds[j]
                if counts[j] >= 0 and abs(nx * xs[s] + ny * ys[s] + nz * zs[s] + d) < tol[s]:
                    counts[j] = -1
            if d < min_below_m:
                continue
            m = 0
            for i in range(n):
                if abs(nx * xs[i] + ny * ys[i] + nz * zs[i] + d) < tol[i]:
                    rbuf[m] = math.sqrt(xs[i] * xs[i] + ys[i] * ys[i])
                    m += 1
            if m < min_inliers:
                continue
            q = int(near_q * (m - 1))
            near = np.partition(rbuf[:m], q)[q]
            cand[n_cand, 0] = nx
            cand[n_cand, 1] = ny
            cand[n_cand, 2] = nz
            cand[n_cand, 3] = d
            cand[n_cand, 4] = m
            cand[n_cand, 5] = near
            n_cand += 1

    # 4. Planes with a large enough share of the biggest one are floors; the
    #    supporting one is the nearest (horizontally) and always kept, then the
    #    largest others up to max_floors. Chosen ones move to the front of cand.
    top = 0.0
    for k in range(n_cand):
        top = max(top, cand[k, 4])
    n_floor = 0
    for slot in range(max_floors):
        bk = -1
        for k in range(slot, n_cand):
            if cand[k, 4] < min_share * top - 1e-9:
                continue
            if bk < 0:
                bk = k
            elif slot == 0 and cand[k, 5] < cand[bk, 5]:
                bk = k
            elif slot > 0 and cand[k, 4] > cand[bk, 4]:
                bk = k
        if bk < 0:
            break
        for col in range(6):
            tmp = cand[slot, col]
            cand[slot, col] = cand[bk, col]
            cand[bk, col] = tmp
        n_floor += 1

    # 5. Full-resolution pass: drop floor inliers, nearest remaining point.
    dflat = depth.ravel()
    if not _depth_ok(dflat):
        return STATUS_BAD_DEPTH
    min_d2, n_obs = _obstacle_pass(dflat, rays_x, rays_y, r00, r01, r02, r10, r11, r12, r20, r21,
                                   r22, t0, t1, t2, tol0, tol2, max_depth_m, cand, n_floor, d2)
    out[O_MIN_DIST] = math.sqrt(min_d2) if min_d2 < _FAR_D2 else np.inf
    out[O_N_OBS] = n_obs
    out[O_FOUND] = 1.0 if n_floor > 0 else 0.0
    for col in range(4):
        out[O_NX + col] = cand[0, col] if n_floor > 0 else np.nan
    return STATUS_OK


@nb.njit(cache=True)
def _depth_ok(dflat):
    """No NaN, inf or negative depth (kept out of the fastmath pass, which assumes finite values)."""
    ok = True
    for i in range(dflat.shape[0]):
        z = dflat[i]
        ok &= (z >= 0.0) & (z < np.inf)
    return ok


_FAR = np.float32(1e30)    # "no obstacle" sentinel: fastmath code must not see inf
_FAR_D2 = 1e29


@nb.njit(cache=True, fastmath=True)
def _obstacle_pass(dflat, rays_x, rays_y, r00, r01, r02, r10, r11, r12, r20, r21, r22, t0, t1, t2,
                   tol0, tol2, max_depth_m, planes, n_planes, d2):
    """Squared distance from the body origin to the nearest non-floor point, and their count.

    Float32 loops without early exits, each storing one array, so that LLVM
    vectorises them (several times faster than one branchy loop): squared
    distances first, then one pass per floor plane (recomputing the points,
    cheaper than storing them) masking its inliers, then the reduction.
    Depths must already be checked finite and >= 0.
    """
    f32 = np.float32
    n = dflat.shape[0]
    a00, a01, a02, a10, a11, a12 = f32(r00), f32(r01), f32(r02), f32(r10), f32(r11), f32(r12)
    a20, a21, a22, b0, b1, b2 = f32(r20), f32(r21), f32(r22), f32(t0), f32(t1), f32(t2)
    c0, c2, zmax, zero, far = f32(tol0), f32(tol2), f32(max_depth_m), f32(0.0), _FAR
    for i in range(n):
        z = dflat[i]
        rx = rays_x[i]
        ry = rays_y[i]
        x = b0 + z * (a00 * rx + a01 * ry + a02)
        y = b1 + z * (a10 * rx + a11 * ry + a12)
        w = b2 + z * (a20 * rx + a21 * ry + a22)
        dd = x * x + y * y + w * w
        d2[i] = dd if (z > zero) & (z < zmax) else far
    for k in range(n_planes):
        # The plane in optical-ray form: n . p + d = z * (n . (R ray)) + (n . t + d).
        nx, ny, nz = f32(planes[k, 0]), f32(planes[k, 1]), f32(planes[k, 2])
        ex = nx * a00 + ny * a10 + nz * a20
        ey = nx * a01 + ny * a11 + nz * a21
        ez = nx * a02 + ny * a12 + nz * a22
        e0 = nx * b0 + ny * b1 + nz * b2 + f32(planes[k, 3])
        for i in range(n):
            z = dflat[i]
            r = e0 + z * (ex * rays_x[i] + ey * rays_y[i] + ez)
            d2[i] = far if abs(r) < c0 + c2 * z * z else d2[i]
    # Eight running minima: numba's min() does not vectorise as a reduction,
    # and one chain of dependent minss costs ~4 cycles per pixel.
    m0 = m1 = m2 = m3 = m4 = m5 = m6 = m7 = far
    n8 = n - n % 8
    for i in range(0, n8, 8):
        m0 = min(m0, d2[i])
        m1 = min(m1, d2[i + 1])
        m2 = min(m2, d2[i + 2])
        m3 = min(m3, d2[i + 3])
        m4 = min(m4, d2[i + 4])
        m5 = min(m5, d2[i + 5])
        m6 = min(m6, d2[i + 6])
        m7 = min(m7, d2[i + 7])
    for i in range(n8, n):
        m0 = min(m0, d2[i])
    best = min(min(min(m0, m1), min(m2, m3)), min(min(m4, m5), min(m6, m7)))
    cnt = 0
    for i in range(n):
        cnt += d2[i] < f32(_FAR_D2)
    return np.float64(best), cnt


def make_scratch(nbatch: int, h: int, w: int, stride: int, n_hyp: int, max_candidates: int) -> tuple:
    """Work arrays for :func:`detect_batch_kernel`, reusable across calls of one shape."""
    n_max = ((h + stride - 1) // stride) * ((w + stride - 1) // stride)
    fscr = np.empty((nbatch, _N_SCRATCH_ROWS, n_max))
    gok = np.zeros((nbatch, n_max), dtype=np.bool_)
    pool = np.empty((nbatch, n_max), dtype=np.int64)
    hscr = np.zeros((nbatch, 2, n_hyp), dtype=np.int64)     # hypothesis seeds, counts
    cand = np.zeros((nbatch, max_candidates, 6))
    d2 = np.empty((nbatch, h * w), dtype=np.float32)
    return fscr, gok, pool, hscr, cand, d2


@nb.njit(parallel=True, cache=True)
def detect_batch_kernel(depth, rot_wb, rot_bo, mount, rays_x, rays_y, u_hyp, ip, fp,
                        fscr, gok, pool, hscr, cand, d2, out_status, out):
    """Run :func:`_detect_one` over a batch, frames in parallel.

    ``depth`` (B, H, W) float32 z-depth, m; ``rot_wb`` (B, 3, 3) body → world;
    ``rot_bo`` (3, 3) optical → body; ``mount`` (3,) optical centre in the body
    frame, m; ``rays_x``, ``rays_y`` (H * W,) float32 optical-frame pixel rays
    (x, y; z = 1), row-major; ``u_hyp`` (B, n_hyp) uniforms in [0, 1); ``ip``
    int64 and ``fp`` float64 packed parameters (``I_*``, ``F_*``); then the work
    arrays of :func:`make_scratch`. Writes ``out_status`` (B,) int8 and ``out``
    (B, 7) float64 (columns ``O_*``). Few, packed arguments: numba's dispatch
    and per-call reference counting cost about a microsecond per array.
    """
    for b in nb.prange(depth.shape[0]):
        out_status[b] = _detect_one(depth[b], rot_wb[b], rot_bo, mount, rays_x, rays_y, u_hyp[b],
                                    ip, fp, fscr[b], gok[b], pool[b], hscr[b], cand[b], d2[b],
                                    out[b])
