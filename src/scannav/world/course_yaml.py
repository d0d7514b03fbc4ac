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
from typing import Any, Callable, NoReturn

import numpy as np
import yaml

from ..config import FlightConfig
from . import primitives as P
from .course import Area, Course, Goal, Mover, Region, Start
from .distance import polyline_clearance, signed_distance
from .geometry import Geometry, PrimitiveRow

COURSES_DIR = Path(__file__).resolve().parent / "courses"
"""Where the shipped courses live."""

_TOP_KEYS = {"name", "description", "include", "bounds", "elements", "movers", "areas", "start", "goal", "route"}
_REQUIRED_TOP = ("name", "bounds", "elements", "areas", "start", "goal", "route")
_TOL_M = 1e-6
_ROUTE_SPACING_M = 0.02


class CourseError(ValueError):
    """A course file is malformed or describes a course that cannot be flown."""


def _fail(file: Path | str, path: str, problem: str) -> NoReturn:
    raise CourseError(f"{file}: {path}: {problem}")


# --------------------------------------------------------------------------- scalar parsers

def _number(v: Any, file: Path, path: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(file, path, f"expected a number, got {type(v).__name__} {v!r}")
    if not math.isfinite(v):
        _fail(file, path, f"must be finite, got {v}")
    if positive and not v > 0:
        _fail(file, path, f"must be > 0, got {v}")
    return float(v)


def _vector(v: Any, file: Path, path: str, n: int, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(v, list):
        _fail(file, path, f"expected a list of {n} numbers, got {type(v).__name__} {v!r}")
    if len(v) != n:
        _fail(file, path, f"expected a list of {n} numbers, got {len(v)}")
    return tuple(_number(x, file, f"{path}[{i}]", positive) for i, x in enumerate(v))


def _int(v: Any, file: Path, path: str, min_value: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        _fail(file, path, f"expected an integer, got {type(v).__name__} {v!r}")
    if v < min_value:
        _fail(file, path, f"must be >= {min_value}, got {v}")
    return v


def _string(v: Any, file: Path, path: str) -> str:
    if not isinstance(v, str) or not v:
        _fail(file, path, f"expected a non-empty string, got {v!r}")
    return v


def _color(v: Any, file: Path, path: str) -> tuple[int, int, int]:
    if not isinstance(v, list) or len(v) != 3:
        _fail(file, path, f"expected a list of 3 integers 0-255, got {v!r}")
    out = tuple(_int(c, file, f"{path}[{i}]", 0) for i, c in enumerate(v))
    for i, c in enumerate(out):
        if c > 255:
            _fail(file, f"{path}[{i}]", f"must be <= 255, got {c}")
    return out  # type: ignore[return-value]


_REQ = object()
"""Marks a required key in a spec."""
Parser = Callable[[Any, Path, str], Any]
Spec = dict[str, tuple[Parser, Any]]


def _mapping(v: Any, file: Path, path: str, spec: Spec, ignore: tuple[str, ...] = ()) -> dict[str, Any]:
    """Parse a YAML mapping against ``spec`` (key -> (parser, default or _REQ))."""
    if not isinstance(v, dict):
        _fail(file, path, f"expected a mapping, got {type(v).__name__} {v!r}")
    for key in v:
        if key not in spec and key not in ignore:
            _fail(file, f"{path}.{key}" if path else str(key),
                  f"unknown key {key!r} (allowed: {', '.join(sorted([*spec, *ignore]))})")
    out = {}
    for key, (parse, default) in spec.items():
        sub = f"{path}.{key}" if path else key
        if key in v:
            out[key] = parse(v[key], file, sub)
        elif default is _REQ:
            _fail(file, sub, "missing required key")
        else:
            out[key] = default
    return out


def _list_of(spec: Spec) -> Parser:
    def parse(v: Any, file: Path, path: str) -> list[dict[str, Any]]:
        if not isinstance(v, list):
            _fail(file, path, f"expected a list, got {type(v).__name__} {v!r}")
        return [_mapping(x, file, f"{path}[{i}]", spec) for i, x in enumerate(v)]
    return parse


NUM: Parser = lambda v, f, p: _number(v, f, p)          # noqa: E731
POS: Parser = lambda v, f, p: _number(v, f, p, True)    # noqa: E731
VEC2: Parser = lambda v, f, p: _vector(v, f, p, 2)      # noqa: E731
VEC3: Parser = lambda v, f, p: _vector(v, f, p, 3)      # noqa: E731
SIZE3: Parser = lambda v, f, p: _vector(v, f, p, 3, True)  # noqa: E731
INT: Parser = lambda v, f, p: _int(v, f, p)             # noqa: E731
STR: Parser = _string
COLOR: Parser = _color


def _section(v: Any, file: Path, path: str) -> P.PipeSection:
    if isinstance(v, dict) and "straight" in v:
        d = _mapping(v, file, path, {"straight": (POS, _REQ)})
        return P.PipeSection(length_m=d["straight"])
    d = _mapping(v, file, path, {"arc_deg": (NUM, _REQ), "radius": (POS, _REQ)})
    if d["arc_deg"] == 0:
        _fail(file, f"{path}.arc_deg", "must not be 0 (use {straight: length})")
    return P.PipeSection(angle_rad=math.radians(d["arc_deg"]), radius_m=d["radius"])


def _sections(v: Any, file: Path, path: str) -> list[P.PipeSection]:
    if not isinstance(v, list) or not v:
        _fail(file, path, f"expected a non-empty list of {{straight: L}} or {{arc_deg: A, radius: R}}, got {v!r}")
    return [_section(x, file, f"{path}[{i}]") for i, x in enumerate(v)]


# --------------------------------------------------------------------------- element types

_WINDOW = {"offset": (NUM, _REQ), "width": (POS, _REQ), "z_bottom": (NUM, _REQ), "z_top": (NUM, _REQ)}
_OPENING = {"lo": (VEC2, _REQ), "hi": (VEC2, _REQ)}
_WALL = {"center": (VEC2, _REQ), "length": (POS, _REQ), "yaw_deg": (NUM, 0.0), "thickness": (POS, 0.2),
         "height": (POS, _REQ), "base_z": (NUM, 0.0), "windows": (_list_of(_WINDOW), []),
         "color": (COLOR, P.COLOR_WALL)}

ELEMENT_SPECS: dict[str, Spec] = {
    "box": {"center": (VEC3, _REQ), "size": (SIZE3, _REQ), "yaw_deg": (NUM, 0.0), "color": (COLOR, P.COLOR_BOX)},
    "cylinder": {"center": (VEC3, _REQ), "radius": (POS, _REQ), "height": (POS, _REQ),
                 "color": (COLOR, P.COLOR_CYLINDER)},
    "wall": {k: v for k, v in _WALL.items() if k != "windows"},
    "window_wall": _WALL,
    "net": {"center": (VEC2, _REQ), "length": (POS, _REQ), "yaw_deg": (NUM, 0.0), "base_z": (NUM, 0.0),
            "height": (POS, _REQ), "pitch": (POS, 0.25), "strand": (POS, 0.04), "color": (COLOR, P.COLOR_NET)},
    "pipe": {"start": (VEC2, _REQ), "heading_deg": (NUM, 0.0), "z": (NUM, _REQ), "sections": (_sections, _REQ),
             "inner_width": (POS, 1.1), "inner_height": (POS, 1.1), "wall": (POS, 0.1),
             "color": (COLOR, P.COLOR_PIPE)},
    "stairs": {"start": (VEC2, _REQ), "yaw_deg": (NUM, 0.0), "z_from": (NUM, _REQ), "z_to": (NUM, _REQ),
               "steps": (INT, _REQ), "tread": (POS, _REQ), "width": (POS, _REQ), "color": (COLOR, P.COLOR_STAIRS)},
    "tree": {"base": (VEC2, _REQ), "base_z": (NUM, 0.0), "trunk_radius": (POS, 0.15), "crown_bottom": (POS, _REQ),
             "crown_top": (POS, _REQ), "crown_radius": (POS, _REQ), "layers": (INT, 2),
             "trunk_color": (COLOR, P.COLOR_TRUNK), "crown_color": (COLOR, P.COLOR_CROWN)},
    "floor": {"lo": (VEC2, None), "hi": (VEC2, None), "z": (NUM, None), "thickness": (POS, 0.1),
              "color": (COLOR, P.COLOR_FLOOR)},
    "ceiling": {"lo": (VEC2, None), "hi": (VEC2, None), "z": (NUM, None), "thickness": (POS, 0.1),
                "color": (COLOR, P.COLOR_CEILING)},
    "boundary_walls": {"thickness": (POS, 0.2), "color": (COLOR, P.COLOR_BOUNDARY)},
    "slab": {"lo": (VEC2, _REQ), "hi": (VEC2, _REQ), "z_bottom": (NUM, _REQ), "z_top": (NUM, _REQ),
             "openings": (_list_of(_OPENING), []), "color": (COLOR, P.COLOR_SLAB)},
    "sign": {"center": (VEC3, _REQ), "width": (POS, _REQ), "height": (POS, _REQ), "thickness": (POS, 0.1),
             "yaw_deg": (NUM, 0.0), "color": (COLOR, P.COLOR_SIGN)},
}
"""YAML keys of each element type: key -> (parser, default); documented in docs/course_format.md."""


def _check_element(kind: str, d: dict[str, Any], file: Path, path: str) -> None:
    """Cross-key checks, so that errors carry YAML key paths rather than Python argument names."""
    def need(ok: bool, key: str, problem: str) -> None:
        if not ok:
            _fail(file, f"{path}.{key}", problem)
    if kind == "window_wall":
        half, top = 0.5 * d["length"], d["base_z"] + d["height"]
        for j, w in enumerate(d["windows"]):
            need(w["z_top"] > w["z_bottom"], f"windows[{j}].z_top", f"must be > z_bottom {w['z_bottom']}")
            lo, hi = w["offset"] - 0.5 * w["width"], w["offset"] + 0.5 * w["width"]
            need(lo >= -half - _TOL_M and hi <= half + _TOL_M, f"windows[{j}]",
                 f"opening spans {lo:g}..{hi:g} m along the wall, outside the wall's {-half:g}..{half:g} m")
            need(w["z_bottom"] >= d["base_z"] - _TOL_M and w["z_top"] <= top + _TOL_M, f"windows[{j}]",
                 f"opening spans z {w['z_bottom']:g}..{w['z_top']:g} m, outside the wall's {d['base_z']:g}..{top:g} m")
    elif kind == "net":
        need(d["strand"] < d["pitch"], "strand", f"must be < pitch {d['pitch']}, got {d['strand']}")
    elif kind == "stairs":
        need(d["z_to"] > d["z_from"], "z_to", f"must be > z_from {d['z_from']}, got {d['z_to']}")
    elif kind == "tree":
        need(d["crown_top"] > d["crown_bottom"], "crown_top", f"must be > crown_bottom {d['crown_bottom']}")
        need(d["trunk_radius"] < d["crown_radius"], "trunk_radius", f"must be < crown_radius {d['crown_radius']}")
    elif kind == "pipe":
        for j, sec in enumerate(d["sections"]):
            need(sec.angle_rad == 0.0 or sec.radius_m > 0.5 * d["inner_width"] + d["wall"], f"sections[{j}].radius",
                 f"must be > inner_width/2 + wall = {0.5 * d['inner_width'] + d['wall']:g} (the inner wall would fold)")
    elif kind == "slab":
        need(d["z_top"] > d["z_bottom"], "z_top", f"must be > z_bottom {d['z_bottom']}")
        for ax in (0, 1):
            need(d["hi"][ax] > d["lo"][ax], f"hi[{ax}]", f"must be > lo[{ax}] {d['lo'][ax]}")
        for j, o in enumerate(d["openings"]):
            ok = all(d["lo"][ax] - _TOL_M <= o["lo"][ax] < o["hi"][ax] <= d["hi"][ax] + _TOL_M for ax in (0, 1))
            need(ok, f"openings[{j}]", f"opening {list(o['lo'])}..{list(o['hi'])} is empty or not inside the slab")


def _build(kind: str, d: dict[str, Any], name: str, bounds: Region) -> list[PrimitiveRow]:
    """Expand one parsed element into primitive rows."""
    rad = math.radians
    lo, hi = bounds.lo_m, bounds.hi_m
    if kind == "box":
        return P.box_element(d["center"], d["size"], rad(d["yaw_deg"]), color=d["color"], name=name)
    if kind == "cylinder":
        return P.cylinder_element(d["center"], d["radius"], d["height"], color=d["color"], name=name)
    if kind in ("wall", "window_wall"):
        wins = [P.Window(w["offset"], w["width"], w["z_bottom"], w["z_top"]) for w in d.get("windows", [])]
        return P.window_wall(d["center"], d["length"], rad(d["yaw_deg"]), d["thickness"], d["height"], d["base_z"],
                             wins, color=d["color"], name=name)
    if kind == "net":
        return P.net(d["center"], d["length"], rad(d["yaw_deg"]), d["base_z"], d["height"], d["pitch"], d["strand"],
                     color=d["color"], name=name)
    if kind == "pipe":
        return P.pipe(d["start"], rad(d["heading_deg"]), d["z"], d["sections"], d["inner_width"],
                      d["inner_height"], d["wall"], color=d["color"], name=name)
    if kind == "stairs":
        return P.stairs(d["start"], rad(d["yaw_deg"]), d["z_from"], d["z_to"], d["steps"], d["tread"], d["width"],
                        color=d["color"], name=name)
    if kind == "tree":
        return P.tree((*d["base"], d["base_z"]), d["trunk_radius"], d["crown_bottom"], d["crown_top"],
                      d["crown_radius"], d["layers"], trunk_color=d["trunk_color"], crown_color=d["crown_color"],
                      name=name)
    if kind in ("floor", "ceiling"):
        # Default extent: the bounds plus room under/over 0.2 m boundary walls.
        a = d["lo"] if d["lo"] is not None else (lo[0] - 0.2, lo[1] - 0.2)
        b = d["hi"] if d["hi"] is not None else (hi[0] + 0.2, hi[1] + 0.2)
        if kind == "floor":
            z = d["z"] if d["z"] is not None else lo[2]
            return P.floor_slab(a, b, z, d["thickness"], color=d["color"], name=name)
        z = d["z"] if d["z"] is not None else hi[2]
        return P.ceiling(a, b, z, d["thickness"], color=d["color"], name=name)
    if kind == "boundary_walls":
        return P.boundary_walls(lo, hi, d["thickness"], color=d["color"], name=name)
    if kind == "slab":
        return P.slab(d["lo"], d["hi"], d["z_bottom"], d["z_top"], [(o["lo"], o["hi"]) for o in d["openings"]],
                      color=d["color"], name=name)
    if kind == "sign":
        return P.sign(d["center"], d["width"], d["height"], d["thickness"], rad(d["yaw_deg"]), color=d["color"],
                      name=name)
    raise AssertionError(kind)


# --------------------------------------------------------------------------- files and includes

def list_courses() -> list[str]:
    """Names of the shipped courses (``load_course(name)`` loads each)."""
    return sorted(p.stem for p in COURSES_DIR.glob("*.yaml"))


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
