"""Labels in front of movers (`mover_zone_m`, `scannav train --imitate-mover-zone M`): the swept boxes by closed
form, the weights and labels inside and outside the zone whatever the policy does, the counts the trainer logs,
and the config and CLI with their refusals."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from scannav import runs
from scannav.agent.config import PPOConfig
from scannav.agent.teacher import RouteTeacher, box_distance_m, mover_sweep_boxes_m
from scannav.cli import main
from scannav.config import WorldConfig
from scannav.env.config import EnvConfig
from scannav.env.procgen_env import ProcgenVectorEnv
from scannav.env.procgen_stream import ProcgenEnvConfig
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.eval.scripted import MoverAwareFollower
from scannav.world.course_yaml import load_course

HOVER = np.array([-1.0, 0.0, 0.0])  # gas -1: the minimum forward step, 0 m (WorldConfig().flight)

# A 12 m x 9 m hall: one 0.2 m x 4.5 m x 4 m wall across x = 6 sliding along y over [-2.25, 2.25] (0.5 m per
# action), and a 1 m net 7 m long across x = 9.5 rising and falling over [0, 2].
TWO_MOVERS = textwrap.dedent("""\
    name: two_movers
    bounds: {lo: [0.0, -4.5, 0.0], hi: [12.0, 4.5, 4.0]}
    elements:
      - {type: floor}
      - {type: boundary_walls}
      - {type: box, name: slider, center: [6.0, 0.0, 2.0], size: [0.2, 4.5, 4.0]}
      - {type: net, name: lift, center: [9.5, 0.0], length: 7.0, height: 1.0, yaw_deg: 90}
      - {type: sign, center: [11.95, 0.0, 1.5], width: 1.2, height: 1.0}
    movers:
      - {name: slider, elements: [slider], axis: [0, 1, 0], limits: [-2.25, 2.25], step: 0.5, s0: -2.25}
      - {name: lift, elements: [lift], axis: [0, 0, 1], limits: [0.0, 2.0], step: 0.2, s0: 2.0}
    areas:
      - {name: a1, lo: [0.0, -4.5, 0.0], hi: [12.0, 4.5, 4.0]}
    start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
    goal: {lo: [10.6, -0.8, 0.9], hi: [11.5, 0.8, 2.1]}
    route:
      - [1.0, 0.0, 1.5]
      - [3.0, 2.2, 1.5]
      - [8.0, 2.2, 1.5]
      - [9.0, 0.0, 1.4]
      - [11.0, 0.0, 1.4]
    """)


@pytest.fixture
def two_movers(tmp_path):
    path = tmp_path / "two_movers.yaml"
    path.write_text(TWO_MOVERS)
    return str(path)


def test_swept_boxes_and_distances_by_closed_form(two_movers):
    """The wall's box is x 5.9..6.1, z 0..4 and y -2.25 - 2.25 .. 2.25 + 2.25; the net's x 9.5 +- 0.02 (its
    strands are 0.04 m), y -3.5..3.5, z 0..1 + 2 (its travel)."""
    lo, hi = mover_sweep_boxes_m(load_course(two_movers))
    np.testing.assert_allclose(lo[0], [5.9, -4.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi[0], [6.1, 4.5, 4.0], atol=1e-9)
    np.testing.assert_allclose(lo[1], [9.48, -3.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi[1], [9.52, 3.5, 3.0], atol=1e-9)
    assert box_distance_m(lo, hi, np.array([3.9, 2.2, 1.5])) == pytest.approx(2.0)       # 2 m before the wall
    assert box_distance_m(lo, hi, np.array([6.0, 0.0, 1.5])) == 0.0                       # inside its sweep
    assert box_distance_m(lo, hi, np.array([9.5, 0.0, 3.4])) == pytest.approx(0.4)       # above the net's top
    assert box_distance_m(lo, hi, np.array([8.0, 4.0, 1.5])) == pytest.approx(math.hypot(1.48, 0.5))  # net corner
    assert box_distance_m(lo[:0], hi[:0], np.zeros(3)) == math.inf                        # no movers
    assert mover_sweep_boxes_m(load_course("static"))[0].shape == (0, 3)


def test_zone_labels_count_whatever_the_policy_does_and_are_the_mover_aware_followers(two_movers):
    """Four drones, all hovering (a safe action everywhere here): 1 m and 2.4 m before the wall's sweep, 4 m
    before it and 1 m past the net. With a 2.5 m zone the first two and the last get weight 1 and the mover-aware
    follower's action as their label; the third is outside and safe: weight 0. Without the zone all four are 0."""
    envs = ScanNavVectorEnv(two_movers, num_envs=4, config=EnvConfig(obs_mode="depth"))
    zone = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", mover_zone_m=2.5)
    plain = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe")
    envs.reset(seed=0)
    w = envs.task.world
    w.mover_s_m[:] = [2.25, 0.0]  # the wall over y 0..4.5, the net at the floor: the route's crossings closed
    w.mover_dir[:] = [-1.0, 1.0]
    w.pos_world_m[:] = [[4.9, 2.2, 1.5], [3.5, 2.2, 1.5], [1.9, 2.2, 1.5], [10.52, 0.0, 1.4]]
    w.yaw_rad[:] = 0.0
    a = np.tile(HOVER, (4, 1)).astype(np.float32)
    labels, weights = zone(a)
    assert weights.tolist() == [1.0, 1.0, 0.0, 1.0]
    for i in (0, 1, 3):
        f = MoverAwareFollower(envs.course, w, WorldConfig().flight, index=i)
        np.testing.assert_allclose(labels[i], f.act_pose(w.pos_world_m[i].copy(), 0.0), atol=1e-6)
    # 1 m before the closed wall, the follower waits (gas -1, no climb): the plan the zone teaches.
    np.testing.assert_allclose(labels[0], [-1.0, 0.0, 0.0], atol=1e-6)
    assert zone.take_counts() == {"labels": 4, "unsafe": 0, "stalled": 0, "mover_zone": 3}
    assert plain(a)[1].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert plain.take_counts()["mover_zone"] == 0


def test_zone_on_a_procgen_vector_env_uses_each_sub_env_s_course():
    """Sub-envs of a ProcgenVectorEnv fly their own courses: the zone is judged against each one's movers
    (a generated course of mover modules only has movers, one without none: never labelled for the zone)."""
    from scannav.world.procgen import ProcgenConfig

    envs = ProcgenVectorEnv(2, EnvConfig(obs_mode="depth"),
                            ProcgenEnvConfig(pool_size=2, generator=ProcgenConfig(modules=("movers",))))
    envs.reset(seed=0)
    teacher = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", mover_zone_m=1e6)
    _, weights = teacher(np.tile(HOVER, (2, 1)).astype(np.float32))
    assert weights.tolist() == [1.0, 1.0]  # every state is within 1e6 m of a mover
    envs2 = ProcgenVectorEnv(2, EnvConfig(obs_mode="depth"),
                             ProcgenEnvConfig(pool_size=2, generator=ProcgenConfig(modules=("trees",))))
    envs2.reset(seed=0)
    teacher2 = RouteTeacher(envs2, only_when_unsafe=True, label="nearest_safe", mover_zone_m=1e6)
    teacher2(np.tile(HOVER, (2, 1)).astype(np.float32))
    assert teacher2.take_counts()["mover_zone"] == 0


def test_config_and_teacher_refuse_bad_zones():
    for bad in (-1.0, math.nan, math.inf, True):
        with pytest.raises(ValueError, match="imitation_mover_zone_m must be a finite distance"):
            PPOConfig(imitation_coef=1.0, imitation_only_unsafe=True, imitation_mover_zone_m=bad)
    with pytest.raises(ValueError, match="imitation_mover_zone_m adds labels in front of movers"):
        PPOConfig(imitation_coef=1.0, imitation_mover_zone_m=2.0)
    assert PPOConfig().imitation_mover_zone_m == 0.0
    envs = ScanNavVectorEnv("tiny", num_envs=1, config=EnvConfig(obs_mode="depth"))
    with pytest.raises(ValueError, match="mover_zone_m > 0\\) adds labels"):
        RouteTeacher(envs, mover_zone_m=1.0)
    with pytest.raises(ValueError, match="mover_zone_m must be a finite distance"):
        RouteTeacher(envs, only_when_unsafe=True, mover_zone_m=-0.5)


def test_trainer_logs_the_zone_share():
    """With a zone wider than the course every label counts for it (share 1); with none, no label does."""
    from scannav.agent.config import NetworkConfig, TrainConfig
    from scannav.agent.trainer import Trainer

    small = NetworkConfig(conv1_channels=8, conv2_channels=8, hidden_units=32)
    shares = []
    for zone in (1e6, 0.0):
        envs = ScanNavVectorEnv("dynamic", num_envs=2, config=EnvConfig(obs_mode="depth"))
        ppo = PPOConfig(horizon_steps=32, imitation_coef=1.0, imitation_only_unsafe=True,
                        imitation_label="nearest_safe", imitation_mover_zone_m=zone)
        seen: list = []
        Trainer(envs, TrainConfig(total_env_steps=64, network=small, ppo=ppo, torch_threads=1)).train(
            num_updates=1, callback=seen.append)
        shares.append(seen[0]["charts/teacher_mover_zone_share"])
    assert shares == [1.0, 0.0]


ARGS = ["--course", "dynamic", "--obs", "depth", "--envs", "2", "--horizon", "32", "--threads", "1",
        "--no-progress", "--total-steps", "64"]


def _assert_refused(rd: str, capsys, cases) -> None:
    """Each (argv, message): `scannav train` (fresh on ARGS, or --resume) exits 2 and says the message."""
    for argv, msg in cases:
        full = ["--total-steps", "128", "--no-progress", *argv] if "--resume" in argv else [*ARGS, *argv]
        assert main(["train", *full, "--runs-dir", rd]) == 2, argv
        assert msg in capsys.readouterr().err, argv


def test_cli_flag_reaches_the_run_is_logged_and_bad_uses_are_refused(tmp_path, capsys):
    rd = str(tmp_path)
    assert main(["train", *ARGS, "--imitate", "2", "--imitate-label", "nearest-safe", "--imitate-mover-zone", "3",
                 "--name", "mz", "--runs-dir", rd]) == 0
    assert runs.read_run_config(tmp_path / "mz")["train"]["ppo"]["imitation_mover_zone_m"] == 3.0
    before = sorted(p.name for p in (tmp_path / "mz" / "checkpoints").iterdir())
    _assert_refused(rd, capsys, (
        (["--imitate-mover-zone", "2", "--name", "n1"], "--imitate-mover-zone adds labels"),
        (["--imitate", "1", "--imitate-mover-zone", "2", "--name", "n2"], "--imitate-mover-zone adds labels"),
        (["--imitate", "1", "--imitate-label", "nearest-safe", "--imitate-mover-zone", "-1", "--name", "n3"],
         "--imitate-mover-zone must be a finite distance"),
        (["--imitate", "1", "--imitate-label", "nearest-safe", "--imitate-mover-zone", "nan", "--name", "n4"],
         "--imitate-mover-zone must be a finite distance"),
        (["--resume", "--imitate-mover-zone", "2", "--name", "mz"], "belong to a fresh run"),
    ))
    assert sorted(p.name for p in (tmp_path / "mz" / "checkpoints").iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mz"]  # the refused runs wrote no folder


def test_hold_zone_labels_only_where_the_follower_holds_and_keep_the_policy_s_rotation(two_movers):
    """``mover_zone_label="hold"``: of the four drones (two before the closed wall's sweep, where the follower
    holds; 4 m before it, outside the zone; past the net, inside the zone, where the follower flies on), only the
    two where the follower returns its hold action get weight 1, labelled gas -1 and no climb with the policy's
    rotation (clipped to the action bounds); the one past the net is judged by the unsafe test (a hover is safe:
    weight 0), where the "follower" zone label gives it weight 1."""
    from scannav.eval.scripted import HOLD_ACTION

    envs = ScanNavVectorEnv(two_movers, num_envs=4, config=EnvConfig(obs_mode="depth"))
    hold = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", mover_zone_m=2.5, mover_zone_label="hold")
    follower = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", mover_zone_m=2.5)
    envs.reset(seed=0)
    w = envs.task.world
    w.mover_s_m[:] = [2.25, 0.0]
    w.mover_dir[:] = [-1.0, 1.0]
    w.pos_world_m[:] = [[4.9, 2.2, 1.5], [5.2, 2.2, 1.5], [1.9, 2.2, 1.5], [10.52, 0.0, 1.4]]
    w.yaw_rad[:] = 0.0
    a = np.tile(HOVER, (4, 1)).astype(np.float32)
    a[:, 1] = [0.4, 1.7, -0.3, 0.2]  # the policy turns while it hovers
    acts = [MoverAwareFollower(envs.course, w, WorldConfig().flight, index=i).act_pose(w.pos_world_m[i].copy(), 0.0)
            for i in range(4)]
    assert [np.array_equal(x, HOLD_ACTION) for x in acts] == [True, True, False, False]
    labels, weights = hold(a)
    assert weights.tolist() == [1.0, 1.0, 0.0, 0.0]
    np.testing.assert_allclose(labels[0], [-1.0, 0.4, 0.0], atol=1e-6)
    np.testing.assert_allclose(labels[1], [-1.0, 1.0, 0.0], atol=1e-6)  # 1.7 clipped to the bound
    assert hold.take_counts() == {"labels": 4, "unsafe": 0, "stalled": 0, "mover_zone": 2}
    assert follower(a)[1].tolist() == [1.0, 1.0, 0.0, 1.0]


def test_hold_zone_label_is_refused_where_it_means_nothing(tmp_path, capsys):
    for bad in ("wait", "", None):
        with pytest.raises(ValueError, match="imitation_mover_zone_label must be one of"):
            PPOConfig(imitation_coef=1.0, imitation_only_unsafe=True, imitation_mover_zone_m=2.0,
                      imitation_mover_zone_label=bad)
    with pytest.raises(ValueError, match="imitation_mover_zone_label 'hold' says what is labelled"):
        PPOConfig(imitation_coef=1.0, imitation_only_unsafe=True, imitation_mover_zone_label="hold")
    assert PPOConfig().imitation_mover_zone_label == "follower"
    envs = ScanNavVectorEnv("tiny", num_envs=1, config=EnvConfig(obs_mode="depth"))
    with pytest.raises(ValueError, match="mover_zone_label must be one of"):
        RouteTeacher(envs, only_when_unsafe=True, mover_zone_m=1.0, mover_zone_label="wait")
    with pytest.raises(ValueError, match="needs mover_zone_m > 0"):
        RouteTeacher(envs, only_when_unsafe=True, mover_zone_label="hold")
    rd = str(tmp_path)
    assert main(["train", *ARGS, "--imitate", "2", "--imitate-label", "nearest-safe", "--imitate-mover-zone", "3",
                 "--imitate-mover-zone-label", "hold", "--name", "mh", "--runs-dir", rd]) == 0
    assert runs.read_run_config(tmp_path / "mh")["train"]["ppo"]["imitation_mover_zone_label"] == "hold"
    _assert_refused(rd, capsys, (
        (["--imitate", "1", "--imitate-label", "nearest-safe", "--imitate-mover-zone-label", "hold", "--name", "h1"],
         "--imitate-mover-zone-label says what is labelled"),
        (["--resume", "--imitate-mover-zone-label", "hold", "--name", "mh"], "belong to a fresh run"),
    ))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mh"]
