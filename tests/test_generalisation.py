"""The Generalisation section (issue 14): test-course seeds, noise profiles, the rows flown, the markdown.

Flown once per module with a tiny random-init depth policy and 2 episodes per row (20 episodes, a few
seconds); the section is rendered from those flights with and without a shipped general policy.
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
from scannav.env.noise import NoiseConfig
from scannav.env.procgen_env import STREAM_STRIDE, TEST_SEED_BASE, CourseStream, ProcgenEnvConfig
from scannav.env.scan_env import make_spaces
from scannav.eval import generalisation as G
from scannav.eval.episodes import EpisodeRecord
from scannav.eval.evaluate import eval_env_config, summarize
from scannav.reproduce.report import generalisation as RG
from scannav.reproduce.report.build import SECTIONS, ReportConfig

EPISODES = 2
NET = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)
ISSUE_KINECT = NoiseConfig(enabled=True, disparity_fb_px_m=43.5, depth_dropout_prob=0.05, rgb_noise_std=6,
                           rgb_brightness_jitter=0.2)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _policy(seed: int = 3):
    obs, act = make_spaces(eval_env_config(EnvConfig(obs_mode="depth")))
    return random_init_policy(obs, act, seed=seed, network=NET)


@pytest.fixture(scope="module")
def flown():
    """(rows, env configs seen by make_eval_env): the default specs with EPISODES each, noise off and Kinect."""
    seen = []
    real = G.make_eval_env

    def spy(course, config=None, *a, **k):
        env = real(course, config, *a, **k)
        seen.append((env.course.name, env.cfg))
        return env

    mp = pytest.MonkeyPatch()
    mp.setattr(G, "make_eval_env", spy)
    try:
        rows = G.fly_generalisation(_policy(), G.default_specs(EPISODES), keep_records=EPISODES,
                                    controller="general")
    finally:
        mp.undo()
    return rows, seen


# --------------------------------------------------------------------------- seeds and profiles

def test_test_course_seeds_are_disjoint_from_training():
    specs = G.default_specs(EPISODES)
    gen = [s for s in specs if s.procgen]
    assert [s.difficulty for s in gen] == [0.5, 1.0]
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
    labels = [s.label for s in G.default_specs(EPISODES)]
    assert [(r.spec.label, r.noise) for r in rows] == [(lb, n) for lb in labels for n in ("off", "kinect")]
    for r in rows:
        assert r.result.episodes == EPISODES and r.controller == "general" == r.result.controller
        assert r.noise_config == G.NOISE_PROFILES[r.noise] and r.contact_successes == []
        assert len(r.records) == EPISODES
        for k, e in enumerate(r.result.per_episode):
            assert e["seed"] == k and {"end_route_s_m", "end_route_frac", "end_area", "end_pos_world_m"} <= set(e)
            if r.spec.procgen:
                assert e["course_seed"] == TEST_SEED_BASE + k
                assert e["course_name"] == f"procgen_s{TEST_SEED_BASE + k}_d{r.spec.difficulty:g}"
    # Every env flown started at the course start; the Kinect rows' envs had the issue's noise, the others none.
    assert all(cfg.start.mode == "D" for _, cfg in seen)
    kinect = [cfg.noise for _, cfg in seen if cfg.noise.enabled]
    assert kinect and all(n == ISSUE_KINECT for n in kinect)
    flown_names = {name for name, _ in seen}
    assert {"unknown", "static", "dynamic"} <= flown_names
    assert sum(name.startswith("procgen_s") for name, cfg in seen if cfg.noise.enabled) == 2 * EPISODES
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

def _flights(rows, general: bool):
    def entry(name, zero_shot=True):
        pf = RG.PolicyFlights(name, Path(f"{name}.onnx"), name, zero_shot,
                              [dataclasses.replace(r, controller=name) for r in rows], 1.0)
        return pf
    gen = entry("general") if general else RG.PolicyFlights("general", None)
    return [gen, entry("static"), entry("dynamic")]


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
    table = _table_lines(md)
    assert table[0] == list(RG.DETAIL_HEAD) and len(table[0]) == 12
    body = table[2:]
    assert body[0][:2] == ["general", "not shipped yet (no general.onnx or general.pt in pol)"]
    specialist = [ln for ln in body[1:]]
    assert len(specialist) == 2 * 5 * 2  # 2 policies x 5 course sets x 2 noise profiles
    assert {ln[2] for ln in specialist} == {"off", "kinect"}
    assert [ln[1] for ln in specialist[:10:2]] == ["unknown", "procgen d=0.5", "procgen d=1.0", "static", "dynamic"]
    for ln in specialist:
        assert re.fullmatch(r"\*\*\d+%\*\*", ln[4]) and ln[5] == ln[6] == "-" and ln[11] == "0"
        assert all(re.fullmatch(r"\d+%", c) for c in ln[8:11])
    assert "| Courses | static (off / Kinect) | dynamic (off / Kinect) |" in md
    assert "Not drawn: the general policy is not shipped yet." in md
    assert "none of the" in md and "ground-truth contact" in md
    assert "Where failed episodes ended" in md and "- static / procgen d=0.5 / noise off:" in md
    assert list(tmp_path.iterdir()) == []


def test_section_with_general(flown, tmp_path):
    rows, _ = flown
    md = "\n".join(RG.section_markdown(_flights(rows, general=True), G.default_specs(EPISODES), tmp_path,
                                       tmp_path, SECTIONS[1]))
    body = _table_lines(md)[2:]
    general = [ln for ln in body if ln[0] == "general"]
    assert len(general) == 10 and len(body) == 30
    assert [ln[5] for ln in general if ln[2] == "off"] == [">= 50%", ">= 80%", ">= 60%", ">= 90%", ">= 80%"]
    assert all(ln[5] == ">= 0.9 x off" for ln in general if ln[2] == "kinect")
    assert re.search(r"\d+ of 10 general-policy targets met", md)
    assert "| Courses | general (off / Kinect) | static (off / Kinect) | dynamic (off / Kinect) |" in md
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert links == ["generalisation_general_unknown_top.png",
                     f"generalisation_general_procgen_s{TEST_SEED_BASE}_d0_5_top.png",
                     f"generalisation_general_procgen_s{TEST_SEED_BASE}_d1_top.png"]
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
    assert [pf.name for pf, _ in loaded] == ["general", "static", "dynamic"]
    assert [pf.shipped for pf, _ in loaded] == [False, True, False]
    static = loaded[1][0]
    assert static.path.name == "static.pt" and static.trained_on == "static" and static.zero_shot is True
    assert RG.episodes_to_fly(loaded, G.default_specs(EPISODES)) == 1 * 5 * EPISODES * 2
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
