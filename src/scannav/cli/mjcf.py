"""``scannav export-mjcf COURSE OUT``: a course as MJCF for MuJoCo's viewer (see :mod:`scannav.world.mjcf`)."""

from __future__ import annotations


def cmd_export_mjcf(args) -> int:
    from ..world.course_yaml import load_course
    from ..world.mjcf import export_mjcf

    course = load_course(args.course)
    out = export_mjcf(course, args.out)
    print(f"wrote {out} ({course.geometry.n} geoms); view it with: python -m mujoco.viewer --mjcf={out}")
    return 0


def register(sub) -> None:
    """Add the ``export-mjcf`` sub-command to the CLI."""
    m = sub.add_parser("export-mjcf", help="export a course as MJCF for MuJoCo's viewer")
    m.add_argument("course", help="shipped course name (static, dynamic, unknown, tiny, corridor) or YAML path")
    m.add_argument("out", help="output .xml path")
    m.set_defaults(func=cmd_export_mjcf)
