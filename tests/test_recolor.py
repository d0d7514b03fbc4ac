"""Repainted courses (colour domain randomisation): only colours change, the stream draws them at the given
share without changing streams that do not ask, and validation rows fly them."""

import numpy as np
import pytest
from course_helpers import check_stream_option_refused

from scannav.env.procgen_stream import RECOLOR, CourseStream, ProcgenEnvConfig, _spec, recolor_seed
from scannav.eval.generalisation import CourseSpec, fixed_course, generated_course
from scannav.sensors.camera import Camera, CameraConfig
from scannav.world.course_yaml import load_course
from scannav.world.geometry import TEX_GOAL_H
from scannav.world.procgen import generate_course
from scannav.world.recolor import MAX_PALETTE, RECOLOR_SUFFIX, palette_colors, recolor_course


def _groups(course):
    g = course.geometry
    return [(g.names[i], *map(int, g.color[i])) for i in range(g.n)]


def test_repainting_changes_the_colours_and_nothing_else():
    c = load_course("static")
    r = recolor_course(c, 7)
    assert r.name == f"static{RECOLOR_SUFFIX}7"
    for f in ("center_m", "half_m", "yaw_rad", "kind", "mover", "texture", "semantic"):
        np.testing.assert_array_equal(getattr(r.geometry, f), getattr(c.geometry, f))
    assert r.geometry.names == c.geometry.names and r.movers == c.movers and r.areas == c.areas
    np.testing.assert_array_equal(r.route_m, c.route_m)
    assert r.start == c.start and r.goal == c.goal and r.bounds == c.bounds
    # The input is untouched, and the same seed gives the same paint.
    assert not np.array_equal(r.geometry.color, c.geometry.color)
    np.testing.assert_array_equal(recolor_course(c, 7).geometry.color, r.geometry.color)
    assert not np.array_equal(recolor_course(c, 8).geometry.color, r.geometry.color)


def test_a_palette_has_one_to_four_colours_and_paints_each_surface_group_one_colour():
    c = generate_course(2_000_003, 1.0)
    sign = c.geometry.texture == TEX_GOAL_H
    assert sign.any()
    sizes = set()
    for seed in range(60):
        col = palette_colors(c, seed)
        np.testing.assert_array_equal(col[sign], c.geometry.color[sign])  # the goal sign keeps its H on white
        colours = {tuple(x) for x in col[~sign]}
        sizes.add(len(colours))
        painted = {}
        for key, new in zip(_groups(c), map(tuple, col)):
            assert painted.setdefault(key, new) == new  # one element's same-coloured parts stay one colour
    assert sizes == set(range(1, MAX_PALETTE + 1))  # every palette size is drawn (60 seeds)


def test_a_repainted_course_renders_the_same_depth_and_other_colours():
    """Depth is geometry's: bit for bit the same; the RGB differs wherever a repainted surface is seen."""
    c = load_course("static")
    r = recolor_course(c, 3)
    cfg = CameraConfig()
    pos = np.array([[1.0, 0.0, 1.5], [6.0, 1.0, 1.2]])
    rot = np.repeat(np.eye(3)[None], 2, axis=0)
    fa, fb = Camera(c.geometry, cfg).render(pos, rot, with_ids=True), Camera(r.geometry, cfg).render(pos, rot)
    np.testing.assert_array_equal(fa.depth_m, fb.depth_m)
    hit = (fa.prim_id >= 0) & (c.geometry.texture[fa.prim_id] != TEX_GOAL_H)
    changed = np.any(fa.rgb != fb.rgb, axis=-1)
    assert changed[hit].mean() > 0.5 and not changed[~hit & (fa.prim_id < 0)].any()  # the sky stays the sky


def test_bad_palette_seeds_are_named():
    c = load_course("tiny")
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="recolor: seed must be an integer >= 0"):
            recolor_course(c, bad)


# --------------------------------------------------------------------------- training stream


def test_the_stream_repaints_generated_and_fixed_courses_at_the_given_share():
    cfg = ProcgenEnvConfig(pool_size=0, mix_courses=("static",), mix_prob=0.3, recolor_prob=0.5)
    s = CourseStream(cfg, seed=5)
    draws = [s.draw() for _ in range(2000)]
    gen = [d for d in draws if d[0] == "gen"]
    fixed = [d for d in draws if d[0] == "fixed"]
    for group in (gen, fixed):
        share = np.mean([recolor_seed(d) is not None for d in group])
        assert 0.44 < share < 0.56, share
    # A generated course's palette is its generator seed's, so a seed gives one course whichever stream draws it.
    assert all(recolor_seed(d) == d[1] for d in gen if recolor_seed(d) is not None)
    spec = next(d for d in fixed if recolor_seed(d) is not None)
    course = s.course(spec)
    assert course.name == f"static{RECOLOR_SUFFIX}{recolor_seed(spec)}"
    np.testing.assert_array_equal(course.geometry.center_m, load_course("static").geometry.center_m)
    # Checkpoints keep specs as lists: the paint survives the round trip, with the other marks.
    for d in draws[:200] + [("gen", 3, 0.5, "anywhere", f"{RECOLOR}3"), ("fixed", "static", "mirrored", f"{RECOLOR}9")]:
        assert _spec(list(d)) == d


def test_repainted_fixed_courses_are_dropped_from_the_cache_when_done():
    cfg = ProcgenEnvConfig(pool_size=1, mix_courses=("tiny",), mix_prob=1.0, recolor_prob=1.0)
    s = CourseStream(cfg, seed=1)
    specs = [s.draw() for _ in range(5)]
    for spec in specs:
        s.course(spec)
        s.episode_done(True, {spec}, spec)
    held = [k for k in s._cache if k[0] == "fixed"]
    assert held == [specs[-1]] and len(set(specs)) == 5  # of five palettes, only the one in use is held


def test_without_repainting_the_stream_draws_as_before():
    """recolor_prob = 0 makes no extra draw: the pool and the draws are those of a config without the field."""
    kw = dict(pool_size=4, mix_courses=("static",), mix_prob=0.3, mix_mirror_prob=0.5, goal_anywhere_prob=0.3)
    a, b = CourseStream(ProcgenEnvConfig(**kw), seed=1), CourseStream(ProcgenEnvConfig(**kw, recolor_prob=0.0), seed=1)
    c = CourseStream(ProcgenEnvConfig(**kw, recolor_prob=0.5), seed=1)
    da, db, dc = ([s.draw() for _ in range(300)] for s in (a, b, c))
    assert a.pool == b.pool and da == db and not any(recolor_seed(d) is not None for d in da)
    # Generated courses are repainted per generator seed, apart from the stream's draws: same seeds, same order.
    assert [p[:3] for p in c.pool] == [p[:3] for p in a.pool]
    assert any(recolor_seed(d) is not None for d in dc)


def test_bad_repaint_shares_are_named():
    for bad in (-0.1, 1.5, True, float("nan")):
        with pytest.raises(ValueError, match="ProcgenEnvConfig.recolor_prob must be a number in"):
            ProcgenEnvConfig(recolor_prob=bad)


def test_the_train_cli_stores_the_repaint_share_and_refuses_it_where_it_means_nothing(tmp_path, capsys):
    from scannav import runs
    from scannav.cli import main as cli_main

    rd = str(tmp_path)
    args = ["train", "--course", "procgen", "--obs", "depth", "--envs", "2", "--horizon", "16", "--threads", "1",
            "--no-progress", "--total-steps", "64", "--pool", "2", "--runs-dir", rd]
    assert cli_main([*args, "--name", "r", "--mix", "tiny", "--mix-prob", "1.0", "--recolor-prob", "1.0"]) == 0
    assert runs.read_run_config(tmp_path / "r")["procgen"]["recolor_prob"] == 1.0
    state = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "r"))["extra"]["env_state"]
    assert all(s[:2] == ["fixed", "tiny"] and s[-1].startswith(RECOLOR) for s in state["specs"])
    check_stream_option_refused(tmp_path, capsys, "--recolor-prob", "0.5", "r")
    assert cli_main(["train", "--course", "procgen", "--recolor-prob", "2", "--runs-dir", str(tmp_path / "y"),
                     "--total-steps", "10", "--no-progress"]) == 2
    assert "recolor_prob must be a number in [0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()  # nothing written


# --------------------------------------------------------------------------- evaluation rows


def test_repainted_rows_fly_the_same_geometry_in_each_episodes_own_paint():
    gen = CourseSpec("g", difficulty=0.5, seed_base=2_000_000, repainted=True)
    a, b = generated_course(gen, 2_000_001), generated_course(CourseSpec("g", difficulty=0.5, seed_base=2_000_000), 2_000_001)
    np.testing.assert_array_equal(a.geometry.center_m, b.geometry.center_m)
    np.testing.assert_array_equal(a.geometry.color, palette_colors(b, 2_000_001))
    fixed = CourseSpec("static, repainted", course="static", repainted=True, episode_seed_base=10_000)
    c0, c1 = fixed_course(fixed, 0), fixed_course(fixed, 1)
    np.testing.assert_array_equal(c0.geometry.color, palette_colors(load_course("static"), 10_000))
    assert not np.array_equal(c0.geometry.color, c1.geometry.color)
    with pytest.raises(ValueError, match="repainted must be a bool"):
        CourseSpec("static", course="static", repainted=1)


def test_validation_adds_repainted_rows_on_request():
    from scannav.eval import validation as V

    labels = [s.label for s in V.validation_specs(False, 2, 2)]
    assert not any("repainted" in x for x in labels)  # the default rows are unchanged
    specs = V.validation_specs(False, 2, 2, repainted=("static",), repainted_difficulties=(0.5,))
    extra = [s for s in specs if s.repainted]
    assert [s.label for s in extra] == ["procgen d=0.5, repainted", "static, repainted"]
    assert [s.label for s in specs if not s.repainted] == labels


def test_the_docs_give_the_palette_size_the_code_draws():
    from pathlib import Path

    from scannav.cli import train as cli_train, validate as cli_validate

    root = Path(__file__).resolve().parents[1]
    words = f"1-{MAX_PALETTE} colours"
    assert words in " ".join((root / "README.md").read_text().split())
    for src in (cli_train, cli_validate):
        assert words in Path(src.__file__).read_text()  # the --recolor-prob and --repainted help texts
