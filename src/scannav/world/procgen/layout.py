"""Placing modules: the turtle that chains them, the junction walls, floors, areas, start, goal, bounds.

Headings are multiples of 90 deg, so each module's footprint (and area) is an axis-aligned box in
the world; footprints never overlap, so areas are consecutive route sections.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .config import TOPOLOGY_CHAIN_PROB, TOPOLOGY_MODULES, TOPOLOGY_PROB_CAP, WALL_T_M, obstacle_vocabulary
from .modules import OBSTACLE_BUILDERS, Module, _Builder, _corner, _goal_module, _lerp, _rounded, _stairs

# --------------------------------------------------------------------------- placing modules

_HEADINGS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


class _Pose:
    """Turtle pose: origin (x, y), heading index (0..3 for 0/90/180/270 deg) and floor level z."""

    def __init__(self, x: float, y: float, h: int, z: float):
        self.x, self.y, self.h, self.z = x, y, h % 4, z

    def to_world(self, u: float, v: float) -> tuple[float, float]:
        c, s = _HEADINGS[self.h]
        return self.x + c * u - s * v, self.y + s * u + c * v

    def rect(self, u0: float, v0: float, u1: float, v1: float) -> tuple[list[float], list[float]]:
        a, b_ = self.to_world(u0, v0), self.to_world(u1, v1)
        return [min(a[0], b_[0]), min(a[1], b_[1])], [max(a[0], b_[0]), max(a[1], b_[1])]


def _transform_element(el: dict[str, Any], pose: _Pose) -> dict[str, Any]:
    """Local element dict → world element dict (rotation by a multiple of 90 deg, shift, level)."""
    out = dict(el)
    yaw = 90.0 * pose.h
    z = pose.z
    kind = el["type"]
    if kind in ("box", "cylinder"):
        x, y = pose.to_world(el["center"][0], el["center"][1])
        out["center"] = [_rounded(x), _rounded(y), _rounded(el["center"][2] + z)]
        if kind == "box":
            out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
    elif kind in ("wall", "window_wall", "net"):
        x, y = pose.to_world(*el["center"])
        out["center"] = [_rounded(x), _rounded(y)]
        out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
        out["base_z"] = _rounded(el.get("base_z", 0.0) + z)
        if kind == "window_wall":
            out["windows"] = [{**w, "z_bottom": _rounded(w["z_bottom"] + z), "z_top": _rounded(w["z_top"] + z)}
                              for w in el["windows"]]
    elif kind == "pipe":
        x, y = pose.to_world(*el["start"])
        out["start"] = [_rounded(x), _rounded(y)]
        out["heading_deg"] = _rounded((el.get("heading_deg", 0.0) + yaw) % 360.0)
        out["z"] = _rounded(el["z"] + z)
    elif kind == "stairs":
        x, y = pose.to_world(*el["start"])
        out["start"] = [_rounded(x), _rounded(y)]
        out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
        out["z_from"], out["z_to"] = _rounded(el["z_from"] + z), _rounded(el["z_to"] + z)
    elif kind == "tree":
        x, y = pose.to_world(*el["base"])
        out["base"] = [_rounded(x), _rounded(y)]
        out["base_z"] = _rounded(el.get("base_z", 0.0) + z)
    elif kind in ("floor", "ceiling"):
        out["lo"], out["hi"] = (list(map(_rounded, r)) for r in pose.rect(*el["lo"], *el["hi"]))
        out["z"] = _rounded(el["z"] + z)
    elif kind == "slab":
        out["lo"], out["hi"] = (list(map(_rounded, r)) for r in pose.rect(*el["lo"], *el["hi"]))
        out["z_bottom"], out["z_top"] = _rounded(el["z_bottom"] + z), _rounded(el["z_top"] + z)
        out["openings"] = [dict(zip(("lo", "hi"), (list(map(_rounded, r)) for r in pose.rect(*o["lo"], *o["hi"]))))
                           for o in el["openings"]]
    elif kind == "sign":
        x, y = pose.to_world(el["center"][0], el["center"][1])
        out["center"] = [_rounded(x), _rounded(y), _rounded(el["center"][2] + z)]
        out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
    else:  # pragma: no cover - every generated type is handled above
        raise AssertionError(kind)
    return out


def _top(b: _Builder, m: Module) -> float:
    """Top of the module's walls above its entry level, metres."""
    return max(0.0, m.dz_m) + b.room


def _face_wall(b: _Builder, m: Module, exit_face: bool, half_m: float, clear_m: float | None) -> dict[str, Any] | None:
    """The wall over one face of ``m`` (local frame) with a centred opening ``2 half_m`` wide, ``clear_m`` high.

    ``half_m = 0`` closes the face (start and goal walls). None when the opening covers the whole face.
    """
    level = m.dz_m if exit_face else 0.0
    top, base = _top(b, m), m.z_low_m
    open_top = min(top, level + (b.room if clear_m is None else clear_m))
    if half_m >= m.half_width_m - 1e-6 and level <= base + 1e-6 and open_top >= top - 1e-6:
        return None
    wins = []
    if half_m > 0:
        wins = [{"offset": 0.0, "width": _rounded(2 * min(half_m, m.half_width_m)), "z_bottom": _rounded(level),
                 "z_top": _rounded(open_top)}]
    if exit_face and m.turn:
        center, yaw = [_rounded(m.half_width_m), _rounded(m.turn * (m.half_width_m - 0.5 * WALL_T_M))], 0.0
    else:
        u = m.length_m - 0.5 * WALL_T_M if exit_face else 0.5 * WALL_T_M
        center, yaw = [_rounded(u), 0.0], 90.0
    return {"type": "window_wall", "name": b.name("face_wall"), "center": center,
            "length": _rounded(2 * m.half_width_m + 2 * WALL_T_M), "yaw_deg": yaw, "height": _rounded(top - base),
            "base_z": _rounded(base), "windows": wins, "color": b.wall_color}


def _junction(b: _Builder, a: Module | None, c: Module | None) -> tuple[float, float | None]:
    """(half width, free height) of the opening from module ``a`` into the next module ``c``; a missing
    neighbour (the course's start or end) closes the face: (0, None)."""
    if a is None or c is None:
        return 0.0, None
    half = min(a.exit_half_m or a.half_width_m, c.entry_half_m or c.half_width_m)
    return half, min(h for h in (a.exit_clear_m, c.entry_clear_m, b.room) if h is not None)


def _frame_elements(b: _Builder, m: Module) -> list[dict[str, Any]]:
    """Floor and side walls of one module (local frame)."""
    top, base, hw, length = _top(b, m), m.z_low_m, m.half_width_m, m.length_m
    out = [{"type": "floor", "name": b.name("floor"), "lo": [-0.2, _rounded(-hw - 0.2)],
            "hi": [_rounded(length + 0.2), _rounded(hw + 0.2)], "z": _rounded(base), "color": b.floor_color}]
    if m.side_walls:
        for side in (1.0, -1.0):
            out.append({"type": "wall", "name": b.name("side_wall"),
                        "center": [_rounded(0.5 * length), _rounded(side * (hw + 0.5 * WALL_T_M))],
                        "length": _rounded(length + 2 * WALL_T_M), "height": _rounded(top - base),
                        "base_z": _rounded(base), "color": b.wall_color})
    return out


def _exit_pose(m: Module, pose: _Pose) -> _Pose:
    if m.turn:
        x, y = pose.to_world(m.half_width_m, m.turn * m.half_width_m)
        return _Pose(x, y, pose.h + m.turn, pose.z + m.dz_m)
    x, y = pose.to_world(m.length_m, 0.0)
    return _Pose(x, y, pose.h, pose.z + m.dz_m)


def _footprint(m: Module, pose: _Pose) -> tuple[list[float], list[float]]:
    """World xy rectangle of the module with its walls."""
    t = WALL_T_M + 0.05
    return pose.rect(-t, -m.half_width_m - t, m.length_m + t, m.half_width_m + t)


def _overlaps(a: tuple[list[float], list[float]], b: tuple[list[float], list[float]]) -> bool:
    return all(a[0][k] < b[1][k] - 1e-6 and b[0][k] < a[1][k] - 1e-6 for k in (0, 1))


def _try_place(mods: list[Module], pose: _Pose, placed: list[tuple[list[float], list[float]]]
               ) -> list[tuple[Module, _Pose]] | None:
    """Poses for ``mods`` chained from ``pose``, or None if one would overlap an earlier module."""
    out: list[tuple[Module, _Pose]] = []
    rects = list(placed)
    for m in mods:
        fp = _footprint(m, pose)
        # The module touches its predecessor across the junction; it may overlap no other.
        if any(_overlaps(fp, r) for r in rects[:-1]):
            return None
        out.append((m, pose))
        rects.append(fp)
        pose = _exit_pose(m, pose)
    return out


def _transform_point(p: Any, pose: _Pose) -> Any:
    if isinstance(p, dict):
        return {"follow": p["follow"]}
    x, y = pose.to_world(p[0], p[1])
    return [_rounded(x), _rounded(y), _rounded(p[2] + pose.z)]


def _transform_mover(mv: dict[str, Any], pose: _Pose) -> dict[str, Any]:
    c, s = _HEADINGS[pose.h]
    ax, ay, az = mv["axis"]
    return {**mv, "axis": [_rounded(c * ax - s * ay), _rounded(s * ax + c * ay), _rounded(az)]}


def _plan(b: _Builder) -> list[tuple[str, str]]:
    """The module sequence: obstacle modules with turns and staircases between them."""
    cfg, rng = b.cfg, b.rng
    vocab = obstacle_vocabulary(cfg)
    topo = [m for m in cfg.modules if m in TOPOLOGY_MODULES]
    if b.hall_half_m is not None:  # one hall (ProcgenConfig.hall_prob): straight on, one width, no building interiors
        vocab, topo = [m for m in vocab if m != "corridor"] or vocab, []
    n = int(round(_lerp(cfg.min_obstacle_modules, cfg.max_obstacle_modules, b.d))) + int(rng.integers(0, 2))
    p_topo = min(TOPOLOGY_PROB_CAP, cfg.topology_prob * (0.5 + b.d))
    plan: list[tuple[str, str]] = []
    for k in range(max(1, n)):
        if topo and (k > 0 or not vocab) and rng.random() < p_topo:
            plan.append(("topo", topo[int(rng.integers(len(topo)))]))
            # Topology can chain (a staircase, then a U-turn at its landing): the way on is not always ahead.
            while rng.random() < TOPOLOGY_CHAIN_PROB:
                plan.append(("topo", topo[int(rng.integers(len(topo)))]))
        if vocab:
            plan.append(("obstacle", vocab[int(rng.integers(len(vocab)))]))
    return plan


def _modules_for(b: _Builder, what: str, kind: str, prev: Module | None, level: int) -> list[Module]:
    if what == "obstacle":
        return [OBSTACLE_BUILDERS[kind](b)]
    if kind in ("l_turn", "u_turn"):
        same = prev is not None and prev.exit_half_m in (None, prev.half_width_m) and not prev.turn
        hw = prev.half_width_m if same and prev.half_width_m <= 3.0 else b.u(1.6, 2.8)
        turn = 1 if b.rng.random() < 0.5 else -1
        mods = [_corner(b, hw, turn)]
        if kind == "u_turn":
            link = Module("link", b.u(0.8, 2.0), hw)
            link.route += [(0.0, 0.0, b.cruise), (link.length_m, 0.0, b.cruise)]
            mods += [link, _corner(b, hw, turn)]
        return mods
    can_up, can_down = level + 1 < b.cfg.max_storeys, level > 0
    if not (can_up or can_down):
        return []
    return [_stairs(b, can_up and (not can_down or b.rng.random() < 0.5))]


def _build_chain(b: _Builder) -> dict[str, Any]:
    pose = _Pose(0.0, 0.0, int(b.rng.integers(4)), 0.0)
    chain: list[tuple[Module, _Pose]] = []
    rects: list[tuple[list[float], list[float]]] = []
    level = 0
    for what, kind in _plan(b) + [("goal", "goal")]:
        prev = chain[-1][0] if chain else None
        mods = [_goal_module(b)] if what == "goal" else _modules_for(b, what, kind, prev, level)
        placed = _try_place(mods, pose, rects) if mods else None
        if placed is None and what == "goal":
            mods = [Module("goal", 2.6, 1.4)]  # boxed in by earlier modules: a short goal cell
            mods[0].route += [(0.0, 0.0, b.cruise), (1.3, 0.0, b.cruise)]
            mods[0].elements.append({"type": "sign", "name": "goal_sign", "center": [2.35, 0.0, _rounded(b.cruise)],
                                     "width": 1.0, "height": 0.8, "thickness": 0.1})
            placed = _try_place(mods, pose, rects)
            if placed is None:
                raise _Retry("no room for the goal")
        if placed is None:
            continue  # this module does not fit here: skip it
        for m, mpose in placed:
            chain.append((m, mpose))
            rects.append(_footprint(m, mpose))
            level += int(np.sign(m.dz_m))
            pose = _exit_pose(m, mpose)
    return _assemble(b, chain)


def _assemble(b: _Builder, chain: list[tuple[Module, _Pose]]) -> dict[str, Any]:
    """Junction walls, floors, route, areas, start, goal and bounds of the placed chain."""
    elements: list[dict[str, Any]] = []
    movers: list[dict[str, Any]] = []
    route: list[Any] = []
    areas: list[dict[str, Any]] = []
    n = len(chain)
    for k, (m, pose) in enumerate(chain):
        local = _frame_elements(b, m) + m.elements
        prev_m = chain[k - 1][0] if k > 0 else None
        next_m = chain[k + 1][0] if k + 1 < n else None
        local.append(_face_wall(b, m, False, *_junction(b, prev_m, m)))
        local.append(_face_wall(b, m, True, *_junction(b, m, next_m)))
        elements += [_transform_element(e, pose) for e in local if e is not None]
        movers += [_transform_mover(mv, pose) for mv in m.movers]
        pts = list(m.route)
        if k == 0:  # the course starts 1 m into the first module, at the start region's centre
            pts[0] = (1.0, 0.0, pts[0][2])
            if len(pts) > 1 and not isinstance(pts[1], dict) and pts[1][0] <= 1.0 + 1e-9:
                pts.pop(1)
        for p in pts:
            q = _transform_point(p, pose)
            if route and not isinstance(q, dict) and not isinstance(route[-1], dict) and \
                    np.allclose(q, route[-1], atol=1e-3):
                continue
            route.append(q)
        lo, hi = pose.rect(0.0, -m.half_width_m, m.length_m, m.half_width_m)
        areas.append({"name": f"area{k + 1}_{m.kind}", "lo": [*map(_rounded, lo), _rounded(pose.z + m.z_low_m)],
                      "hi": [*map(_rounded, hi), _rounded(pose.z + _top(b, m))]})
    first, fpose = chain[0]
    last, lpose = chain[-1]
    c = first.route[0][2]
    s_lo, s_hi = fpose.rect(0.7, -0.3, 1.3, 0.3)
    g_lo, g_hi = lpose.rect(last.length_m - 1.8, -0.7, last.length_m - 0.8, 0.7)
    xy_lo = np.min([a["lo"][:2] for a in areas], axis=0) - 0.5
    xy_hi = np.max([a["hi"][:2] for a in areas], axis=0) + 0.5
    z_lo = min(a["lo"][2] for a in areas)
    z_hi = max(a["hi"][2] for a in areas)
    return {
        "bounds": {"lo": [_rounded(xy_lo[0]), _rounded(xy_lo[1]), _rounded(z_lo)],
                   "hi": [_rounded(xy_hi[0]), _rounded(xy_hi[1]), _rounded(z_hi)]},
        "elements": elements,
        "movers": [{**mv, "axis": list(mv["axis"])} for mv in movers],
        "areas": areas,
        "start": {"lo": [*map(_rounded, s_lo), _rounded(c - 0.3)], "hi": [*map(_rounded, s_hi), _rounded(c + 0.3)],
                  "yaw_deg": float(90 * fpose.h)},
        "goal": {"lo": [*map(_rounded, g_lo), _rounded(lpose.z + b.cruise - 0.6)],
                 "hi": [*map(_rounded, g_hi), _rounded(lpose.z + b.cruise + 0.6)]},
        "route": route,
    }


class _Retry(Exception):
    """This draw could not be completed; the generator redraws with the next sub-seed."""
