"""The modules a generated course is chained from, each built in its own local frame.

A module is a rectangular cell: ``u`` along its heading, ``v`` to its left, ``z`` up from its floor
level. Each builder writes the route through its cell first, then places obstacles around it by
rejection sampling on the exact signed distance (see :meth:`~scannav.world.procgen.builder._Builder.place`), so the route keeps
its clearance by construction. Paper §4.1 gives the obstacle vocabulary.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from .. import primitives as P
from .builder import _PALETTE, Module, _Builder, _color, _lerp, _rounded  # noqa: F401 (layout imports some here)
from .config import CORRIDOR_DOOR_MAX_M, DOOR_TOP_M, GAP_MIN_M, STOREY_M, WALL_T_M


# --------------------------------------------------------------------------- obstacle modules

def _trees(b: _Builder) -> Module:
    m = b.hall("trees", 7.0, 12.0)
    b.zigzag(m, 2.5, z_jitter=0.4)
    n = int(m.length_m * 2 * m.half_width_m * _lerp(0.05, 0.13, b.d)) + 2
    crown_color = _color(b.rng, P.COLOR_CROWN)
    def tree() -> dict[str, Any]:
        cr = b.u(0.45, 1.0)
        bottom = b.u(0.6, 2.2)
        return {"type": "tree", "name": b.name("tree"), "base": [_rounded(b.u(0.5, m.length_m - 0.5)),
                _rounded(b.u(-m.half_width_m + 0.3, m.half_width_m - 0.3))], "trunk_radius": _rounded(b.u(0.1, 0.2)),
                "crown_radius": _rounded(cr), "crown_bottom": _rounded(bottom),
                "crown_top": _rounded(bottom + b.u(0.8, 2.2)), "layers": int(b.rng.integers(1, 4)),
                "crown_color": crown_color}
    for _ in range(n):
        b.place(m, tree)
    return m


def _window_wall(b: _Builder, m: Module, u_m: float, n_windows: int) -> tuple[float, float]:
    """A wall across the module at ``u_m`` with ``n_windows`` openings; returns the (v, z) the route takes."""
    hw = m.half_width_m
    wins, used = [], []
    for k in range(n_windows):
        for _ in range(20):
            w = b.u(_lerp(1.6, GAP_MIN_M, b.d), _lerp(2.0, 1.5, b.d))
            h = b.u(_lerp(1.6, GAP_MIN_M, b.d), _lerp(2.0, 1.5, b.d))
            off = b.u(-hw + 0.5 * w + 0.1, hw - 0.5 * w - 0.1)
            zb = b.u(0.35, max(0.4, min(b.room - h - 0.6, 2.4)))
            if all(abs(off - o) > 0.5 * (w + ow) + 0.4 for o, ow in used):
                used.append((off, w))
                wins.append({"offset": _rounded(off), "width": _rounded(w), "z_bottom": _rounded(zb),
                             "z_top": _rounded(zb + h)})
                break
    m.elements.append({"type": "window_wall", "name": b.name("window_wall"), "center": [_rounded(u_m), 0.0],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "yaw_deg": 90.0, "height": _rounded(b.room),
                       "windows": wins, "color": _color(b.rng, P.COLOR_WALL)})
    w = wins[int(b.rng.integers(len(wins)))]
    if b.cfg.door_prob > 0 and b.rng.random() < b.cfg.door_prob:  # drawn only when asked for: old seeds unchanged
        # The route's opening becomes a doorway (ProcgenConfig.door_prob): down to the floor, DOOR_TOP_M high.
        w["z_bottom"], w["z_top"] = 0.0, _rounded(min(b.u(*DOOR_TOP_M), b.room - 0.3))
        return w["offset"], _rounded(min(max(b.cruise, 0.6), w["z_top"] - 0.6))
    return w["offset"], 0.5 * (w["z_bottom"] + w["z_top"])


def _windows(b: _Builder) -> Module:
    m = b.hall("windows", 7.0, 11.0)
    n_walls = 1 if m.length_m < 8.5 else 2
    b.begin(m)
    for k in range(n_walls):
        u = m.length_m * (k + 1) / (n_walls + 1)
        v, z = _window_wall(b, m, u, int(b.rng.integers(1, 3)))
        m.route += [(u - 1.1, v, z), (u + 1.1, v, z)]
    b.end(m)
    return m


def _pipe(b: _Builder) -> Module:
    m = b.hall("pipe", 9.0, 13.0)
    hw = m.half_width_m
    inner = _rounded(b.u(_lerp(1.7, GAP_MIN_M + 0.05, b.d), _lerp(1.9, 1.5, b.d)))
    wall = 0.1
    zc = _rounded(max(b.cruise, 0.5 * inner + wall + 0.1))
    a = 3.0
    curved = b.rng.random() < 0.6
    if curved:
        r = _rounded(b.u(2.5, 4.0))
        ang = _rounded(b.u(20.0, 40.0) * (1 if b.rng.random() < 0.5 else -1))
        straight = _rounded(b.u(0.5, 1.5))
        sections = [{"arc_deg": ang, "radius": r}, {"straight": straight}, {"arc_deg": -ang, "radius": r}]
        shift = 2 * r * (1 - math.cos(math.radians(abs(ang)))) + straight * math.sin(math.radians(abs(ang)))
        run = 2 * r * math.sin(math.radians(abs(ang))) + straight * math.cos(math.radians(abs(ang)))
        v0 = -math.copysign(1.0, ang) * min(0.5 * shift, hw - 0.5 * inner - wall - 0.2)
    else:
        run = _rounded(b.u(3.0, 6.0))
        sections = [{"straight": run}]
        v0 = b.u(-hw + inner, hw - inner) if hw > inner + 0.2 else 0.0
    v0 = _rounded(v0)
    m.length_m = max(m.length_m, a + run + 3.5)
    name = b.name("pipe")
    outer = inner + 2 * wall
    m.elements.append({"type": "window_wall", "name": b.name("pipe_wall"), "center": [a, 0.0],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "yaw_deg": 90.0, "height": _rounded(b.room),
                       "windows": [{"offset": v0, "width": _rounded(outer), "z_bottom": _rounded(zc - 0.5 * outer),
                                    "z_top": _rounded(zc + 0.5 * outer)}],
                       "color": _color(b.rng, P.COLOR_WALL)})
    m.elements.append({"type": "pipe", "name": name, "start": [a - 0.1, v0], "heading_deg": 0.0, "z": zc,
                       "sections": sections, "inner_width": inner, "inner_height": inner, "wall": wall,
                       "color": _color(b.rng, P.COLOR_PIPE)})
    line = P.pipe_centerline((a - 0.1, v0), 0.0, [
        P.PipeSection(length_m=s["straight"]) if "straight" in s else
        P.PipeSection(angle_rad=math.radians(s["arc_deg"]), radius_m=s["radius"]) for s in sections])
    b.begin(m)
    m.route.append((a - 1.4, v0, zc))
    m.route.append({"follow": name, "_local": [(float(x), float(y), zc) for x, y in line]})
    ex, ey = line[-1]
    m.route.append((ex + 1.2, ey, zc))
    b.end(m)
    return m


def _nets(b: _Builder) -> Module:
    m = b.hall("nets", 8.0, 13.0)
    hw = m.half_width_m
    n = 1 + int(b.rng.integers(0, 2 + int(b.d > 0.5)))
    m.length_m = max(m.length_m, (n + 1) * 2.8)
    b.begin(m)
    color = _color(b.rng, P.COLOR_NET, 20)
    for k in range(n):
        u = _rounded(m.length_m * (k + 1) / (n + 1))
        kind = ("above", "below", "side")[int(b.rng.integers(3))]
        gap = b.u(_lerp(1.6, GAP_MIN_M, b.d), _lerp(2.0, 1.5, b.d))
        net = {"type": "net", "name": b.name("net"), "yaw_deg": 90.0, "color": color}
        if kind == "above" and b.room > gap + 1.2:
            top = _rounded(b.u(0.9, max(1.0, min(2.2, b.room - gap))))
            net.update(center=[u, 0.0], length=_rounded(2 * hw), base_z=0.0, height=top)
            v, z = 0.0, top + 0.5 * gap
        elif kind == "below":
            base = _rounded(max(gap, 1.3))
            net.update(center=[u, 0.0], length=_rounded(2 * hw), base_z=base, height=_rounded(b.room - base))
            v, z = b.u(-hw + 1.0, hw - 1.0), 0.5 * base
        else:
            side = 1.0 if b.rng.random() < 0.5 else -1.0
            length = 2 * hw - gap
            net.update(center=[u, _rounded(-side * 0.5 * gap)], length=_rounded(length), base_z=0.0,
                       height=_rounded(b.room))
            v, z = side * (hw - 0.5 * gap), b.cruise
        z = max(z, b.clear + 0.1)
        m.elements.append(net)
        m.route += [(u - 1.0, v, z), (u + 1.0, v, z)]
    b.end(m)
    return m


def _pillars(b: _Builder) -> Module:
    m = b.hall("pillars", 7.0, 12.0)
    b.zigzag(m, 2.0)
    n = int(m.length_m * 2 * m.half_width_m * _lerp(0.05, 0.14, b.d)) + 2
    color = _color(b.rng, P.COLOR_CYLINDER)
    def pillar() -> dict[str, Any]:
        r = b.u(0.15, 0.5)
        return {"type": "cylinder", "name": b.name("pillar"), "center": [
            _rounded(b.u(0.5, m.length_m - 0.5)), _rounded(b.u(-m.half_width_m + r, m.half_width_m - r)),
            _rounded(0.5 * b.room)], "radius": _rounded(r), "height": _rounded(b.room), "color": color}
    for _ in range(n):
        b.place(m, pillar)
    return m


def _half_walls(b: _Builder) -> Module:
    m = b.hall("half_walls", 8.0, 12.0)
    hw = m.half_width_m
    n = 2 + int(b.rng.integers(0, 2 + int(b.d > 0.5)))
    m.length_m = max(m.length_m, (n + 1) * 2.4)
    side = 1.0 if b.rng.random() < 0.5 else -1.0
    b.begin(m)
    color = _color(b.rng, P.COLOR_WALL)
    for k in range(n):
        u = _rounded(m.length_m * (k + 1) / (n + 1))
        if b.rng.random() < 0.25:  # a low wall across: fly over it
            h = _rounded(b.u(0.6, min(1.4, b.room - 1.6)))
            m.elements.append({"type": "wall", "name": b.name("low_wall"), "center": [u, 0.0],
                               "length": _rounded(2 * hw), "yaw_deg": 90.0, "height": h, "color": color})
            z = max(b.cruise, h + 0.75)
            m.route += [(u - 0.9, 0.0, z), (u + 0.9, 0.0, z)]
            continue
        gap = b.u(_lerp(2.0, 1.3, b.d), _lerp(2.6, 1.8, b.d))
        length = 2 * hw - gap
        m.elements.append({"type": "wall", "name": b.name("half_wall"), "center": [u, _rounded(-side * 0.5 * gap)],
                           "length": _rounded(length), "yaw_deg": 90.0, "height": _rounded(b.room), "color": color})
        v = side * (hw - 0.5 * gap)
        m.route += [(u - 0.6, v, b.cruise), (u + 0.6, v, b.cruise)]
        side = -side
    b.end(m)
    return m


def _crates(b: _Builder) -> Module:
    m = b.hall("crates", 7.0, 11.0)
    b.zigzag(m, 2.5, z_jitter=0.3)
    n = int(m.length_m * 2 * m.half_width_m * _lerp(0.04, 0.10, b.d)) + 2
    def crate() -> dict[str, Any]:
        s = b.u(0.5, 1.2)
        h = s * int(b.rng.integers(1, 4))
        return {"type": "box", "name": b.name("crate"), "center": [
            _rounded(b.u(0.6, m.length_m - 0.6)), _rounded(b.u(-m.half_width_m + s, m.half_width_m - s)),
            _rounded(0.5 * h)], "size": [_rounded(s), _rounded(b.u(0.5, 1.2)), _rounded(h)],
            "yaw_deg": _rounded(b.u(0, 90)), "color": list(_PALETTE[int(b.rng.integers(len(_PALETTE)))])}
    for _ in range(n):
        b.place(m, crate)
    return m


def _movers(b: _Builder) -> Module:
    """Moving walls sliding across the hall and nets rising and falling (paper §4.1, the dynamic course).

    As in the paper's dynamic course, a moving wall covers half the hall and slides over the other
    half, and a net rises high enough to leave a gap below it: the drone waits for its moment.
    """
    m = Module("movers", b.u(8.0, 12.0), b.width(3.0, 4.5))
    hw = m.half_width_m
    n = 1 + int(b.d > 0.6)
    b.begin(m)
    for k in range(n):
        u = _rounded(m.length_m * (k + 1) / (n + 1))
        name = b.name("moving")
        net_h = 1.0
        net_top = b.room - 0.15 - net_h
        if b.rng.random() < 0.5 or net_top < 2.4:  # a wall over half the hall, sliding across it
            length, travel = hw, 0.5 * hw
            side = 1.0 if b.rng.random() < 0.5 else -1.0
            m.elements.append({"type": "wall", "name": name, "center": [u, 0.0], "length": _rounded(length),
                               "yaw_deg": 90.0, "height": _rounded(b.room - 0.05), "color": _color(b.rng, (120, 140, 175))})
            m.movers.append({"name": name, "elements": [name], "axis": (0.0, 1.0, 0.0),
                             "limits": [_rounded(-travel), _rounded(travel)], "step": 0.5,
                             "s0": _rounded(-side * travel)})
            v = side * 0.5 * hw
            m.route += [(u - 1.0, v, b.cruise), (u + 1.0, v, b.cruise)]
        else:  # a net across the whole hall, rising and falling; at s0 it is up, the route passes under it
            m.elements.append({"type": "net", "name": name, "center": [u, 0.0], "length": _rounded(2 * hw),
                               "yaw_deg": 90.0, "base_z": 0.0, "height": net_h, "color": _color(b.rng, (70, 30, 30), 20)})
            m.movers.append({"name": name, "elements": [name], "axis": (0.0, 0.0, 1.0),
                             "limits": [0.0, _rounded(net_top)], "step": 0.2, "s0": _rounded(net_top)})
            z = 1.4
            m.route += [(u - 1.0, 0.0, z), (u + 1.0, 0.0, z)]
    b.end(m)
    return m


def _corridor(b: _Builder) -> Module:
    """A corridor with a ceiling and doors into dead-end side rooms."""
    cw = b.u(1.1, 1.5)
    depth = b.u(2.5, 4.0)
    length = b.u(9.0, 15.0)
    hw = cw + WALL_T_M + depth
    ceil = _rounded(min(b.u(2.6, 3.2), b.room))
    m = Module("corridor", length, hw, entry_half_m=cw, exit_half_m=cw, entry_clear_m=ceil, exit_clear_m=ceil)
    z = min(b.cruise, ceil - b.clear - 0.45)
    m.route += [(0.0, 0.0, z), (length, 0.0, z)]
    n_rooms = max(1, int(length // b.u(3.0, 4.5)))
    room_len = length / n_rooms
    for side in (1.0, -1.0):
        wins = []
        for k in range(n_rooms):
            if b.rng.random() < 0.8:
                off = (k + 0.5) * room_len - 0.5 * length + b.u(-0.3, 0.3) * room_len
                wins.append({"offset": _rounded(off), "width": _rounded(b.u(1.0, 1.3)), "z_bottom": 0.0,
                             "z_top": _rounded(min(2.2, ceil - 0.1))})
        m.elements.append({"type": "window_wall", "name": b.name("corridor_wall"),
                           "center": [_rounded(0.5 * length), _rounded(side * (cw + 0.5 * WALL_T_M))],
                           "length": _rounded(length), "height": _rounded(b.room), "windows": wins,
                           "color": b.wall_color})
        for k in range(1, n_rooms):
            m.elements.append({"type": "wall", "name": b.name("room_wall"),
                               "center": [_rounded(k * room_len), _rounded(side * (cw + WALL_T_M + 0.5 * depth))],
                               "length": _rounded(depth), "yaw_deg": 90.0, "height": _rounded(b.room),
                               "color": b.wall_color})
        for k in range(n_rooms):  # furniture in the rooms
            if b.rng.random() < 0.6:
                s = b.u(0.6, 1.4)
                m.elements.append({"type": "box", "name": b.name("furniture"), "center": [
                    _rounded((k + 0.5) * room_len), _rounded(side * (hw - 0.5 * s - 0.1)), _rounded(0.4)],
                    "size": [_rounded(s), _rounded(s * 0.6), 0.8], "color": [140, 100, 60]})
    m.elements.append({"type": "ceiling", "name": b.name("ceiling"), "lo": [0.0, _rounded(-hw)],
                       "hi": [_rounded(length), _rounded(hw)], "z": ceil})
    if b.cfg.door_prob > 0 and b.rng.random() < b.cfg.door_prob:  # drawn only when asked for: old seeds unchanged
        side_doors = [(0.5 * length + w["offset"], 0.5 * w["width"]) for e in m.elements
                      if e["type"] == "window_wall" for w in e["windows"]]
        _corridor_door(b, m, cw, ceil, z, side_doors)
    return m


def _corridor_door(b: _Builder, m: Module, cw: float, ceil: float, z: float,
                   side_doors: list[tuple[float, float]]) -> None:
    """A wall across the corridor with a door the route passes through (``ProcgenConfig.door_prob``): the
    doorway between two parts of a building, where the side doors lead into dead-end rooms."""
    w = b.u(max(GAP_MIN_M, _lerp(1.6, GAP_MIN_M, b.d)), min(2 * cw - 0.2, CORRIDOR_DOOR_MAX_M))
    slack = max(0.0, min(0.5 * w - 0.6, cw - 0.5 * w - 0.05))  # the route (v = 0) stays 0.6 m from the jambs
    off = b.u(-slack, slack)
    top = min(max(b.u(*DOOR_TOP_M), z + 0.6), ceil - 0.05)
    for _ in range(10):  # clear of the side doors, so none opens half onto the cross wall
        u = b.u(1.5, m.length_m - 1.5)
        if all(abs(u - c) > h + 0.3 for c, h in side_doors):
            break
    else:
        return
    m.elements.append({"type": "window_wall", "name": b.name("door_wall"), "center": [_rounded(u), 0.0],
                       "length": _rounded(2 * cw + WALL_T_M), "yaw_deg": 90.0, "height": _rounded(b.room),
                       "windows": [{"offset": _rounded(off), "width": _rounded(w), "z_bottom": 0.0,
                                    "z_top": _rounded(top)}], "color": b.wall_color})


# --------------------------------------------------------------------------- topology modules

def _corner(b: _Builder, hw: float, turn: int) -> Module:
    """A square cell; the exit is its left (turn=+1) or right (-1) side."""
    m = Module("turn", 2 * hw, hw, side_walls=False, turn=turn, exit_half_m=hw)
    m.route += [(0.0, 0.0, b.cruise), (hw, 0.0, b.cruise), (hw, turn * hw, b.cruise)]
    # The outer wall (opposite the exit) and the far end wall; the exit side is open.
    m.elements.append({"type": "wall", "name": b.name("turn_wall"), "center": [_rounded(hw), _rounded(-turn * (hw + 0.1))],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "height": _rounded(b.room), "color": b.wall_color})
    m.elements.append({"type": "wall", "name": b.name("turn_wall"), "center": [_rounded(2 * hw + 0.1), 0.0],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "yaw_deg": 90.0, "height": _rounded(b.room),
                       "color": b.wall_color})
    return m


def _stairs(b: _Builder, up: bool) -> Module:
    """A stair hall between two storeys: lower floor, solid steps, and a slab with a stairwell over them."""
    hw = b.u(1.3, 2.0)
    steps = int(b.rng.integers(12, 19))
    run = STOREY_M / b.u(0.45, 0.75)  # slope: the drone climbs at most 0.3 m per 0.6 m step
    tread = run / steps
    a, landing = b.u(2.0, 3.0), b.u(2.5, 3.5)
    length = a + run + landing
    dz = STOREY_M if up else -STOREY_M
    # The lower storey's opening is under the slab (3.5 m of room); the upper one is open to the top.
    m = Module("stairs_up" if up else "stairs_down", length, hw, dz_m=dz, z_low_m=0.0 if up else -STOREY_M,
               entry_clear_m=STOREY_M - 0.2 if up else None, exit_clear_m=None if up else STOREY_M - 0.2)
    lo = 0.0 if up else -STOREY_M  # the lower storey's floor, relative to the entry level
    # Ascent along +u (up) from u = a, or along -u (down) from u = length - a.
    start_u, yaw = (a, 0.0) if up else (length - a, 180.0)
    m.elements.append({"type": "stairs", "name": b.name("stairs"), "start": [_rounded(start_u), 0.0],
                       "yaw_deg": yaw, "z_from": _rounded(lo), "z_to": _rounded(lo + STOREY_M), "steps": steps,
                       "tread": _rounded(tread), "width": _rounded(2 * hw), "color": _color(b.rng, P.COLOR_STAIRS)})
    well_lo, well_hi = (a, a + run) if up else (length - a - run, length - a)
    m.elements.append({"type": "slab", "name": b.name("slab"), "lo": [0.0, _rounded(-hw)],
                       "hi": [_rounded(length), _rounded(hw)], "z_bottom": _rounded(lo + STOREY_M - 0.2),
                       "z_top": _rounded(lo + STOREY_M),
                       "openings": [{"lo": [_rounded(well_lo), _rounded(-hw)], "hi": [_rounded(well_hi), _rounded(hw)]}]})
    c = b.cruise
    if up:
        m.route += [(0.0, 0.0, c), (a - 0.3, 0.0, c), (a + run + 0.5, 0.0, STOREY_M + c), (length, 0.0, STOREY_M + c)]
    else:
        m.route += [(0.0, 0.0, c), (length - a - run - 0.5, 0.0, c), (length - a + 0.3, 0.0, c - STOREY_M),
                    (length, 0.0, c - STOREY_M)]
    return m


def _goal_module(b: _Builder) -> Module:
    """The last cell: the red H sign on its closed end wall (paper §3), the goal region in front of it."""
    m = Module("goal", b.u(3.5, 5.0), b.width(1.6, 3.0))  # in one hall: the end of the hall, the H on its end wall
    m.route += [(0.0, 0.0, b.cruise), (m.length_m - 1.3, 0.0, b.cruise)]
    m.elements.append({"type": "sign", "name": "goal_sign",
                       "center": [_rounded(m.length_m - WALL_T_M - 0.05), 0.0, _rounded(b.cruise)],
                       "width": 1.2, "height": 1.0, "thickness": 0.1})
    return m


OBSTACLE_BUILDERS: dict[str, Callable[[_Builder], Module]] = {
    "trees": _trees, "windows": _windows, "pipe": _pipe, "nets": _nets, "pillars": _pillars,
    "half_walls": _half_walls, "crates": _crates, "movers": _movers, "corridor": _corridor,
}
