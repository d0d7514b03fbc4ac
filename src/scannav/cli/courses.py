"""``scannav courses generate|show|list``: generated courses as YAML files, and a top view of any course.

``generate`` writes a course from :mod:`scannav.world.procgen` in the course format
(docs/course_format.md), so it can be read, edited, viewed (``export-mjcf``) and flown
(``scannav eval --course X.yaml``); ``show`` draws a course's top view with its route and areas.
"""

from __future__ import annotations

import argparse

from ._common import MODULES_HELP


def cmd_generate(args) -> int:
    from ..world.procgen import ProcgenConfig, generate_course_dict, parse_modules, write_course_yaml

    # --topology-prob and --modules are passed only when given, so that every seed gives the course it gave
    # before the options.
    optional = {} if args.topology_prob is None else {"topology_prob": args.topology_prob}
    if args.modules is not None:
        optional["modules"] = parse_modules(args.modules)
    cfg = ProcgenConfig(movers=not args.no_movers, hall_prob=1.0 if args.hall else 0.0, door_prob=args.door_prob,
                        **optional)
    doc = generate_course_dict(args.seed, args.difficulty, cfg, name=args.name)
    out = write_course_yaml(doc, args.out)
    print(f"wrote {out}: {len(doc['elements'])} elements, {len(doc['areas'])} areas, "
          f"{len(doc.get('movers', []))} movers")
    return 0


def cmd_show(args) -> int:
    from ..eval.course_view import plot_course
    from ..world.course_yaml import load_course

    course = load_course(args.course)
    out = plot_course(course, args.out or f"{course.name}.png")
    print(f"wrote {out}")
    return 0


def cmd_list(args) -> int:
    from ..world.course_yaml import list_courses

    print("\n".join(list_courses()))
    return 0


def register(sub) -> None:
    """Add the ``courses`` command group to the CLI."""
    c = sub.add_parser("courses", help="generate courses as YAML files, draw a course's top view",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    cs = c.add_subparsers(dest="courses_command", required=True)
    g = cs.add_parser("generate", help="write a generated course as a YAML course file")
    g.add_argument("--seed", type=int, required=True, help="generator seed (>= 0); equal seeds give equal courses")
    g.add_argument("--difficulty", type=float, default=0.5,
                   help="in [0, 1]: module count, obstacle density and gap tightness (default: 0.5)")
    g.add_argument("--out", required=True, help="output .yaml path")
    g.add_argument("--name", default=None, help="course name (default: procgen_s<seed>_d<difficulty>)")
    g.add_argument("--no-movers", action="store_true", help="no moving walls or nets")
    g.add_argument("--hall", action="store_true", help="one hall, as the paper's static and dynamic courses: "
                   "every area the same width, no turns, staircases or corridors")
    g.add_argument("--modules", default=None, metavar="LIST", help=MODULES_HELP)
    g.add_argument("--door-prob", type=float, default=0.0, metavar="P",
                   help="share of window walls whose opening on the route is a door down to the floor, and of corridors "
                   "with a wall across them holding such a door (default: 0)")
    g.add_argument("--topology-prob", type=float, default=None, metavar="P",
                   help="chance, before each obstacle module after the first, of an L-turn, U-turn or staircase, "
                   "scaled by (0.5 + difficulty) and capped at 0.9 (default: the generator's 0.35)")
    g.set_defaults(func=cmd_generate)
    s = cs.add_parser("show", help="write a top-view PNG of a course with its route and areas")
    s.add_argument("course", help="shipped course name or YAML path")
    s.add_argument("--out", default=None, help="output .png path (default: <course name>.png)")
    s.set_defaults(func=cmd_show)
    ls = cs.add_parser("list", help="list the shipped courses")
    ls.set_defaults(func=cmd_list)
