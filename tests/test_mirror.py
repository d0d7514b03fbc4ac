"""A course's mirror image (scannav.world.mirror) and the places that fly it: the training stream's
mirrored fixed courses and the validation rows."""

import numpy as np
import pytest
from course_helpers import check_stream_option_refused

from scannav.env.procgen_stream import MIRRORED, CourseStream, ProcgenEnvConfig, _spec
from scannav.eval.episodes import oracle_policy
from scannav.eval.evaluate import evaluate, make_eval_env
from scannav.eval.generalisation import CourseSpec
from scannav.sensors.camera import Camera, CameraConfig
from scannav.world.course_yaml import load_course
from scannav.world.distance import polyline_clearance
from scannav.world.mirror import MIRROR_SUFFIX, mirror_course

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_mirroring_twice_gives_the_course_back():
    c = load_course("dynamic")
    m = mirror_course(c)
    assert m.name == "dynamic" + MIRROR_SUFFIX
    back = mirror_course(m, name=c.name)
    for key in ("center_m", "half_m", "yaw_rad", "kind", "texture", "color", "mover"):
        np.testing.assert_array_equal(getattr(back.geometry, key), getattr(c.geometry, key))
    np.testing.assert_array_equal(back.route_m, c.route_m)
    assert back.bounds == c.bounds and back.start == c.start and back.goal == c.goal and back.areas == c.areas
    assert back.movers == c.movers


def test_the_mirror_negates_every_y_and_heading():
    c = load_course("static")
    m = mirror_course(c)
    np.testing.assert_array_equal(m.geometry.center_m[:, 1], -c.geometry.center_m[:, 1])
    np.testing.assert_array_equal(m.geometry.center_m[:, [0, 2]], c.geometry.center_m[:, [0, 2]])
    np.testing.assert_array_equal(m.geometry.yaw_rad, -c.geometry.yaw_rad)
    np.testing.assert_array_equal(m.route_m[:, 1], -c.route_m[:, 1])
    # static's side net hangs at y = -1.5 (x = 45): its mirror at +1.5.
    k = c.geometry.names.index("net_side")
    assert c.geometry.center_m[k, 1] < 0 < m.geometry.center_m[k, 1]
    lo, hi = c.goal.region.lo_m, c.goal.region.hi_m
    assert m.goal.region.lo_m == (lo[0], -hi[1], lo[2]) and m.goal.region.hi_m == (hi[0], -lo[1], hi[2])
    d = load_course("dynamic")
    md = mirror_course(d)
    assert [mv.axis for mv in md.movers] == [(a[0], -a[1], a[2]) for a in (mv.axis for mv in d.movers)]
    assert [(mv.s_min_m, mv.s_max_m, mv.step_m, mv.s0_m) for mv in md.movers] == \
        [(mv.s_min_m, mv.s_max_m, mv.step_m, mv.s0_m) for mv in d.movers]


def test_the_mirrored_route_keeps_its_clearance():
    """The signed distance is symmetric under the mirror, so the route's clearance is the same to 1e-9."""
    for name in ("static", "slalom", "tiny"):
        c = load_course(name)
        m = mirror_course(c)
        a = polyline_clearance(c.geometry, c.route_m, 0.05)[0]
        b = polyline_clearance(m.geometry, m.route_m, 0.05)[0]
        assert a == pytest.approx(b, abs=1e-9) and a >= 0.45


@pytest.mark.parametrize("name", ["static", "dynamic"])
def test_a_mirrored_course_renders_the_mirrored_image(name):
    """Independent truth: the camera sits on the body's x axis, so the mirror world seen from the mirror pose
    is the original frame flipped left-right (movers at mirrored offsets)."""
    c = load_course(name)
    m = mirror_course(c)
    cfg = CameraConfig()
    cam, cam_m = Camera(c.geometry, cfg), Camera(m.geometry, cfg)
    offs = np.array([[0.0, 1.3, 0.0]] * c.geometry.n_movers) if c.movers else None
    offs_m = None if offs is None else offs * np.array([1.0, -1.0, 1.0])
    for pos, yaw in (((3.0, 0.7, 1.5), 0.3), ((18.0, -1.2, 1.1), -0.5), ((36.0, 0.4, 2.0), 0.05)):
        a = cam.render_one(np.array(pos), _rz(yaw), offs)
        b = cam_m.render_one(np.array([pos[0], -pos[1], pos[2]]), _rz(-yaw), offs_m)
        flipped = a.depth_m[..., ::-1]  # (1, H, W): columns reversed
        close = np.isclose(b.depth_m, flipped, atol=1e-4)
        assert close.mean() > 0.995, (pos, close.mean())  # pixels whose ray grazes an edge may differ
        assert np.isclose(b.depth_m, a.depth_m, atol=1e-4).mean() < close.mean()


def test_the_route_follower_flies_the_mirrored_static_course():
    env = make_eval_env(mirror_course(load_course("static")), obs_mode="depth")
    res, _ = evaluate(env, oracle_policy(env), episodes=2, seed=10_000, controller="oracle")
    assert res.success_rate == 1.0 and res.crash_rate == 0.0


# --------------------------------------------------------------------------- training stream


def test_the_stream_flies_the_mixed_courses_mirrored_at_the_given_share():
    cfg = ProcgenEnvConfig(pool_size=2, mix_courses=("static", "dynamic"), mix_prob=0.5, mix_mirror_prob=0.5)
    s = CourseStream(cfg, seed=3)
    draws = [s.draw() for _ in range(2000)]
    fixed = [d for d in draws if d[0] == "fixed"]
    mirrored = [d for d in fixed if d[2:] == (MIRRORED,)]
    assert 0.45 < len(fixed) / len(draws) < 0.55 and 0.45 < len(mirrored) / len(fixed) < 0.55
    assert {d[1] for d in mirrored} == {"static", "dynamic"}
    course = s.course(("fixed", "static", MIRRORED))
    assert course.name == "static" + MIRROR_SUFFIX
    np.testing.assert_array_equal(course.route_m[:, 1], -load_course("static").route_m[:, 1])
    # A checkpoint keeps specs as lists; the mirrored mark survives the round trip.
    assert _spec(list(("fixed", "static", MIRRORED))) == ("fixed", "static", MIRRORED)
    assert _spec(["fixed", "static"]) == ("fixed", "static")


def test_without_mirroring_the_stream_draws_as_before():
    """mix_mirror_prob = 0 makes no extra draw: a stream's sequence is that of a config without the field set."""
    a = CourseStream(ProcgenEnvConfig(pool_size=4, mix_courses=("static",), mix_prob=0.3), seed=1)
    b = CourseStream(ProcgenEnvConfig(pool_size=4, mix_courses=("static",), mix_prob=0.3, mix_mirror_prob=0.0), seed=1)
    c = CourseStream(ProcgenEnvConfig(pool_size=4, mix_courses=("static",), mix_prob=0.3, mix_mirror_prob=0.5), seed=1)
    da, db, dc = ([s.draw() for _ in range(200)] for s in (a, b, c))
    assert da == db and all(d[2:] == () for d in da if d[0] == "fixed")
    assert dc != da and any(d[2:] == (MIRRORED,) for d in dc if d[0] == "fixed")


@pytest.mark.parametrize("kwargs, match", [
    (dict(mix_mirror_prob=0.5), "mix_mirror_prob needs mix_courses"),
    (dict(mix_courses=("static",), mix_prob=0.2, mix_mirror_prob=1.5), "mix_mirror_prob must be a number in"),
])
def test_bad_mirror_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ProcgenEnvConfig(**kwargs)


def test_the_train_cli_trains_on_mirrored_mix_courses(tmp_path, capsys):
    """`--mix-mirror-prob` reaches ProcgenEnvConfig (config.json) and the fast path flies mirrored episodes;
    it is refused where it means nothing, before anything is written."""
    from scannav import runs
    from scannav.cli import main as cli_main

    rd = str(tmp_path)
    args = ["train", "--course", "procgen", "--obs", "depth", "--envs", "2", "--horizon", "16", "--threads", "1",
            "--no-progress", "--total-steps", "64", "--pool", "2", "--runs-dir", rd]
    assert cli_main([*args, "--name", "m", "--mix", "tiny", "--mix-prob", "1.0", "--mix-mirror-prob", "1.0"]) == 0
    cfg = runs.read_run_config(tmp_path / "m")
    assert cfg["procgen"]["mix_mirror_prob"] == 1.0 and cfg["procgen"]["mix_courses"] == ["tiny"]
    state = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "m"))["extra"]["env_state"]
    assert state["specs"] == [["fixed", "tiny", MIRRORED]] * 2  # every sub-env flew tiny's mirror image
    check_stream_option_refused(tmp_path, capsys, "--mix-mirror-prob", "0.5", "m")


def test_a_course_spec_mirrors_fixed_courses_only():
    assert CourseSpec("static, mirrored", course="static", mirrored=True).mirrored
    with pytest.raises(ValueError, match="mirrored applies to a fixed course"):
        CourseSpec("gen", difficulty=0.5, seed_base=2_000_000, mirrored=True)
    with pytest.raises(ValueError, match="mirrored must be a bool"):
        CourseSpec("static", course="static", mirrored=1)
