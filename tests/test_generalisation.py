"""The Generalisation section (issues 14 and 17): test-course seeds, noise profiles, the rows flown, the
waypoint rows of goal-conditioned policies, the markdown.

Flown once per module with a tiny random-init depth policy and 2 episodes per row (20 episodes, a few
seconds), and with a tiny random-init goal-conditioned one (its own waypoint spacing 3 m; 24 episodes); the
section is rendered from those flights with and without a shipped general policy and navigator.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from scannav import runs
from scannav.agent.config import NetworkConfig, TrainConfig
from scannav.agent.inference import random_init_policy
from scannav.agent.networks import ActorCritic
from scannav.agent.obs_spec import describe_observation_space
from scannav.configio import config_to_dict
from scannav.env import rewards as R
from scannav.env.config import EnvConfig
from scannav.env.goal import GoalConfig, route_waypoints
from scannav.env.noise import NoiseConfig
from scannav.env.procgen_env import STREAM_STRIDE, TEST_SEED_BASE, CourseStream, ProcgenEnvConfig
from scannav.env.scan_env import make_spaces
from scannav.eval import generalisation as G
from scannav.eval.episodes import EpisodeRecord
from scannav.eval.evaluate import eval_env_config, summarize
from scannav.reproduce.report import generalisation as RG
from scannav.reproduce.report.build import SECTIONS, ReportConfig

EPISODES = 2
EXAMPLE_NAMES = ["forest", "lturn", "mezzanine", "movers", "pipe", "reverse", "windows"]
"""The hand-written example courses (scannav.world.course_yaml.example_courses), one row each."""
N_EXAMPLES = len(EXAMPLE_NAMES)
EXAMPLE_LABELS = [f"example: {n}.yaml" for n in EXAMPLE_NAMES]
NET = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)
ISSUE_KINECT = NoiseConfig(enabled=True, disparity_fb_px_m=43.5, depth_dropout_prob=0.05, rgb_noise_std=6,
                           rgb_brightness_jitter=0.2)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


OWN_SPACING_M = 3.0
"""The goal policy's own waypoint spacing (unlike the 5 m of the "unknown, 5 m waypoints" row)."""
GOAL_CFG = GoalConfig(waypoint_spacing_m=OWN_SPACING_M, reach_radius_m=1.5, direction_noise_std=0.05)


def _policy(seed: int = 3):
    obs, act = make_spaces(eval_env_config(EnvConfig(obs_mode="depth")))
    return random_init_policy(obs, act, seed=seed, network=NET)


def _goal_policy(seed: int = 4):
    """A random-init goal-conditioned depth policy whose run config carries its own GoalConfig (3 m waypoints)."""
    env_cfg = EnvConfig(obs_mode="depth", goal_obs=True, goal=GOAL_CFG)
    obs, act = make_spaces(eval_env_config(env_cfg))
    pol = random_init_policy(obs, act, seed=seed, network=NET)
    pol.run_config = {"env": config_to_dict(env_cfg)}
    return pol


def _fly_spied(policy, specs, controller, noise=None):
    """(rows, [(course name, env config, default waypoints or None)] of every env make_eval_env built)."""
    seen = []
    real = G.make_eval_env

    def spy(course, config=None, *a, **k):
        env = real(course, config, *a, **k)
        seen.append((env.course.name, env.cfg, None if env.task.tracker is None else
                     (env.task.default_waypoints_m.copy(), np.asarray(env.course.route_m),
                      np.asarray(env.course.goal.region.center_m))))
        return env

    mp = pytest.MonkeyPatch()
    mp.setattr(G, "make_eval_env", spy)
    try:
        rows = G.fly_generalisation(policy, specs, noise, keep_records=EPISODES, controller=controller)
    finally:
        mp.undo()
    return rows, seen


@pytest.fixture(scope="module")
def flown():
    """(rows, envs seen by make_eval_env): the default specs with EPISODES each, noise off and Kinect."""
    return _fly_spied(_policy(), G.default_specs(EPISODES), "general")


@pytest.fixture(scope="module")
def flown_nav():
    """The same for the goal-conditioned policy (it flies the waypoint rows instead of the plain unknown one)."""
    return _fly_spied(_goal_policy(), G.default_specs(EPISODES), "navigator")


# --------------------------------------------------------------------------- seeds and profiles

def test_test_course_seeds_are_disjoint_from_training():
    specs = G.default_specs(EPISODES)
    gen = [s for s in specs if s.procgen]
    assert [(s.difficulty, s.hall, s.repainted) for s in gen] == [(0.5, False, False), (1.0, False, False),
                                                                   (0.5, True, False), (0.5, False, True)]
    train = G.training_seed_range()
    assert train.stop == TEST_SEED_BASE  # every stream ProcgenEnvConfig allows stays below the test seeds
    for s in gen:
        seeds = s.course_seeds()
        assert seeds == list(range(TEST_SEED_BASE, TEST_SEED_BASE + EPISODES))
        assert min(seeds) >= TEST_SEED_BASE and not set(seeds) & set(train)
    # What a real training stream draws, from the highest stream seed ProcgenEnvConfig accepts.
    top = TEST_SEED_BASE // STREAM_STRIDE - 1
    stream = CourseStream(ProcgenEnvConfig(seed=top, pool_size=8))
    assert all(spec[1] < TEST_SEED_BASE for spec in stream.pool)
    with pytest.raises(ValueError):
        ProcgenEnvConfig(seed=top + 1)
    with pytest.raises(ValueError, match="TEST_SEED_BASE"):
        G.CourseSpec("leak", difficulty=0.5, seed_base=TEST_SEED_BASE - 1)
    with pytest.raises(ValueError, match="exactly one"):
        G.CourseSpec("both", course="static", difficulty=0.5)
    with pytest.raises(ValueError, match="episodes"):
        G.CourseSpec("none", course="static", episodes=0)


def test_kinect_profile_is_the_issues():
    assert G.KINECT_NOISE == ISSUE_KINECT
    assert list(G.NOISE_PROFILES) == ["off", "kinect"] and not G.NOISE_PROFILES["off"].enabled
    cfg = G.generalisation_env_config(_policy(), G.KINECT_NOISE)
    assert cfg.noise == ISSUE_KINECT and cfg.start.mode == "D" and cfg.obs_mode == "depth"


# --------------------------------------------------------------------------- flying

def test_rows_flown(flown):
    rows, seen = flown
    labels = [s.label for s in G.default_specs(EPISODES) if not s.needs_goal]
    assert labels == ["unknown", "procgen d=0.5", "procgen d=1.0", "procgen hall d=0.5", "static", "dynamic",
                      "static, mirrored", "dynamic, mirrored", "procgen d=0.5, repainted",
                      "static, repainted"] + EXAMPLE_LABELS
    assert [(r.spec.label, r.noise) for r in rows] == [(lb, n) for lb in labels for n in ("off", "kinect")]
    for r in rows:
        # The example rows fly a fifth of the episodes, at least one.
        want = 1 if r.spec.label.startswith(G.EXAMPLE_LABEL) else EPISODES
        assert r.result.episodes == want and r.controller == "general" == r.result.controller
        assert r.noise_config == G.NOISE_PROFILES[r.noise] and r.contact_successes == []
        assert len(r.records) == want
        for k, e in enumerate(r.result.per_episode):
            assert e["seed"] == k and {"end_route_s_m", "end_route_frac", "end_area", "end_pos_world_m"} <= set(e)
            if r.spec.procgen:
                assert e["course_seed"] == TEST_SEED_BASE + k
                hall = "_hall" if r.spec.hall else ""
                paint = f"_recolor{TEST_SEED_BASE + k}" if r.spec.repainted else ""
                assert e["course_name"] == f"procgen_s{TEST_SEED_BASE + k}_d{r.spec.difficulty:g}{hall}{paint}"
    # Every env flown started at the course start; the Kinect rows' envs had the issue's noise, the others none.
    assert all(cfg.start.mode == "D" and not cfg.goal_obs for _, cfg, _ in seen)
    kinect = [cfg.noise for _, cfg, _ in seen if cfg.noise.enabled]
    assert kinect and all(n == ISSUE_KINECT for n in kinect)
    flown_names = {name for name, _, _ in seen}
    assert {"unknown", "static", "dynamic"} | {f"example_{n}" for n in EXAMPLE_NAMES} <= flown_names
    assert sum(name.startswith("procgen_s") for name, cfg, _ in seen if cfg.noise.enabled) == 4 * EPISODES
    # The repainted static row builds one env per episode, each in its own palette.
    assert {f"static_recolor{k}" for k in range(EPISODES)} <= flown_names
    assert all("waypoint_count" not in e for r in rows for e in r.result.per_episode)
    # The noise changed what the policy saw: the paths differ.
    off, kin = rows[0].records[0].path_world_m, rows[1].records[0].path_world_m
    assert off.shape != kin.shape or not np.allclose(off, kin)


def _result(ends: list[tuple[bool, str, float]], procgen: bool):
    """A summarised result whose episodes (success, end area, end route fraction) ended where given."""
    recs = [EpisodeRecord(np.zeros((2, 3)), np.zeros(2), {t: 0.0 for t in R.TERMS}, 0.0, 10, ok, not ok, False,
                          False, 1.0, 2.5 if ok else None) for ok, _, _ in ends]
    res = summarize("x", "general", recs)
    for k, (e, (_, area, frac)) in enumerate(zip(res.per_episode, ends)):
        e.update(end_area=area, end_route_frac=frac, end_route_s_m=10 * frac)
        if procgen:
            e["course_seed"] = TEST_SEED_BASE + k
    return res


def test_failure_ends():
    ends = [(False, "area2_pipe", 0.2), (False, "area5_pipe", 0.6), (False, "area1_nets", 0.1), (True, "g", 1.0)]
    assert G.failure_ends(_result(ends, procgen=True)) == "pipe: 2, nets: 1; mean 30% of the route flown"
    assert G.failure_ends(_result(ends, procgen=False)) == ("s 0-2 m (area1_nets): 1, s 2-4 m (area2_pipe): 1, "
                                                           "s 6-8 m (area5_pipe): 1")
    assert G.failure_ends(_result([(True, "g", 1.0)], procgen=True)) == ""
    assert G.module_of("area10_goal") == "goal" and G.module_of("upper_floor") == "upper_floor"


# --------------------------------------------------------------------------- the section

def _flights(rows, general: bool, nav_rows=None):
    """The section's entries: general (from ``rows`` or not shipped), navigator (from ``nav_rows`` or not
    shipped), static and dynamic (from ``rows``)."""
    def entry(name, rows, goal=False, zero_shot=True):
        return RG.PolicyFlights(name, Path(f"{name}.onnx"), name, zero_shot,
                                [dataclasses.replace(r, controller=name) for r in rows], 1.0, goal_input=goal)
    gen = entry("general", rows) if general else RG.PolicyFlights("general", None)
    nav = entry("navigator", nav_rows, goal=True) if nav_rows is not None else RG.PolicyFlights("navigator", None)
    return [gen, nav, entry("static", rows), entry("dynamic", rows)]


def _table_lines(md: str) -> list[list[str]]:
    start = md.index("| " + " | ".join(RG.DETAIL_HEAD) + " |")
    block = md[start:md.index("\n\n", start)].splitlines()
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in block]


def test_section_without_general(flown, tmp_path):
    rows, _ = flown
    md = "\n".join(RG.section_markdown(_flights(rows, general=False), G.default_specs(EPISODES), tmp_path,
                                       tmp_path, SECTIONS[1], "pol"))
    assert md.startswith("## 2. Generalisation\n")
    assert "- general: **not shipped yet** (no `general.onnx` or `general.pt` in `pol`)" in md
    assert "- navigator: **not shipped yet** (no `navigator.onnx` or `navigator.pt` in `pol`)" in md
    table = _table_lines(md)
    assert table[0] == list(RG.DETAIL_HEAD) and len(table[0]) == 12
    body = table[2:]
    assert body[0][:2] == ["general", "not shipped yet (no general.onnx or general.pt in pol)"]
    assert body[1][:2] == ["navigator", "not shipped yet (no navigator.onnx or navigator.pt in pol)"]
    specialist = [ln for ln in body[2:]]
    assert len(specialist) == 2 * (10 + N_EXAMPLES) * 2  # 2 policies x (10 course sets + examples) x 2 noise profiles
    assert {ln[2] for ln in specialist} == {"off", "kinect"}
    assert [ln[1] for ln in specialist[:20:2]] == ["unknown", "procgen d=0.5", "procgen d=1.0", "procgen hall d=0.5",
                                                   "static", "dynamic", "static, mirrored", "dynamic, mirrored",
                                                   "procgen d=0.5, repainted", "static, repainted"]
    for ln in specialist:
        assert re.fullmatch(r"\*\*\d+%\*\*", ln[4]) and ln[5] == ln[6] == "-" and ln[11] == "0"
        assert all(re.fullmatch(r"\d+%", c) for c in ln[8:11])
    assert "| Courses | static (off / Kinect) | dynamic (off / Kinect) |" in md
    assert "Not drawn: the general policy is not shipped yet." in md
    assert "Not drawn: the navigator is not shipped yet." in md and "navigator targets met" not in md
    # The waypoint rows are described, but nobody flew them: no summary line for them.
    assert f"- {G.UNKNOWN_WAYPOINTS}: {EPISODES} episodes on the `unknown` course" in md
    assert f"- static, mirrored: {EPISODES} episodes on the mirror image (y -> -y) of the `static` course" in md
    assert (f"- static, repainted: {EPISODES} episodes on the `static` course (seeds 0..{EPISODES - 1}), each "
            "episode's course repainted from a random palette of 1-4 colours") in md
    assert f"| {G.UNKNOWN_WAYPOINTS} |" not in md
    assert "none of the" in md and "ground-truth contact" in md
    assert "Where failed episodes ended" in md and "- static / procgen d=0.5 / noise off:" in md
    assert list(tmp_path.iterdir()) == []


def test_section_with_general(flown, tmp_path):
    rows, _ = flown
    md = "\n".join(RG.section_markdown(_flights(rows, general=True), G.default_specs(EPISODES), tmp_path,
                                       tmp_path, SECTIONS[1]))
    body = _table_lines(md)[2:]
    general = [ln for ln in body if ln[0] == "general"]
    assert len(general) == 2 * (10 + N_EXAMPLES) and len(body) == 3 * 2 * (10 + N_EXAMPLES) + 1  # + the navigator's
    # The one-hall, mirrored, repainted and example rows have no target (issue 14 sets none for them).
    assert [ln[5] for ln in general if ln[2] == "off"] == [">= 50%", ">= 80%", ">= 60%", "-", ">= 90%", ">= 80%",
                                                           "-", "-", "-", "-"] + ["-"] * N_EXAMPLES
    assert [ln[5] for ln in general if ln[2] == "kinect"] == [">= 0.9 x off"] * 3 + ["-"] + \
        [">= 0.9 x off"] * 2 + ["-"] * 4 + ["-"] * N_EXAMPLES
    assert re.search(r"\d+ of 10 general-policy targets met", md)
    assert "| Courses | general (off / Kinect) | static (off / Kinect) | dynamic (off / Kinect) |" in md
    assert "- general: flown from `general.onnx`; trained on general (unknown is zero-shot); goal-blind;" in md
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert links == ["generalisation_general_unknown_top.png",
                     f"generalisation_general_procgen_s{TEST_SEED_BASE}_d0_5_top.png",
                     f"generalisation_general_procgen_s{TEST_SEED_BASE}_d1_top.png",
                     f"generalisation_general_procgen_s{TEST_SEED_BASE}_d0_5_hall_top.png"]
    assert all((tmp_path / p).stat().st_size > 1000 for p in links)


def test_loading_lists_a_missing_general(tmp_path):
    env_cfg = EnvConfig(obs_mode="depth")
    obs_space, act_space = make_spaces(eval_env_config(env_cfg))
    model = ActorCritic(obs_space, act_space, NET)
    runs.save_checkpoint(tmp_path / "static.pt", {
        "train_config": TrainConfig(network=NET, torch_threads=1).to_dict(),
        "run_config": {"course": "static", "env": config_to_dict(env_cfg),
                       "observation_space": describe_observation_space(obs_space)},
        "model": model.state_dict(), "optimizer": {}, "kl_beta": 1.0,
        "counters": {"update": 1, "global_step": 10, "episodes": 1}, "rng": {}, "rollout": {}, "extra": {}})
    loaded = RG.load_section_policies(tmp_path)
    assert [pf.name for pf, _ in loaded] == ["general", "navigator", "static", "dynamic"]
    assert [pf.shipped for pf, _ in loaded] == [False, False, True, False]
    static = loaded[2][0]
    assert static.path.name == "static.pt" and static.trained_on == "static" and static.zero_shot is True
    assert static.goal_input is False and loaded[1][0].goal_input is None
    # The goal-blind static policy flies 8 of the 10 rows (not the two waypoint rows) and the example rows, one
    # episode each at EPISODES = 2.
    assert RG.episodes_to_fly(loaded, G.default_specs(EPISODES)) == 1 * (10 * EPISODES + N_EXAMPLES) * 2
    assert RG.episodes_to_fly(loaded + [(RG.PolicyFlights("navigator", Path("n.pt")), _goal_policy())],
                              G.default_specs(EPISODES)) == ((10 + 11) * EPISODES + 2 * N_EXAMPLES) * 2
    # The .onnx is preferred where both are shipped (the held-out courses are flown with the .onnx).
    (tmp_path / "static.onnx").write_bytes(b"")
    assert RG.policy_file("static", tmp_path).name == "static.onnx" and RG.policy_file("general", tmp_path) is None
    with pytest.raises(ValueError, match="generalisation_episodes"):
        ReportConfig(generalisation_episodes=0)


def test_training_courses_of_a_procgen_run():
    pol = _policy()
    pol.run_config = {"course": "procgen", "procgen": {"seed": 2, "mix_courses": ["static", "dynamic"],
                                                      "mix_prob": 0.2}}
    t = G.training_courses(pol)
    assert t["generator_seeds"] == range(200_000, 300_000) and t["mix"] == ("static", "dynamic")
    assert G.seen_in_training(pol, "static") and not G.seen_in_training(pol, "unknown")
    assert RG.trained_on_words(pol) == "generated courses (generator seeds 200000..299999) + static, dynamic"
    pol.run_config = {}
    assert G.seen_in_training(pol, "unknown") is None and RG.trained_on_words(pol) == "an unrecorded course"


# --------------------------------------------------------------------------- goal-conditioned rows (issue 17)

def test_waypoint_specs_are_validated():
    specs = {s.label: s for s in G.default_specs(EPISODES)}
    assert list(specs) == ["unknown", "unknown, 5 m waypoints", "unknown, final goal only", "procgen d=0.5",
                           "procgen d=1.0", "procgen hall d=0.5", "static", "dynamic", "static, mirrored",
                           "dynamic, mirrored", "procgen d=0.5, repainted", "static, repainted"] + EXAMPLE_LABELS
    assert [s.mirrored for s in specs.values()] == [False] * 8 + [True] * 2 + [False] * (2 + N_EXAMPLES)
    assert [s.hall for s in specs.values()] == [False] * 5 + [True] + [False] * (6 + N_EXAMPLES)
    assert [s.repainted for s in specs.values()] == [False] * 10 + [True] * 2 + [False] * N_EXAMPLES
    wp, final, plain = specs[G.UNKNOWN_WAYPOINTS], specs[G.UNKNOWN_FINAL_GOAL], specs["unknown"]
    assert wp.waypoint_spacing_m == 5.0 and wp.spacing_m() == 5.0 and wp.needs_goal and wp.course == "unknown"
    assert final.final_goal_only and final.spacing_m() == G.FINAL_GOAL_ONLY_SPACING_M and final.needs_goal
    assert [(s.flown_by(True), s.flown_by(False)) for s in (plain, wp, final, specs["static"])] == \
        [(False, True), (True, False), (True, False), (True, True)]
    assert specs["static"].spacing_m() is None and not specs["static"].sets_waypoints
    assert G.CourseSpec("g", course="static", goal_input=True).needs_goal  # goal-only, own spacing
    assert wp.with_episodes(7).waypoint_spacing_m == 5.0 and final.with_episodes(7).final_goal_only
    G.CourseSpec("procgen, 2 m waypoints", difficulty=0.5, waypoint_spacing_m=2)  # an int is fine
    for bad in (0.0, -5.0, float("nan"), float("inf"), True, "5"):
        with pytest.raises(ValueError, match="waypoint_spacing_m must be a finite number > 0"):
            G.CourseSpec("bad", course="unknown", waypoint_spacing_m=bad)
    with pytest.raises(ValueError, match="at most one of waypoint_spacing_m and final_goal_only"):
        G.CourseSpec("both", course="unknown", waypoint_spacing_m=5.0, final_goal_only=True)
    with pytest.raises(ValueError, match="need a goal input, but goal_input is False"):
        G.CourseSpec("blind", course="unknown", final_goal_only=True, goal_input=False)
    with pytest.raises(ValueError, match="final_goal_only must be a bool"):
        G.CourseSpec("x", course="unknown", final_goal_only=1)
    with pytest.raises(ValueError, match="goal_input must be None, True or False"):
        G.CourseSpec("x", course="unknown", goal_input="yes")
    with pytest.raises(ValueError, match="label must be a non-empty string"):
        G.CourseSpec(" ", course="unknown")
    with pytest.raises(ValueError, match="labels must be unique"):
        G.fly_generalisation(_policy(), [plain, plain])


def test_goal_blind_policy_skips_the_waypoint_rows():
    blind = _policy()
    specs = G.default_specs(EPISODES)
    assert not G.has_goal_input(blind) and G.has_goal_input(_goal_policy())
    assert [s.label for s in G.specs_for(blind, specs)] == ["unknown", "procgen d=0.5", "procgen d=1.0",
                                                           "procgen hall d=0.5", "static", "dynamic",
                                                           "static, mirrored", "dynamic, mirrored",
                                                           "procgen d=0.5, repainted", "static, repainted"] + EXAMPLE_LABELS
    assert [s.label for s in G.specs_for(_goal_policy(), specs)] == [s.label for s in specs[1:]]
    goal_rows = [s for s in specs if s.needs_goal]
    with pytest.raises(ValueError, match="flies none of the specs"):
        G.fly_generalisation(blind, goal_rows)
    with pytest.raises(ValueError, match="goal-conditioned policies only; 'untrained' has no goal input"):
        G.fly_spec(blind, goal_rows[0], "off", G.NOISE_OFF)


def test_goal_policy_flies_the_waypoint_rows(flown_nav):
    rows, seen = flown_nav
    labels = [s.label for s in G.default_specs(EPISODES)][1:]  # all but the goal-blind "unknown"
    assert [(r.spec.label, r.noise) for r in rows] == [(lb, n) for lb in labels for n in ("off", "kinect")]
    for r in rows:
        want = 1 if r.spec.label in EXAMPLE_LABELS else EPISODES
        assert r.result.episodes == want and r.controller == "navigator" and r.contact_successes == []
        for e in r.result.per_episode:
            assert 1 <= e["waypoint_count"] and 0 <= e["waypoints_reached"] <= e["waypoint_count"]
    # Every env had the goal input with the policy's own reach radius and goal noise, and the Kinect rows'
    # camera noise; only the spacing changes per row.
    assert all(cfg.goal_obs and cfg.start.mode == "D" for _, cfg, _ in seen)
    assert {dataclasses.replace(cfg.goal, waypoint_spacing_m=1.0) for _, cfg, _ in seen} == \
        {dataclasses.replace(GOAL_CFG, waypoint_spacing_m=1.0)}
    assert {cfg.noise for _, cfg, _ in seen if cfg.noise.enabled} == {ISSUE_KINECT}
    unknown = [(cfg, wp) for name, cfg, wp in seen if name == "unknown"]
    spacings = sorted({cfg.goal.waypoint_spacing_m for cfg, _ in unknown})
    assert spacings == [5.0, G.FINAL_GOAL_ONLY_SPACING_M]
    for cfg, (waypoints, route, centre) in unknown:
        if cfg.goal.waypoint_spacing_m == 5.0:  # the route every 5 m, ending at the goal centre
            expected = route_waypoints(route, 5.0, centre)[0]
            assert len(waypoints) > 3 and np.allclose(waypoints, expected)
            assert np.allclose(np.linalg.norm(np.diff(waypoints[:3], axis=0), axis=1), 5.0, atol=1.0)
        else:  # the goal centre alone
            assert waypoints.shape == (1, 3) and np.allclose(waypoints[0], centre)
    # The rows without a spacing of their own flew the policy's 3 m.
    others = {cfg.goal.waypoint_spacing_m for name, cfg, _ in seen if name != "unknown"}
    assert others == {OWN_SPACING_M}
    by = {(r.spec.label, r.noise): r for r in rows}
    n5 = len(route_waypoints(unknown[0][1][1], 5.0)[0])
    assert all(e["waypoint_count"] == n5 for e in by[(G.UNKNOWN_WAYPOINTS, "off")].result.per_episode)
    assert all(e["waypoint_count"] == 1 for e in by[(G.UNKNOWN_FINAL_GOAL, "kinect")].result.per_episode)


def test_a_row_spacing_replaces_a_policys_spacing_range():
    """A policy trained on randomised spacings flies a row's fixed spacing, and its own range elsewhere."""
    import dataclasses

    pol = _goal_policy()
    ranged = EnvConfig(obs_mode="depth", goal_obs=True,
                       goal=dataclasses.replace(GOAL_CFG, waypoint_spacing_m=2.0, waypoint_spacing_max_m=5.0))
    pol.run_config = {"env": config_to_dict(ranged)}
    spec = next(s for s in G.default_specs(1) if s.label == G.UNKNOWN_WAYPOINTS)
    cfg = G.generalisation_env_config(pol, G.NOISE_OFF, spec=spec)
    assert (cfg.goal.waypoint_spacing_m, cfg.goal.waypoint_spacing_max_m) == (5.0, None)
    own = G.generalisation_env_config(pol, G.NOISE_OFF)
    assert (own.goal.waypoint_spacing_m, own.goal.waypoint_spacing_max_m) == (2.0, 5.0)


def test_waypoints_advance_along_a_row():
    """The 5 m row's env advances its target as the drone passes its waypoints (a drone put onto them)."""
    spec = next(s for s in G.default_specs(1) if s.label == G.UNKNOWN_WAYPOINTS)
    cfg = G.generalisation_env_config(_goal_policy(), G.NOISE_OFF, spec=spec)
    env = G.make_eval_env("unknown", cfg)
    try:
        _, info = env.reset(seed=0)
        assert info["waypoint_index"] == 0 and np.allclose(info["target_world_m"], env.task.default_waypoints_m[0])
        assert env.task.tracker.reach_radius_m == GOAL_CFG.reach_radius_m  # the policy's own radius
        for k in (0, 1):
            env.task.tracker.update(env.task.default_waypoints_m[k][None])  # the drone on waypoint k
            assert int(env.task.tracker.index[0]) == k + 1
        # 5 m apart (the 1.5 m radius reaches only the current target)
        assert 4.0 < np.linalg.norm(env.task.default_waypoints_m[2] - env.task.default_waypoints_m[1]) <= 5.0
    finally:
        env.close()


def test_section_with_navigator(flown, flown_nav, tmp_path):
    rows, _ = flown
    nav_rows, _ = flown_nav
    md = "\n".join(RG.section_markdown(_flights(rows, general=False, nav_rows=nav_rows), G.default_specs(EPISODES),
                                       tmp_path, tmp_path, SECTIONS[1]))
    assert "- navigator: flown from `navigator.onnx`; trained on navigator (unknown is zero-shot); " \
           "goal-conditioned;" in md
    assert (f"- {G.UNKNOWN_WAYPOINTS}: {EPISODES} episodes on the `unknown` course (seeds 0..{EPISODES - 1}); "
            "goal-conditioned policies only, waypoints every 5 m of the route ending at the goal centre") in md
    assert f"- {G.UNKNOWN_FINAL_GOAL}: {EPISODES} episodes on the `unknown` course" in md
    body = _table_lines(md)[2:]
    nav = [ln for ln in body if ln[0] == "navigator"]
    assert [(ln[1], ln[2]) for ln in nav] == [(s.label, n) for s in G.default_specs(EPISODES)[1:]
                                              for n in ("off", "kinect")]
    assert [ln[5] for ln in nav if ln[2] == "off"] == [">= 90%", "-", ">= 95%", ">= 85%", "-", ">= 95%", ">= 90%",
                                                       "-", "-", "-", "-"] + ["-"] * N_EXAMPLES
    assert all(ln[5] == ln[6] == "-" for ln in nav if ln[2] == "kinect")
    assert all(ln[6] in ("met", "not met") for ln in nav if ln[2] == "off" and ln[5] != "-")
    assert re.search(r"\d+ of 5 navigator targets met \(issue 17", md)
    assert "general-policy targets met" not in md
    # Summary: the goal-blind specialists read "n/a" on the waypoint rows, the navigator "-" on plain unknown.
    summary = {ln.split(" | ")[0].lstrip("| "): ln for ln in md.splitlines() if ln.startswith("| unknown")}
    assert summary["unknown"].startswith("| unknown | - | ")  # navigator column first (general not shipped)
    for label in (G.UNKNOWN_WAYPOINTS, G.UNKNOWN_FINAL_GOAL):
        cells = [c.strip() for c in summary[label].strip("|").split("|")]
        assert re.fullmatch(r"\d+% / \d+%", cells[1]) and cells[2:] == [RG.NO_GOAL, RG.NO_GOAL]
    assert f"- navigator / {G.UNKNOWN_FINAL_GOAL} / noise off:" in md or \
        all(e["success"] for e in nav_rows[2].result.per_episode)
    assert "### Trajectories of the navigator" in md and "Not drawn: the general policy is not shipped yet." in md
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert links == ["generalisation_navigator_unknown_5_m_waypoints_top.png",
                     "generalisation_navigator_unknown_final_goal_only_top.png",
                     f"generalisation_navigator_procgen_s{TEST_SEED_BASE}_d0_5_top.png",
                     f"generalisation_navigator_procgen_s{TEST_SEED_BASE}_d1_top.png",
                     f"generalisation_navigator_procgen_s{TEST_SEED_BASE}_d0_5_hall_top.png"]
    assert all((tmp_path / p).stat().st_size > 1000 for p in links)
    assert re.search(r"unknown, final goal only, episode seed \d: \w+ after \d+ steps, [\d.]+ m flown, "
                     r"[01] of 1 waypoints reached", md)
