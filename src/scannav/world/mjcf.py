"""MJCF export of any course, and a MuJoCo ``mj_multiRay`` depth reference.

Two uses (DESIGN.md, "Primitives are exported to MJCF"):

* **Viewing.** :func:`export_mjcf` writes a course as an MJCF file that opens
  in MuJoCo's viewer (``python -m mujoco.viewer --mjcf=OUT.xml``): every
  primitive is a static geom in ``worldbody``, with a light, a framed free
  camera, start/goal/route markers (sites, which rays never hit).
* **An independent depth reference.** :class:`MjRayCaster` renders z-depth
  images with MuJoCo's own ray-geom intersection code (``mujoco.mj_multiRay``),
  so the project's numba caster can be cross-checked against code it shares
  nothing with (tests/test_crosscheck_mujoco.py).

Frames and units: world frame x along the course, y left, z up, metres.
Boxes are yawed about world z only; MuJoCo boxes take half extents as
``size`` and cylinders ``size="radius half_height"`` along their local z, which
matches :mod:`scannav.world.geometry` exactly, so no conversion is needed
beyond the yaw quaternion ``(cos(yaw/2), 0, 0, sin(yaw/2))``.

Moving obstacles (paper §4.1, §6): the exported file places each mover at the
offset given (default 0). Each mover's geoms ride on a mocap body
``mover_<k>``, so :class:`MjRayCaster` moves them per frame by writing
``data.mocap_pos`` and calling ``mj_forward`` (see ``_build_tree`` for why not
``model.geom_pos``).
"""

from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from ..config import CameraConfig
from ..sensors.camera import camera_pose_world
from .course import Course
from .geometry import KIND_BOX, KIND_CYL, SEM_CEILING, SEM_FLOOR, Geometry

# Viewer geom groups (groups 0-2 are shown by default; keys 0-5 toggle them),
# so a user can hide the ceiling to look inside a building.
_GROUP_BY_SEMANTIC = {SEM_FLOOR: 1, SEM_CEILING: 2}


def _f(x: float) -> str:
    """Format one float for MJCF: 12 significant digits (sub-nanometre at course scale)."""
    return format(float(x), ".12g")


def _vec(xs) -> str:
    return " ".join(_f(x) for x in xs)


def _unique_names(geometry: Geometry) -> list[str]:
    """Geom names from ``geometry.names``, made unique (MuJoCo requires it) and never empty."""
    kinds = {KIND_BOX: "box", KIND_CYL: "cyl"}
    base = [
        (geometry.names[i] if geometry.names and geometry.names[i] else kinds.get(int(geometry.kind[i]), "geom"))
        for i in range(geometry.n)
    ]
    counts: dict[str, int] = {}
    for b in base:
        counts[b] = counts.get(b, 0) + 1
    used: set[str] = set()
    out = []
    for i, b in enumerate(base):
        name = b if counts[b] == 1 else f"{b}#{i}"
        while name in used:  # an explicit name may already look like "x#3"
            name += "_"
        used.add(name)
        out.append(name)
    return out


def _check_offsets(geometry: Geometry, offsets_m: np.ndarray | None, arg: str = "offsets_m") -> np.ndarray:
    """Return (M, 3) float64 mover offsets, zeros if None; ValueError on a bad shape or non-finite value."""
    m = geometry.n_movers
    if offsets_m is None:
        return np.zeros((m, 3))
    off = np.asarray(offsets_m, dtype=np.float64)
    if off.ndim != 2 or off.shape[1] != 3 or off.shape[0] < m:
        raise ValueError(f"{arg} must have shape (M >= {m}, 3) for {m} movers, got {off.shape}")
    if not np.all(np.isfinite(off)):
        raise ValueError(f"{arg} must be finite")
    return off


def _check_geometry(geometry: Geometry) -> None:
    if not isinstance(geometry, Geometry):
        raise ValueError(f"geometry must be a Geometry, got {type(geometry).__name__}")
    for key in ("center_m", "half_m", "yaw_rad"):
        if not np.all(np.isfinite(getattr(geometry, key))):
            raise ValueError(f"geometry.{key} must be finite")
    bad = ~np.isin(geometry.kind, (KIND_BOX, KIND_CYL))
    if np.any(bad):
        raise ValueError(f"geometry.kind has unknown kind {int(geometry.kind[bad][0])} at row {int(np.argmax(bad))}")


def _build_tree(geometry: Geometry, offsets_m: np.ndarray | None, name: str, course: Course | None) -> ET.Element:
    _check_geometry(geometry)
    off = _check_offsets(geometry, offsets_m)
    root = ET.Element("mujoco", model=name)
    ET.SubElement(root, "compiler", angle="radian")
    # No dynamics here: the file is for viewing and ray casting only.
    ET.SubElement(root, "option", gravity="0 0 0")
    if geometry.n:
        lo, hi = geometry.aabb_m(off)
        lo, hi = lo.min(axis=0), hi.max(axis=0)
    else:
        lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    mid, extent = 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1.0)
    # The viewer's free camera orbits statistic/center at a distance set by extent.
    ET.SubElement(root, "statistic", center=_vec(mid), extent=_f(extent))
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", azimuth="-120", elevation="-35", offwidth="1280", offheight="960")
    ET.SubElement(visual, "headlight", ambient="0.35 0.35 0.35", diffuse="0.5 0.5 0.5", specular="0.1 0.1 0.1")
    ET.SubElement(visual, "map", znear="0.01", zfar="200")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="sun", directional="true", pos=_vec(mid + [0.0, 0.0, extent + 5.0]),
                  dir="-0.3 -0.2 -1", diffuse="0.6 0.6 0.6", castshadow="false")
    # A fixed overview camera (select it in the viewer with '['/']'); rays ignore cameras.
    cam_pos = mid + np.array([-1.2, -1.2, 1.2]) * extent
    fwd = (mid - cam_pos) / np.linalg.norm(mid - cam_pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    # MuJoCo cameras look along their local -z with local y up.
    ET.SubElement(world, "camera", name="overview", pos=_vec(cam_pos), xyaxes=_vec([*right, *np.cross(right, fwd)]))
    # Static primitives sit in worldbody; each mover's primitives ride on a
    # mocap body "mover_<k>" placed at that mover's offset, their geom pos being
    # the offset-0 centre. (Moving geoms by writing model.geom_pos instead would
    # leave the world body's compile-time BVH stale, and mj_multiRay's body
    # bounding-volume test then silently misses a mover that left it.)
    mover_body: dict[int, ET.Element] = {}
    for k in sorted({int(k) for k in geometry.mover if k >= 0}):
        mover_body[k] = ET.SubElement(world, "body", name=f"mover_{k}", mocap="true", pos=_vec(off[k]))
    for i, gname in enumerate(_unique_names(geometry)):
        yaw = float(geometry.yaw_rad[i])
        attrs = {
            "name": gname,
            "pos": _vec(geometry.center_m[i]),
            "rgba": _vec([*(geometry.color[i] / 255.0), 1.0]),  # alpha 0 would hide it from mj_ray
            "group": str(_GROUP_BY_SEMANTIC.get(int(geometry.semantic[i]), 0)),
            # contype/conaffinity stay at their default 1: MuJoCo only builds the
            # bounding-volume hierarchy mj_multiRay culls with for collidable geoms.
            # Geoms on bodies welded to the world never generate contacts anyway.
        }
        if geometry.kind[i] == KIND_BOX:
            attrs.update(type="box", size=_vec(geometry.half_m[i]),
                         quat=_vec([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]))
        else:
            attrs.update(type="cylinder", size=_vec([geometry.half_m[i, 0], geometry.half_m[i, 2]]))
        parent = mover_body[int(geometry.mover[i])] if geometry.mover[i] >= 0 else world
        ET.SubElement(parent, "geom", **attrs)
    if course is not None:
        # Start marker on a mocap body so a script can move it with data.mocap_pos.
        start = ET.SubElement(world, "body", name="start", mocap="true", pos=_vec(course.start.region.center_m))
        ET.SubElement(start, "site", name="start_marker", type="sphere", size="0.15", rgba="0.1 0.9 0.1 0.8")
        ET.SubElement(start, "site", name="start_heading", type="capsule", size="0.03",
                      fromto=_vec([0, 0, 0, 0.5 * math.cos(course.start.yaw_rad), 0.5 * math.sin(course.start.yaw_rad), 0]),
                      rgba="0.1 0.9 0.1 0.8")
        g = course.goal.region
        ET.SubElement(world, "site", name="goal_region", type="box", pos=_vec(g.center_m),
                      size=_vec(0.5 * (np.asarray(g.hi_m) - np.asarray(g.lo_m))), rgba="0.9 0.1 0.1 0.25")
        route = np.asarray(course.route_m, dtype=np.float64)
        for k in range(len(route) - 1):
            if np.linalg.norm(route[k + 1] - route[k]) > 1e-9:
                ET.SubElement(world, "site", name=f"route_{k}", type="capsule", size="0.02",
                              fromto=_vec([*route[k], *route[k + 1]]), rgba="1 0.8 0 0.6")
    return root


def geometry_to_mjcf(geometry: Geometry, offsets_m: np.ndarray | None = None, name: str = "course",
                     course: Course | None = None) -> str:
    """MJCF XML for ``geometry`` with movers at ``offsets_m`` (M, 3) metres (default 0).

    ``course``, if given, adds the start marker (mocap body with sites), the goal
    region and the route as sites; sites are not seen by ray casts.
    """
    root = _build_tree(geometry, offsets_m, name, course)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def _check_course(course: Course) -> None:
    """ValueError naming the first inconsistency that would make the export wrong."""
    if not isinstance(course, Course):
        raise ValueError(f"course must be a Course, got {type(course).__name__}")
    _check_geometry(course.geometry)
    if course.geometry.n == 0:
        raise ValueError(f"course {course.name!r} ({course.source}) has no geometry")
    if course.geometry.n_movers > len(course.movers):
        raise ValueError(f"course {course.name!r}: geometry references mover {course.geometry.n_movers - 1} "
                         f"but only {len(course.movers)} movers are defined")
    route = np.asarray(course.route_m)
    if route.ndim != 2 or route.shape[1] != 3 or len(route) < 2 or not np.all(np.isfinite(route)):
        raise ValueError(f"course {course.name!r}: route_m must be a finite (K>=2, 3) array, got shape {route.shape}")
    for key, reg in (("bounds", course.bounds), ("start.region", course.start.region), ("goal.region", course.goal.region)):
        lo, hi = np.asarray(reg.lo_m, dtype=float), np.asarray(reg.hi_m, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo)) or not np.all(lo <= hi):
            raise ValueError(f"course {course.name!r}: {key} must have finite lo_m <= hi_m, got {reg.lo_m}, {reg.hi_m}")
    if not math.isfinite(course.start.yaw_rad):
        raise ValueError(f"course {course.name!r}: start.yaw_rad must be finite")


def course_to_mjcf(course: Course, offsets_m: np.ndarray | None = None) -> str:
    """MJCF XML for a whole course (geometry plus start/goal/route markers); see :func:`geometry_to_mjcf`."""
    _check_course(course)
    return geometry_to_mjcf(course.geometry, offsets_m, name=course.name, course=course)


def export_mjcf(course: Course, out_path: str | os.PathLike, offsets_m: np.ndarray | None = None) -> Path:
    """Write ``course`` as MJCF to ``out_path`` atomically (temp file + ``os.replace``); return the path.

    The XML is compiled by MuJoCo before anything is written, so an invalid
    course or an unwritable/missing output directory raises ValueError and
    leaves no file behind (an existing file at ``out_path`` is untouched).
    """
    out = Path(out_path)
    xml = course_to_mjcf(course, offsets_m)
    try:
        mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:  # mujoco raises ValueError today; be robust to its type
        raise ValueError(f"course {course.name!r}: MuJoCo rejected the exported MJCF: {exc}") from exc
    if out.exists() and out.is_dir():
        raise ValueError(f"out_path {str(out)!r} is a directory")
    if not out.parent.is_dir():
        raise ValueError(f"out_path {str(out)!r}: directory {str(out.parent)!r} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    except OSError as exc:
        raise ValueError(f"out_path {str(out)!r}: cannot create a file there: {exc}") from exc
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(xml)
        os.replace(tmp, out)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise ValueError(f"out_path {str(out)!r}: writing failed: {exc}") from exc
        raise
    return out


class MjRayCaster:
    """Depth images from MuJoCo's ray caster (one ``mj_multiRay`` call per frame).

    Same conventions as the project's camera (docs/conventions.md): optical
    frame x right, y down, z forward; pixel centres at (u + 0.5, v + 0.5);
    ``fx = fy = W / (2 tan(hfov/2))``; output is z-depth, and a ray with no hit
    within ``max_range_m`` (as z-depth) reads exactly ``max_range_m``.
    """

    def __init__(self, geometry: Geometry, cam_cfg: CameraConfig) -> None:
        self.geometry = geometry
        self.cfg = cam_cfg
        self.model = mujoco.MjModel.from_xml_string(geometry_to_mjcf(geometry))
        self.data = mujoco.MjData(self.model)
        names = _unique_names(geometry)
        self._geom_id = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, nm) for nm in names],
                                 dtype=np.int64)
        if np.any(self._geom_id < 0):
            raise ValueError("MjRayCaster: exported model lost a primitive geom")
        # MuJoCo orders geoms by body, so keep the map back to primitive rows.
        self._primitive_of_geom = np.full(self.model.ngeom, -1, dtype=np.int64)
        self._primitive_of_geom[self._geom_id] = np.arange(geometry.n)
        self.last_primitive = np.full((cam_cfg.height_px, cam_cfg.width_px), -1, dtype=np.int64)
        """(H, W) primitive row hit by each pixel in the last render, -1 for none within range."""
        # mocap slot of each mover's body (-1 for a mover index no primitive uses).
        self._mocap_of_mover = np.full(geometry.n_movers, -1, dtype=np.int64)
        for k in range(geometry.n_movers):
            bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"mover_{k}")
            if bid >= 0:
                self._mocap_of_mover[k] = self.model.body_mocapid[bid]
        self._has_body = self._mocap_of_mover >= 0
        # Optical-frame rays through pixel centres, z = 1, then unit length so
        # mj_multiRay returns metres; z-depth = distance * unit_z.
        h, w = cam_cfg.height_px, cam_cfg.width_px
        u = (np.arange(w) + 0.5 - cam_cfg.cx_px) / cam_cfg.fx_px
        v = (np.arange(h) + 0.5 - cam_cfg.cy_px) / cam_cfg.fy_px
        rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((h, w))), axis=-1).reshape(-1, 3)
        norm = np.linalg.norm(rays, axis=1)
        self._rays_opt_unit = rays / norm[:, None]
        self._unit_z = self._rays_opt_unit[:, 2].copy()
        # Any hit with z-depth <= max_range has ray length <= max_range * max(norm).
        self._cutoff_m = float(cam_cfg.max_range_m * norm.max() * 1.01 + 1e-6)
        self._geomid = np.empty(h * w, dtype=np.int32)
        self._dist = np.empty(h * w, dtype=np.float64)
        mujoco.mj_forward(self.model, self.data)

    def set_mover_offsets(self, mover_offsets_m: np.ndarray | None) -> None:
        """Place every mover at its (M, 3) world offset, metres (None: all at 0)."""
        off = _check_offsets(self.geometry, mover_offsets_m, "mover_offsets_m")
        if self._has_body.any():
            self.data.mocap_pos[self._mocap_of_mover[self._has_body]] = off[: len(self._has_body)][self._has_body]
        mujoco.mj_forward(self.model, self.data)

    def render_depth(self, pos_world_m: np.ndarray, rot_world_body: np.ndarray,
                     mover_offsets_m: np.ndarray | None = None) -> np.ndarray:
        """(H, W) float32 z-depth, metres, for the drone at ``pos_world_m`` (3,) with ``rot_world_body`` (3, 3)."""
        pos = np.asarray(pos_world_m, dtype=np.float64)
        rot = np.asarray(rot_world_body, dtype=np.float64)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"pos_world_m must be a finite (3,) array, got shape {pos.shape}")
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise ValueError(f"rot_world_body must be a finite (3, 3) array, got shape {rot.shape}")
        self.set_mover_offsets(mover_offsets_m)
        cam_pos, rot_world_opt = camera_pose_world(pos, rot, self.cfg)
        vec = np.ascontiguousarray(self._rays_opt_unit @ np.asarray(rot_world_opt).T)
        n = len(self._dist)
        mujoco.mj_multiRay(self.model, self.data, np.ascontiguousarray(cam_pos, dtype=np.float64), vec.ravel(),
                           None, 1, -1, self._geomid, self._dist, None, n, self._cutoff_m)
        depth = self._dist * self._unit_z
        rmax = self.cfg.max_range_m
        miss = (self._geomid < 0) | (self._dist < 0) | (depth > rmax)
        depth[miss] = rmax
        prim = self._primitive_of_geom[np.maximum(self._geomid, 0)]
        prim[miss] = -1
        self.last_primitive = prim.reshape(self.cfg.height_px, self.cfg.width_px)
        return depth.reshape(self.cfg.height_px, self.cfg.width_px).astype(np.float32)
