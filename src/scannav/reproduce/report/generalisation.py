"""The "Generalisation" section of REPORT.md (issue 14): every shipped policy on courses it may never have seen.

Rows (:func:`scannav.eval.generalisation.default_specs`): the unknown course
(zero-shot), 100 generated test courses at difficulty 0.5 and 100 at 1.0
(generator seeds from ``TEST_SEED_BASE`` = 10**6 up, disjoint from every
training stream), 100 test courses at difficulty 0.5 laid out as one hall (the
paper's layout; no target), static and dynamic, their mirror images, and the hand-written example
courses (a fifth of the episodes each); each flown from the course start,
deterministically, with noise off and with the Kinect-like profile. The
goal-conditioned navigator (issue 17) flies the test courses, static and
dynamic too, and the unknown course in two rows of its own: waypoints every
5 m of its route, and the final goal only; the goal-blind policies fly the
plain "unknown" row and show "n/a" in the navigator's. The flying is
:func:`scannav.eval.generalisation.fly_generalisation`; this module picks the
shipped files, renders the tables, the failure ends and the trajectory figures
of the general policy and the navigator.

Each policy flies its ``<name>.onnx`` (the file the held-out courses of issue 14
are flown with), or ``<name>.pt`` where no ``.onnx`` is shipped; one not shipped
at all (``general`` and ``navigator`` while they train) is listed as "not shipped yet" and the
other rows are still flown.

There is no cache: like Table 1, every row is flown again on each build.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from ...eval.generalisation import (KINECT_NOISE, NOISE_PROFILES, UNKNOWN_FINAL_GOAL, UNKNOWN_WAYPOINTS, CourseSpec,
                                    GeneralisationRow, failure_ends)
from ...world.course_yaml import EXAMPLES_DIR
from ...world.recolor import MAX_PALETTE

POLICIES = ("general", "navigator", "static", "dynamic")
"""Policies of the section, in table order: the generalist, the goal-conditioned navigator, then the
specialists for comparison."""
GENERAL = "general"
"""The goal-blind generalist (issue 14): targets assessed, trajectories drawn."""
NAVIGATOR = "navigator"
"""The goal-conditioned navigator (issue 17): targets assessed, trajectories drawn."""
TARGETS = {"unknown": 0.5, "procgen d=0.5": 0.8, "procgen d=1.0": 0.6, "static": 0.9, "dynamic": 0.8}
"""Issue 14's targets for the general policy, noise off: row label -> success from the start."""
NAVIGATOR_TARGETS = {"procgen d=0.5": 0.95, "procgen d=1.0": 0.85, UNKNOWN_WAYPOINTS: 0.9, "static": 0.95,
                     "dynamic": 0.9}
"""Issue 17's targets for the navigator, noise off (the final-goal-only unknown row is reported without one)."""
POLICY_TARGETS = {GENERAL: TARGETS, NAVIGATOR: NAVIGATOR_TARGETS}
"""Policy -> its noise-free targets; the other policies' rows have none."""
NOISE_KEEP = 0.9
"""Under the Kinect-like noise each general rate should be at least this fraction of its noise-free rate."""
NOISE_KEEP_OF = {GENERAL: NOISE_KEEP}
"""Policy -> its Kinect-like target as a fraction of the noise-free rate (issue 17 sets none for the navigator,
whose Kinect rows are reported with their ratio only)."""
FIGURE_POLICIES = (GENERAL, NAVIGATOR)
"""Policies whose trajectories are drawn (they keep their episode records)."""
NO_GOAL = "n/a (no goal input)"
"""Summary cell of a row that needs a goal input, for a goal-blind policy."""


@dataclass
class PolicyFlights:
    """One policy of the section: the file flown and its rows (no rows: not shipped)."""

    name: str
    path: Path | None
    """File flown (None: neither ``.onnx`` nor ``.pt`` is shipped)."""
    trained_on: str | None = None
    """What its run config says it trained on, in words (None: not shipped)."""
    zero_shot: bool | None = None
    """Whether the unknown course is unseen in its training (None: unrecorded or not shipped)."""
    rows: list[GeneralisationRow] = field(default_factory=list)
    wall_s: float = 0.0
    """Wall-clock seconds spent flying its rows."""
    goal_input: bool | None = None
    """Whether it is goal-conditioned (observation key ``goal``; None: not shipped)."""

    @property
    def shipped(self) -> bool:
        return self.path is not None


def policy_file(name: str, policy_dir: str | Path | None = None) -> Path | None:
    """The shipped ``<name>.onnx``, else ``<name>.pt``, else None."""
    from ...policies import shipped_policy_path

    for fmt in ("onnx", "pt"):
        try:
            return shipped_policy_path(name, fmt, policy_dir)
        except FileNotFoundError:
            continue
    return None


def load_section_policies(policy_dir: str | Path | None, policies: Sequence[str] = POLICIES
                          ) -> list[tuple[PolicyFlights, object]]:
    """(entry, loaded policy or None) per name of ``policies``: every shipped one loaded, so that a corrupt file
    fails before anything is flown."""
    from ...agent.inference import load_policy
    from ...eval.generalisation import has_goal_input, seen_in_training

    out = []
    for name in policies:
        path = policy_file(name, policy_dir)
        pol = load_policy(path) if path is not None else None
        pf = PolicyFlights(name, path)
        if pol is not None:
            pf.trained_on = trained_on_words(pol)
            seen = seen_in_training(pol, "unknown")
            pf.zero_shot = None if seen is None else not seen
            pf.goal_input = has_goal_input(pol)
        out.append((pf, pol))
    return out


def trained_on_words(policy) -> str:
    """"static", "generated courses (generator seeds 0..99999) + static, dynamic", "an unrecorded course"."""
    from ...eval.generalisation import training_courses

    t = training_courses(policy)
    if t["course"] is None:
        return "an unrecorded course"
    words = t["course"]
    if t["generator_seeds"] is not None:
        r = t["generator_seeds"]
        words = f"generated courses (generator seeds {r.start}..{r.stop - 1})"
    return words + (f" + {', '.join(t['mix'])}" if t["mix"] else "")


def fly_section(loaded: Sequence[tuple[PolicyFlights, object]], specs: Sequence[CourseSpec],
                max_steps: int | None = None, progress=None) -> list[PolicyFlights]:
    """Fly the rows of every shipped policy of ``loaded`` (:func:`load_section_policies`); returns the entries.

    Each policy flies the specs it can (:func:`scannav.eval.generalisation.specs_for`: the waypoint rows need a
    goal input). The general policy and the navigator keep their episode records (for the trajectory figures)."""
    from ...eval.generalisation import fly_generalisation

    for pf, pol in loaded:
        if pol is None:
            continue
        t0 = time.perf_counter()
        keep = max(s.episodes for s in specs) if pf.name in FIGURE_POLICIES else 0
        pf.rows = fly_generalisation(pol, specs, max_steps=max_steps, keep_records=keep, progress=progress,
                                     controller=pf.name)
        pf.wall_s = time.perf_counter() - t0
    return [pf for pf, _ in loaded]


def episodes_to_fly(loaded: Sequence[tuple[PolicyFlights, object]], specs: Sequence[CourseSpec]) -> int:
    """Episodes :func:`fly_section` flies (for a progress bar's total)."""
    from ...eval.generalisation import specs_for

    return sum(s.episodes for _, pol in loaded if pol is not None for s in specs_for(pol, specs)) \
        * len(NOISE_PROFILES)


# --------------------------------------------------------------------------- markdown

def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def _line(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _rows_by(pf: PolicyFlights) -> dict[tuple[str, str], GeneralisationRow]:
    return {(r.spec.label, r.noise): r for r in pf.rows}


def _ratio(pf: PolicyFlights, row: GeneralisationRow) -> float | None:
    """Kinect rate over the noise-free rate of the same courses (None: noise-free row, or it scored 0)."""
    if row.noise == "off":
        return None
    off = _rows_by(pf).get((row.spec.label, "off"))
    if off is None or off.result.success_rate == 0:
        return None
    return row.result.success_rate / off.result.success_rate


def target_cells(pf: PolicyFlights, row: GeneralisationRow) -> tuple[str, str]:
    """(target, met?) of a row: the general policy's issue-14 and the navigator's issue-17 targets; "-" for the
    others (and for the navigator's Kinect-like rows, which issue 17 gives no target)."""
    targets = POLICY_TARGETS.get(pf.name, {})
    if row.spec.label not in targets:
        return "-", "-"
    if row.noise == "off":
        t = targets[row.spec.label]
        return f">= {_pct(t)}", "met" if row.result.success_rate >= t else "not met"
    if pf.name not in NOISE_KEEP_OF:
        return "-", "-"
    keep = NOISE_KEEP_OF[pf.name]
    ratio = _ratio(pf, row)
    met = "met" if ratio is not None and ratio >= keep else "not met"
    return f">= {keep:g} x off", met


def summary_markdown(flights: Sequence[PolicyFlights], specs: Sequence[CourseSpec] = ()) -> str:
    """Courses x shipped policies: success from the start, noise off / Kinect-like.

    Rows in the order of ``specs`` (then any other flown label); a row needing a goal input reads
    :data:`NO_GOAL` for a goal-blind policy, any other row a policy did not fly "-"."""
    shipped = [pf for pf in flights if pf.shipped]
    spec_of = {s.label: s for s in specs}
    for pf in shipped:
        for r in pf.rows:
            spec_of.setdefault(r.spec.label, r.spec)
    flown = {r.spec.label for pf in shipped for r in pf.rows}
    labels = [lb for lb in spec_of if lb in flown]
    head = ["Courses"] + [f"{pf.name} (off / Kinect)" for pf in shipped]
    lines = [_line(head), "|" + "---|" * len(head)]
    for label in labels:
        cells = [label]
        for pf in shipped:
            by = _rows_by(pf)
            if not any((label, n) in by for n in NOISE_PROFILES):
                cells.append(NO_GOAL if spec_of[label].needs_goal and pf.goal_input is False else "-")
                continue
            cells.append(" / ".join(_pct(by[(label, n)].result.success_rate) if (label, n) in by else "-"
                                    for n in NOISE_PROFILES))
        lines.append(_line(cells))
    return "\n".join(lines) + "\n"


DETAIL_HEAD = ("Policy", "Courses", "Noise", "Episodes", "Success", "Target", "Met?", "Kinect / off",
               "Onboard collisions", "Ground-truth crashes", "Timeouts", "Successes with ground-truth contact")
"""Columns of the detailed table."""


def detail_markdown(flights: Sequence[PolicyFlights], policy_dir_label: str = "src/scannav/policies") -> str:
    """One line per (policy, courses, noise); a policy not shipped gets one "not shipped yet" line."""
    lines = [_line(DETAIL_HEAD), "|" + "---|" * len(DETAIL_HEAD)]
    for pf in flights:
        if not pf.shipped:
            lines.append(_line([pf.name, f"not shipped yet (no {pf.name}.onnx or {pf.name}.pt in "
                                         f"{policy_dir_label})"] + ["-"] * (len(DETAIL_HEAD) - 2)))
            continue
        for r in pf.rows:
            res, ratio = r.result, _ratio(pf, r)
            target, met = target_cells(pf, r)
            bad = len(r.contact_successes)
            lines.append(_line([pf.name, r.spec.label, r.noise, str(res.episodes), f"**{_pct(res.success_rate)}**",
                                target, met, "-" if ratio is None else f"{ratio:.2f}", _pct(res.collision_rate),
                                _pct(res.crash_rate), _pct(res.timeout_rate), f"**{bad}**" if bad else "0"]))
    return "\n".join(lines) + "\n"


def failures_markdown(flights: Sequence[PolicyFlights]) -> str:
    """Where the failed episodes of each row ended (fixed courses: arc length along the route; test
    courses: the module the drone was in)."""
    lines = []
    for pf in flights:
        for r in pf.rows:
            where = failure_ends(r.result)
            if where:
                n = sum(not e["success"] for e in r.result.per_episode)
                lines.append(f"- {pf.name} / {r.spec.label} / noise {r.noise}: {n} failed; {where}")
    if not lines:
        return "No failed episode.\n"
    return "\n".join(lines) + "\n"


def check_statement(flights: Sequence[PolicyFlights]) -> str:
    """The per-episode check that no success made ground-truth contact, as a sentence."""
    n = sum(e["success"] for pf in flights for r in pf.rows for e in r.result.per_episode)
    bad = [(pf.name, r.spec.label, r.noise, k) for pf in flights for r in pf.rows for k in r.contact_successes]
    if bad:
        return (f"**{len(bad)} of the {n} successes made ground-truth contact** (a bug: a success requires "
                "reaching the goal without it): " + ", ".join(f"{p} / {c} / {nz} episode {k}"
                                                               for p, c, nz, k in bad) + ".")
    return (f"Checked per episode: none of the {n} successful episodes of this section made ground-truth "
            "contact.")


# --------------------------------------------------------------------------- figures

def _slug(text: str) -> str:
    """``text`` as a file-name stem: runs of other characters than letters and digits become one "_"."""
    return re.sub(r"[^0-9A-Za-z]+", "_", text).strip("_")


def write_figures(pf: PolicyFlights, fig_dir: Path) -> list[tuple[str, Path]]:
    """Top views (coloured by time) of ``pf``'s noise-free flights: each unknown row (its first success, else
    episode 0) and the first test course of each difficulty. Returns (caption, png) per figure."""
    from ...eval.trajectory_plots import plot_top_view
    from ...world.course_yaml import load_course
    from ...eval.generalisation import generated_course

    out = []
    for r in pf.rows:
        if r.noise != "off" or not r.records or r.spec.repainted:  # a repainted row's paths are its base row's
            continue
        if r.spec.procgen:
            k = 0
            course = generated_course(r.spec, r.result.per_episode[k]["course_seed"])
        elif r.spec.course == "unknown":
            k = next((i for i, rec in enumerate(r.records) if rec.success), 0)
            course = load_course(r.spec.course)
        else:
            continue
        rec = r.records[k]
        what = f"{_outcome(rec)} after {rec.length} steps, {rec.path_length_m:.1f} m flown"
        ep = r.result.per_episode[k]
        if "waypoint_count" in ep:
            what += f", {ep['waypoints_reached']} of {ep['waypoint_count']} waypoints reached"
        # Rows that set the waypoints share a course with others: their label tells their figures apart.
        stem = _slug(r.spec.label) if r.spec.sets_waypoints else "".join(c if c.isalnum() else "_"
                                                                         for c in f"{course.name}")
        name = r.spec.label if r.spec.sets_waypoints else course.name
        png = plot_top_view(course, [(f"{pf.name} policy, episode {k}: {what}", rec.path_world_m)],
                            fig_dir / f"generalisation_{pf.name}_{stem}_top.png", "time",
                            title=f"{name}: {pf.name} policy (noise off)")
        label = (f"test course {course.name} (generator seed {ep['course_seed']}, "
                 f"difficulty {r.spec.difficulty:g})" if r.spec.procgen else f"{name}, episode seed {k}")
        out.append((f"{label}: {what}", png))
    return out


def _outcome(rec) -> str:
    return "success" if rec.success else "crash" if rec.crash else "collision" if rec.collision else "timeout"


def section_markdown(flights: Sequence[PolicyFlights], specs: Sequence[CourseSpec], root: Path, fig_dir: Path,
                     header: str, policy_dir_label: str = "src/scannav/policies") -> list[str]:
    """The whole section as markdown lines; writes the general policy's figures into ``fig_dir``."""
    from ...env.procgen_env import TEST_SEED_BASE

    k = KINECT_NOISE
    rows = []
    for s in specs:
        if s.procgen:
            row = (f"{s.label}: {s.episodes} generated test courses at difficulty {s.difficulty:.1f}, one "
                   f"episode each (generator seeds {s.seed_base}..{s.seed_base + s.episodes - 1})")
            if s.repainted:
                row += (f", each repainted from a random palette of 1-{MAX_PALETTE} colours (palette seed = its generator "
                        "seed)")
        else:
            where = (f"the hand-written example course `{Path(s.course).name}`"
                     if Path(s.course).parent == EXAMPLES_DIR else f"the `{s.course}` course")
            if s.mirrored:
                where = "the mirror image (y -> -y) of " + where
            row = f"{s.label}: {s.episodes} episodes on {where} (seeds 0..{s.episodes - 1})"
            if s.repainted:
                row += (f", each episode's course repainted from a random palette of 1-{MAX_PALETTE} colours "
                        "(palette seed = its seed)")
        if s.final_goal_only:
            row += "; goal-conditioned policies only, the goal centre their only waypoint"
        elif s.waypoint_spacing_m is not None:
            row += (f"; goal-conditioned policies only, waypoints every {s.waypoint_spacing_m:g} m of the route "
                    "ending at the goal centre")
        elif s.needs_goal:
            row += "; goal-conditioned policies only"
        elif s.goal_input is False:
            row += "; goal-blind policies only (a goal-conditioned one flies this course in its waypoint rows)"
        rows.append(row)
    lines = [header, "",
             "Every shipped policy flown from the course start (start mode D) with deterministic actions (the "
             "policy mean), in its own env config. Test-course generator seeds start at TEST_SEED_BASE = "
             f"{TEST_SEED_BASE:,}; training streams only use seeds below it. A goal-conditioned policy (the "
             "navigator) is given the body-frame unit vector and distance to its next waypoint; unless a row says "
             "otherwise its waypoints are its course's route resampled at the spacing of its own training config, "
             "ending at the goal centre. Rows:", ""]
    lines += [f"- {r}" for r in rows]
    lines += ["", "Each row is flown twice: camera noise off, and the Kinect-like profile (disparity quantisation "
              f"f b = {k.disparity_fb_px_m:g} px m, {100 * k.depth_dropout_prob:g}% depth dropout, RGB noise "
              f"{k.rgb_noise_std:g} levels, brightness jitter {k.rgb_brightness_jitter:g}). Success = reaching the "
              "goal without ground-truth contact. Policies:", ""]
    for pf in flights:
        if pf.shipped:
            zs = {True: "unknown is zero-shot", False: "**not zero-shot on unknown**",
                  None: "zero-shot on unknown not recorded"}[pf.zero_shot]
            took = f"{pf.wall_s:.0f} s" if pf.wall_s < 120 else f"{pf.wall_s / 60:.0f} min"
            goal = {True: "goal-conditioned", False: "goal-blind", None: "goal input unknown"}[pf.goal_input]
            lines.append(f"- {pf.name}: flown from `{pf.path.name}`; trained on {pf.trained_on} ({zs}); {goal}; "
                         f"its rows took {took} to fly")
        else:
            lines.append(f"- {pf.name}: **not shipped yet** (no `{pf.name}.onnx` or `{pf.name}.pt` in "
                         f"`{policy_dir_label}`); its rows, targets and trajectories are absent below")
    lines += ["", "Success from the start (noise off / Kinect-like; "
              f"{NO_GOAL}: the row gives the policy waypoints and it has no goal input):", "",
              summary_markdown(flights, specs), detail_markdown(flights, policy_dir_label)]
    shipped = {pf.name: pf for pf in flights if pf.shipped}
    general = shipped.get(GENERAL)
    if general is not None:
        lines += [f"{_met_count(general)} general-policy targets met (issue 14: unknown >= 50%, "
                  "test courses >= 80% at difficulty 0.5 and >= 60% at 1.0, static >= 90%, dynamic >= 80%; under the "
                  f"Kinect-like noise at least {NOISE_KEEP:g} x the noise-free rate).", ""]
    navigator = shipped.get(NAVIGATOR)
    if navigator is not None:
        lines += [f"{_met_count(navigator)} navigator targets met (issue 17, noise off: test courses >= 95% at "
                  f"difficulty 0.5 and >= 85% at 1.0, {UNKNOWN_WAYPOINTS} >= 90%, static >= 95%, dynamic >= 90%; "
                  f"the `{UNKNOWN_FINAL_GOAL}` row and the Kinect-like rows are reported without a target).", ""]
    lines += [check_statement(flights), "", "Where failed episodes ended (fixed courses: arc length along the route; "
              "test courses: the module the drone was in and how much of the route it had flown):", "",
              failures_markdown(flights)]
    for name in FIGURE_POLICIES:
        who = "the general policy" if name == GENERAL else f"the {name}"
        lines += [f"### Trajectories of {who}", ""]
        pf = shipped.get(name)
        if pf is None:
            lines += [f"Not drawn: {who} is not shipped yet.", ""]
            continue
        for caption, png in write_figures(pf, fig_dir):
            lines += [caption + ".", "", f"![{caption}]({png.relative_to(root).as_posix()})", ""]
    return lines


def _met_count(pf: PolicyFlights) -> str:
    """"3 of 10": the targets of ``pf``'s rows that are met, of those assessed."""
    assessed = [m for _, m in (target_cells(pf, r) for r in pf.rows) if m != "-"]
    return f"{assessed.count('met')} of {len(assessed)}"
