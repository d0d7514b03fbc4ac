"""Load and validate course YAML files into :class:`~scannav.world.course.Course` (format: docs/course_format.md).

A bare name such as ``"static"`` loads the shipped ``courses/static.yaml``;
anything else is a path. Every problem raises :class:`CourseError` whose
message is ``"<file>: <key path>: <problem>"``, e.g.
``".../static.yaml: elements[3].size[1]: must be > 0, got -1.0"``.

Besides the schema, validation checks the course can be flown by a drone of
collision radius ``drone_radius_m`` (default ``FlightConfig().drone_radius_m``,
0.33 m, an AscTec Pelican): the start centre and the whole route keep at least
that clearance from the geometry (exact, via :mod:`scannav.world.distance`),
regions and moving obstacles stay inside the bounds, movers reference known
elements. Units in YAML: metres and degrees (``*_deg`` keys).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..config import FlightConfig
from . import primitives as P
from .course import Area, Course, Goal, Mover, Region, Start
from .course_schema import (_REQ, _TOL_M, ELEMENT_SPECS, NUM, POS, STR, VEC3, CourseError, Spec,  # noqa: F401
                            _build, _check_element, _fail, _mapping, _string, _vector)
from .distance import polyline_clearance, signed_distance
from .geometry import Geometry, PrimitiveRow

COURSES_DIR = Path(__file__).resolve().parent / "courses"
"""Where the shipped courses live."""
EXAMPLES_DIR = COURSES_DIR / "examples"
"""Hand-written example courses (docs/course_format.md, "Example courses"): loaded by path, not in
:func:`list_courses`, and in no training recipe."""

_TOP_KEYS = {"name", "description", "include", "bounds", "elements", "movers", "areas", "start", "goal", "route"}
_REQUIRED_TOP = ("name", "bounds", "elements", "areas", "start", "goal", "route")
_ROUTE_SPACING_M = 0.02


def list_courses() -> list[str]:
    """Names of the shipped courses (``load_course(name)`` loads each)."""
    return sorted(p.stem for p in COURSES_DIR.glob("*.yaml"))


def example_courses() -> list[Path]:
    """Paths of the hand-written example courses in :data:`EXAMPLES_DIR`, sorted by name."""
    return sorted(EXAMPLES_DIR.glob("*.yaml"))


def course_path(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    """Resolve a bare shipped-course name or a path (relative paths against ``relative_to``'s folder)."""
    s = str(name_or_path)
    if isinstance(name_or_path, str) and "/" not in s and "\\" not in s and not s.endswith((".yaml", ".yml")):
        return COURSES_DIR / f"{s}.yaml"
    p = Path(name_or_path)
    if not p.is_absolute() and relative_to is not None:
        p = relative_to.parent / p
    return p


Item = tuple[Path, int, Any]
"""(file it was written in, index in that file's list, raw YAML value)."""


def _read(path: Path, stack: tuple[Path, ...]) -> tuple[dict[str, Any], dict[str, Path], list[Item], list[Item]]:
    """Read one file and, recursively, its ``include``: (merged doc, file of each key, elements, movers)."""
    if path.resolve() in stack:
        _fail(stack[-1], "include", f"include cycle through {path}")
    try:
        text = path.read_text()
    except OSError as e:
        if stack:
            _fail(stack[-1], "include", f"cannot read {path}: {e.strerror}")
        raise CourseError(f"{path}: cannot read course file: {e.strerror}") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise CourseError(f"{path}: YAML syntax error: {e}") from None
    return _read_mapping(raw, path, stack)


def _read_mapping(raw: Any, path: Path, stack: tuple[Path, ...]
                  ) -> tuple[dict[str, Any], dict[str, Path], list[Item], list[Item]]:
    """Split one parsed course document (and its ``include``) into (merged doc, file of each key, elements, movers)."""
    if not isinstance(raw, dict):
        _fail(path, "<top>", f"expected a mapping of course keys, got {type(raw).__name__}")
    for key in raw:
        if key not in _TOP_KEYS:
            _fail(path, str(key), f"unknown key {key!r} (allowed: {', '.join(sorted(_TOP_KEYS))})")
    doc: dict[str, Any] = {}
    src: dict[str, Path] = {}
    elements: list[Item] = []
    movers: list[Item] = []
    if "include" in raw:
        inc = course_path(_string(raw["include"], path, "include"), relative_to=path)
        doc, src, elements, movers = _read(inc, (*stack, path.resolve()))
    for key, value in raw.items():
        if key in ("elements", "movers"):
            if not isinstance(value, list):
                _fail(path, key, f"expected a list, got {type(value).__name__}")
            (elements if key == "elements" else movers).extend((path, i, v) for i, v in enumerate(value))
            doc[key], src[key] = True, path  # presence marker; the items carry their own file
        elif key != "include":
            doc[key], src[key] = value, path
    return doc, src, elements, movers


def _region(v: Any, file: Path, path: str, extra: Spec | None = None) -> tuple[Region, dict[str, Any]]:
    d = _mapping(v, file, path, {"lo": (VEC3, _REQ), "hi": (VEC3, _REQ), **(extra or {})})
    for ax in range(3):
        if not d["hi"][ax] > d["lo"][ax]:
            _fail(file, f"{path}.hi[{ax}]", f"must be > lo[{ax}] {d['lo'][ax]}, got {d['hi'][ax]}")
    return Region(d["lo"], d["hi"]), d


def _fmt(v: Any) -> str:
    """A point as ``(x, y, z)`` with plain numbers, for messages."""
    return "(" + ", ".join(f"{float(a):.3g}" for a in np.asarray(v).ravel()) + ")"


def _inside(r: Region, bounds: Region) -> bool:
    return all(r.lo_m[a] >= bounds.lo_m[a] - _TOL_M and r.hi_m[a] <= bounds.hi_m[a] + _TOL_M for a in range(3))


def mover_offsets_m(movers: tuple[Mover, ...] | list[Mover], s_m: np.ndarray | None = None) -> np.ndarray:
    """Mover offsets (M, 3) in metres: ``axis * s`` with ``s`` = ``s_m`` (M,) or each mover's ``s0_m``."""
    s = np.array([m.s0_m for m in movers], dtype=np.float64) if s_m is None else np.asarray(s_m, dtype=np.float64)
    return np.array([m.axis for m in movers], dtype=np.float64).reshape(-1, 3) * s.reshape(-1, 1)


# --------------------------------------------------------------------------- loader

def load_course(name_or_path: str | Path, drone_radius_m: float | None = None) -> Course:
    """Load, expand and validate a course (see module doc); raises :class:`CourseError`."""
    path = course_path(name_or_path)
    if not path.exists():
        raise CourseError(f"{path}: no such course file (shipped courses: {', '.join(list_courses())})")
    return _build_course(*_read(path, ()), path, drone_radius_m)


def course_from_dict(doc: dict[str, Any], source: str = "<memory>", drone_radius_m: float | None = None,
                     route_spacing_m: float = _ROUTE_SPACING_M) -> Course:
    """Validate and expand a course given as the parsed YAML mapping (the same checks as :func:`load_course`).

    ``source`` names the document in error messages and becomes ``Course.source``; an ``include`` is
    resolved relative to it. The mapping is not modified. Used by :mod:`scannav.world.procgen`, so a
    generated course and its YAML dump load into the same geometry. ``route_spacing_m`` is the route's
    sampling step for the clearance check (the signed distance is 1-Lipschitz, so the true clearance is
    at most half a step below the sampled one).
    """
    path = Path(source)
    return _build_course(*_read_mapping(doc, path, ()), path, drone_radius_m, route_spacing_m)


def _build_course(doc: dict[str, Any], src: dict[str, Path], raw_elements: list[Item], raw_movers: list[Item],
                  path: Path, drone_radius_m: float | None, route_spacing_m: float = _ROUTE_SPACING_M) -> Course:
    radius = FlightConfig().drone_radius_m if drone_radius_m is None else float(drone_radius_m)
    for key in _REQUIRED_TOP:
        if key not in doc:
            _fail(path, key, "missing required key")
    name = _string(doc["name"], src["name"], "name")
    bounds, _ = _region(doc["bounds"], src["bounds"], "bounds")
    rows_of, parsed = _elements(raw_elements, bounds)
    movers = _movers(raw_movers, rows_of)
    geometry = Geometry.from_rows([r for rows in rows_of.values() for r in rows])
    _check_travel(geometry, movers, raw_movers, bounds)
    areas = _areas(doc["areas"], src["areas"], bounds)
    start, sd = _region(doc["start"], src["start"], "start", {"yaw_deg": (NUM, 0.0)})
    goal, _ = _region(doc["goal"], src["goal"], "goal")
    for key, region in (("start", start), ("goal", goal)):
        if not _inside(region, bounds):
            _fail(src[key], key, f"region {region.lo_m}..{region.hi_m} is outside the bounds "
                                 f"{bounds.lo_m}..{bounds.hi_m}")
    # The start must be free whatever the movers do: check s0 and both travel limits.
    s_cases = [None] + ([np.array([getattr(m, a) for m in movers]) for a in ("s_min_m", "s_max_m")] if movers else [])
    for s in s_cases:
        dist, k = signed_distance(geometry, start.center_m[None], mover_offsets_m(movers, s) if movers else None)
        if dist[0] < radius:
            state = "inside" if dist[0] < 0 else f"{dist[0]:.3f} m from"
            _fail(src["start"], "start", f"start centre {_fmt(start.center_m)} is {state} element "
                                         f"{geometry.names[k[0]]!r}; needs >= {radius} m clearance (drone radius)")
    route_m = _route(doc["route"], src["route"], parsed, geometry, bounds, start, goal, movers, radius,
                     route_spacing_m)
    return Course(name=name, bounds=bounds, geometry=geometry, areas=areas,
                  start=Start(start, math.radians(sd["yaw_deg"])), goal=Goal(goal),
                  movers=tuple(movers), route_m=route_m, source=str(path))


def _elements(raw_elements: list[Item], bounds: Region
              ) -> tuple[dict[str, list[PrimitiveRow]], dict[str, tuple[str, dict[str, Any]]]]:
    """Parse and expand the elements: (rows of each element name, (type, parsed keys) of each name)."""
    rows_of: dict[str, list[PrimitiveRow]] = {}
    parsed: dict[str, tuple[str, dict[str, Any]]] = {}
    where: dict[str, tuple[Path, str]] = {}
    for file, i, raw in raw_elements:
        epath = f"elements[{i}]"
        if not isinstance(raw, dict):
            _fail(file, epath, f"expected a mapping with a 'type' key, got {raw!r}")
        if "type" not in raw:
            _fail(file, f"{epath}.type", "missing required key")
        kind = raw["type"]
        if not isinstance(kind, str) or kind not in ELEMENT_SPECS:
            _fail(file, f"{epath}.type", f"unknown element type {kind!r} (known: {', '.join(sorted(ELEMENT_SPECS))})")
        ename = _string(raw["name"], file, f"{epath}.name") if "name" in raw else f"{kind}_{len(rows_of)}"
        if ename in rows_of:
            _fail(file, f"{epath}.name", f"duplicate element name {ename!r} (first at {where[ename][1]} "
                                         f"in {where[ename][0]})")
        d = _mapping(raw, file, epath, ELEMENT_SPECS[kind], ignore=("type", "name"))
        _check_element(kind, d, file, epath)
        try:
            rows_of[ename] = _build(kind, d, ename, bounds)
        except ValueError as e:  # anything the cross-key checks above did not phrase in YAML terms
            _fail(file, epath, str(e))
        parsed[ename], where[ename] = (kind, d), (file, epath)
    return rows_of, parsed


_MOVER_SPEC: Spec = {"name": (STR, _REQ), "elements": (lambda v, f, p: v, _REQ), "axis": (VEC3, _REQ),
                     "limits": (lambda v, f, p: _vector(v, f, p, 2), _REQ), "step": (POS, _REQ), "s0": (NUM, None)}


def _movers(raw_movers: list[Item], rows_of: dict[str, list[PrimitiveRow]]) -> list[Mover]:
    """Parse the movers and tag their elements' rows with the mover index (each element rides on at most one)."""
    movers: list[Mover] = []
    owner: dict[str, str] = {}
    for j, (file, i, raw) in enumerate(raw_movers):
        mpath = f"movers[{i}]"
        d = _mapping(raw, file, mpath, _MOVER_SPEC)
        if not isinstance(d["elements"], list) or not d["elements"]:
            _fail(file, f"{mpath}.elements", f"expected a non-empty list of element names, got {d['elements']!r}")
        axis = np.asarray(d["axis"])
        if np.linalg.norm(axis) < 1e-9:
            _fail(file, f"{mpath}.axis", "must not be the zero vector")
        s_min, s_max = d["limits"]
        if not s_max > s_min:
            _fail(file, f"{mpath}.limits", f"expected [s_min, s_max] with s_max > s_min, got {[s_min, s_max]}")
        s0 = min(max(0.0, s_min), s_max) if d["s0"] is None else d["s0"]
        if not s_min <= s0 <= s_max:
            _fail(file, f"{mpath}.s0", f"must lie within limits [{s_min}, {s_max}], got {s0}")
        for k, ename in enumerate(d["elements"]):
            ename = _string(ename, file, f"{mpath}.elements[{k}]")
            if ename not in rows_of:
                _fail(file, f"{mpath}.elements[{k}]", f"unknown element {ename!r}")
            if ename in owner:
                _fail(file, f"{mpath}.elements[{k}]", f"element {ename!r} already moves with mover {owner[ename]!r}")
            owner[ename] = d["name"]
            for r in rows_of[ename]:
                r.mover = j
        movers.append(Mover(d["name"], tuple(float(a) for a in axis / np.linalg.norm(axis)), s_min, s_max,
                            d["step"], s0))
    return movers


def _check_travel(geometry: Geometry, movers: list[Mover], raw_movers: list[Item], bounds: Region) -> None:
    """Moving obstacles must stay inside the bounds over their whole travel (paper §4.1: walls reach the walls)."""
    for j, m in enumerate(movers):
        for s in (m.s_min_m, m.s_max_m):
            s_all = np.array([mm.s0_m for mm in movers])
            s_all[j] = s
            lo, hi = geometry.aabb_m(mover_offsets_m(movers, s_all))
            bad = (geometry.mover == j) & (np.any(lo < np.asarray(bounds.lo_m) - _TOL_M, axis=1)
                                           | np.any(hi > np.asarray(bounds.hi_m) + _TOL_M, axis=1))
            if np.any(bad):
                _fail(raw_movers[j][0], f"movers[{raw_movers[j][1]}].limits",
                      f"element {geometry.names[int(np.argmax(bad))]!r} leaves the bounds at s = {s:g} m")


def _areas(raw: Any, file: Path, bounds: Region) -> tuple[Area, ...]:
    """The ordered, named areas, each inside the bounds."""
    if not isinstance(raw, list) or not raw:
        _fail(file, "areas", "expected a non-empty list of {name, lo, hi}")
    areas: list[Area] = []
    for i, item in enumerate(raw):
        region, d = _region(item, file, f"areas[{i}]", {"name": (STR, _REQ)})
        if not _inside(region, bounds):
            _fail(file, f"areas[{i}]", f"area {d['name']!r} {region.lo_m}..{region.hi_m} is out of the bounds")
        if d["name"] in [a.name for a in areas]:
            _fail(file, f"areas[{i}].name", f"duplicate area name {d['name']!r}")
        areas.append(Area(d["name"], region))
    return tuple(areas)


def _route(raw: Any, file: Path, parsed: dict[str, tuple[str, dict[str, Any]]], geometry: Geometry, bounds: Region,
           start: Region, goal: Region, movers: list[Mover], radius: float,
           spacing_m: float = _ROUTE_SPACING_M) -> np.ndarray:
    """Parse the route (points and ``{follow: <pipe>}`` items) and check it is flyable."""
    if not isinstance(raw, list):
        _fail(file, "route", f"expected a list of [x, y, z] points, got {type(raw).__name__}")
    pts: list[tuple[float, ...]] = []
    item: list[int] = []  # route item each vertex came from
    for i, v in enumerate(raw):
        if isinstance(v, dict):
            d = _mapping(v, file, f"route[{i}]", {"follow": (STR, _REQ)})
            if d["follow"] not in parsed or parsed[d["follow"]][0] != "pipe":
                _fail(file, f"route[{i}].follow", f"{d['follow']!r} is not a pipe element")
            pd = parsed[d["follow"]][1]
            line = P.pipe_centerline(pd["start"], math.radians(pd["heading_deg"]), pd["sections"])
            pts += [(x, y, pd["z"]) for x, y in line]
            item += [i] * len(line)
        else:
            pts.append(_vector(v, file, f"route[{i}]", 3))
            item.append(i)
    if len(pts) < 2:
        _fail(file, "route", f"needs at least 2 points, got {len(pts)}")
    route = np.array(pts, dtype=np.float64)
    for k, p in enumerate(route):
        if not Region(bounds.lo_m, bounds.hi_m).contains(p):
            _fail(file, f"route[{item[k]}]", f"point {_fmt(p)} is outside the bounds {bounds.lo_m}..{bounds.hi_m}")
    if not start.contains(route[0]):
        _fail(file, "route[0]", f"first point {_fmt(route[0])} is not inside the start region")
    if not goal.contains(route[-1]):
        _fail(file, f"route[{item[-1]}]", f"last point {_fmt(route[-1])} is not inside the goal region")
    off = mover_offsets_m(movers) if movers else None
    dist, at, seg, prim = polyline_clearance(geometry, route, spacing_m, off)
    if dist < radius:
        where = (f"route[{item[seg]}]" if np.allclose(at, route[seg]) else
                 f"route[{item[seg + 1]}]" if np.allclose(at, route[seg + 1]) else
                 f"route[{item[seg]}]..route[{item[seg + 1]}]")
        state = "inside" if dist < 0 else f"{dist:.3f} m from"
        _fail(file, where, f"route point {_fmt(at)} is {state} element {geometry.names[prim]!r}; "
                           f"the route needs >= {radius} m clearance (drone radius)")
    return route
