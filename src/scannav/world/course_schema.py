"""The course format's element schema: typed parsers, the per-kind key specs and primitive building.

Split from :mod:`scannav.world.course_yaml` (issue 16) along its seam: this
module knows one element (its keys, defaults, units and checks) and turns it
into primitives; ``course_yaml`` reads files, resolves includes and assembles
and validates a whole course. The generator (:mod:`scannav.world.procgen`)
uses the same parsers, so YAML courses and generated ones obey one schema.
Every problem raises :class:`CourseError` ``"<file>: <key path>: <problem>"``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, NoReturn

from . import primitives as P
from .course import Region
from .geometry import PrimitiveRow

_TOL_M = 1e-6
"""Tolerance of the containment checks, metres."""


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
