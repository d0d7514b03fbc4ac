"""A course's mirror image across the world x-z plane (y -> -y).

The drone, its camera (mounted on the body's x axis, paper §3) and its action set are left-right
symmetric, so a mirrored course is flown by the mirrored policy: the camera image flipped
left-right and every yaw and lateral command negated. A policy that flies a course but not its mirror
image has memorised which way to turn, not learned to see where to go. ``scannav validate`` flies the
mirrored shipped courses for that reason, and training can mirror the courses it draws
(:class:`scannav.env.procgen_stream.ProcgenEnvConfig`'s ``mix_mirror_prob``).

The goal sign's "H" is itself left-right symmetric, so no texture needs flipping.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .course import Area, Course, Goal, Region, Start
from .course_yaml import load_course

MIRROR_SUFFIX = "_mirror"
"""Appended to a mirrored course's name."""


def mirror_region(region: Region) -> Region:
    """``region`` mirrored across y = 0: y in [lo, hi] becomes [-hi, -lo]."""
    (x0, y0, z0), (x1, y1, z1) = region.lo_m, region.hi_m
    return Region((x0, -y1, z0), (x1, -y0, z1))


def _flip_y(points_m) -> np.ndarray:
    """A float64 copy of (N, 3) points with y negated."""
    out = np.array(points_m, dtype=np.float64, copy=True)
    out[:, 1] *= -1.0
    return out


def mirror_course(course: Course, name: str | None = None) -> Course:
    """``course`` mirrored across the world x-z plane: every position's y and every heading negated.

    Primitives keep their kind, size, colour, texture and name, with centre y -> -y and yaw -> -yaw; a
    mover's axis is mirrored, so its travel parameter (limits, step, s0) is unchanged. Areas, start,
    goal, bounds and the route are mirrored the same way. ``name`` defaults to the course's name with
    :data:`MIRROR_SUFFIX`. Mirroring twice gives the course back (names aside)."""
    g = course.geometry
    geometry = dataclasses.replace(g, center_m=_flip_y(g.center_m), yaw_rad=-np.asarray(g.yaw_rad, dtype=np.float64))
    movers = tuple(dataclasses.replace(m, axis=(m.axis[0], -m.axis[1], m.axis[2])) for m in course.movers)
    return dataclasses.replace(
        course, name=name if name is not None else course.name + MIRROR_SUFFIX,
        bounds=mirror_region(course.bounds), geometry=geometry,
        areas=tuple(Area(a.name, mirror_region(a.region)) for a in course.areas),
        start=Start(mirror_region(course.start.region), -course.start.yaw_rad),
        goal=Goal(mirror_region(course.goal.region)), movers=movers, route_m=_flip_y(course.route_m))


def load_mirrored(name_or_path: str | Path) -> Course:
    """The mirror image of a shipped course name or YAML path (:func:`~scannav.world.course_yaml.load_course`)."""
    return mirror_course(load_course(name_or_path))


__all__ = ["MIRROR_SUFFIX", "load_mirrored", "mirror_course", "mirror_region"]
