"""The replay of the teacher's labelled states (`scannav.agent.imitation_replay`, `PPOConfig.imitation_replay_size`,
`scannav train --imitate-replay`): which states it keeps and drops, seeded sampling, the replayed term by hand
in the PPO loss, PPO unchanged without it, the trainer filling it with exactly the labelled states, a pull toward
the labels of past rollouts, and the CLI with its refusals."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.imitation_replay import LabelledReplay
from scannav.agent.ppo import imitation_loss, ppo_loss, ppo_update
from scannav.agent.trainer import Trainer
from scannav.cli import main
from scannav.env.config import EnvConfig
from scannav.env.vector_env import ScanNavVectorEnv

from test_imitation import _batch

SMALL = NetworkConfig(conv1_channels=8, conv2_channels=8, hidden_units=32)


def _states(n: int, first: int = 0) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """n states whose every entry is their index (first, first + 1, ...), so a kept state is recognisable."""
    ids = torch.arange(first, first + n, dtype=torch.float32)
    obs = {"depth": ids[:, None, None, None].expand(n, 4, 4, 1).clone(),
           "rgb": ids[:, None, None, None].expand(n, 4, 4, 3).to(torch.uint8)}
    return obs, ids[:, None].expand(n, 3).clone()


def test_keeps_only_labelled_states_and_drops_the_oldest():
    rb = LabelledReplay(4)
    obs, labels = _states(6)
    w = torch.tensor([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    assert rb.add(obs, labels, w) == 3 and len(rb) == 3
    held = sorted(float(x) for x in rb._labels[:3, 0])
    assert held == [0.0, 2.0, 4.0]
    obs, labels = _states(3, first=10)
    assert rb.add(obs, labels, torch.ones(3)) == 3 and len(rb) == 4
    assert sorted(float(x) for x in rb._labels[:, 0]) == [4.0, 10.0, 11.0, 12.0]  # 0 and 2 were the oldest
    # A batch bigger than the buffer keeps its newest labelled states.
    obs, labels = _states(7, first=20)
    assert rb.add(obs, labels, torch.ones(7)) == 4
    assert sorted(float(x) for x in rb._labels[:, 0]) == [23.0, 24.0, 25.0, 26.0]
    # Observations travel with their labels, in their own dtypes.
    o, lab = rb.sample(16, np.random.default_rng(0))
    assert o["rgb"].dtype == torch.uint8 and o["depth"].dtype == torch.float32
    assert torch.equal(o["depth"][:, 0, 0, 0], lab[:, 0]) and torch.equal(o["rgb"][:, 0, 0, 0].float(), lab[:, 0])


def test_sampling_is_seeded_and_bad_uses_are_refused():
    rb = LabelledReplay(8)
    with pytest.raises(ValueError, match="empty"):
        rb.sample(2, np.random.default_rng(0))
    obs, labels = _states(8)
    rb.add(obs, labels, torch.ones(8))
    a, b = rb.sample(32, np.random.default_rng(5)), rb.sample(32, np.random.default_rng(5))
    assert torch.equal(a[1], b[1]) and not torch.equal(a[1], rb.sample(32, np.random.default_rng(6))[1])
    assert set(float(x) for x in a[1][:, 0]) <= set(range(8))
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="capacity"):
            LabelledReplay(bad)
    with pytest.raises(ValueError, match="batch size"):
        rb.add(obs, labels, torch.ones(7))
    with pytest.raises(ValueError, match="keys"):
        rb.add({"depth": obs["depth"]}, labels, torch.ones(8))
    with pytest.raises(ValueError, match="batch_size"):
        rb.sample(0, np.random.default_rng(0))


def test_replayed_term_by_hand_and_ppo_unchanged_without_it():
    model, batch = _batch()
    idx = torch.arange(batch.size)
    cfg = PPOConfig(imitation_coef=0.7, imitation_replay_size=100, imitation_replay_coef=0.5)
    g = torch.Generator().manual_seed(3)
    r_obs = {"depth": torch.rand(5, 64, 64, 1, generator=g) * 10}
    r_labels = torch.rand(5, 3, generator=g) * 2 - 1
    base, parts0 = ppo_loss(model, batch, idx, 1.0, cfg, imitation_coef=0.7)
    with_r, parts = ppo_loss(model, batch, idx, 1.0, cfg, imitation_coef=0.7, replayed=(r_obs, r_labels))
    with torch.no_grad():
        want = imitation_loss(model.policy(r_obs), r_labels)
    assert parts0["imr"] is None and parts["imr"] == pytest.approx(float(want), rel=1e-5)
    assert float(with_r.detach()) == pytest.approx(float(base.detach()) + 0.7 * 0.5 * float(want), rel=1e-5)
    # An empty replay draws nothing: the update is PPO's exactly (same weights, same generator state).
    outs = []
    for replay in (None, LabelledReplay(10)):
        m, b = _batch()
        opt = torch.optim.Adam(m.parameters(), lr=1e-3)
        rng = np.random.default_rng(0)
        stats = ppo_update(m, opt, b, 1.0, cfg, rng, imitation_coef=0.7, replay=replay)
        outs.append((m.state_dict(), rng.bit_generator.state, stats.imitation_replay_loss))
    assert outs[0][1] == outs[1][1] and outs[0][2] is None and outs[1][2] is None
    assert all(torch.equal(outs[0][0][k], outs[1][0][k]) for k in outs[0][0])


def test_trainer_fills_the_replay_with_the_labelled_states_and_logs_it():
    envs = ScanNavVectorEnv("tiny", num_envs=2, config=EnvConfig(obs_mode="depth"))
    ppo = PPOConfig(horizon_steps=32, imitation_coef=1.0, imitation_only_unsafe=True, imitation_label="nearest_safe",
                    imitation_replay_size=10_000, imitation_replay_batch=8)
    trainer, seen = Trainer(envs, TrainConfig(total_env_steps=128, network=SMALL, ppo=ppo, torch_threads=1)), []
    shares = []
    orig = trainer.collector.collect

    def collect(*a, **k):
        rollout, eps = orig(*a, **k)
        shares.append(int((rollout.teacher_weights > 0).sum()))
        return rollout, eps

    trainer.collector.collect = collect
    trainer.train(num_updates=2, callback=seen.append)
    assert shares[0] > 0  # an untrained policy flies into the walls
    assert seen[0]["charts/imitation_replay_states"] == shares[0]
    assert "losses/imitation_replay" not in seen[0]  # nothing to replay in the first update
    assert seen[1]["charts/imitation_replay_states"] == shares[0] + shares[1]
    assert seen[1]["losses/imitation_replay"] >= 0


def test_replay_pulls_the_policy_toward_past_labels():
    """A policy updated by PPO on fresh unlabelled batches (c_im > 0 but no labels in them) forgets nothing it was
    not taught; with the labels of an earlier rollout in the replay it moves toward them: after 20 updates the
    imitation loss on those states is under 60% of its start and of the no-replay run's (same seeds and data)."""
    model0, batch = _batch(n=64, seed=2)
    labelled = batch
    unlabelled = dataclasses.replace(_batch(n=64, seed=4)[1], teacher_actions=None)
    cfg = PPOConfig(imitation_coef=1.0, imitation_replay_size=1000, imitation_replay_batch=32, learning_rate=1e-3)

    def run(with_replay: bool) -> tuple[float, float]:
        model, _ = _batch(n=64, seed=2)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        replay = None
        if with_replay:
            replay = LabelledReplay(1000)
            replay.add(labelled.obs, labelled.teacher_actions, torch.ones(labelled.size))

        def loss() -> float:
            with torch.no_grad():
                return float(imitation_loss(model.policy(labelled.obs), labelled.teacher_actions))

        before, rng = loss(), np.random.default_rng(0)
        for _ in range(20):
            ppo_update(model, opt, unlabelled, 1.0, cfg, rng, imitation_coef=1.0, replay=replay)
        return before, loss()

    (b1, with_r), (b0, without) = run(True), run(False)
    assert b1 == b0
    assert with_r < 0.6 * b1 and with_r < 0.6 * without, (b1, with_r, without)
    del model0


def test_config_and_cli_refusals(tmp_path, capsys):
    with pytest.raises(ValueError, match="imitation_replay_size"):
        PPOConfig(imitation_replay_size=10)  # no teacher
    with pytest.raises(ValueError, match="imitation_replay_size"):
        PPOConfig(imitation_coef=1.0, imitation_replay_size=-1)
    with pytest.raises(ValueError, match="imitation_replay_batch"):
        PPOConfig(imitation_coef=1.0, imitation_replay_size=10, imitation_replay_batch=0)
    with pytest.raises(ValueError, match="imitation_replay_coef"):
        PPOConfig(imitation_coef=1.0, imitation_replay_size=10, imitation_replay_coef=float("nan"))
    base = ["train", "--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "16", "--total-steps", "32",
            "--threads", "1", "--runs-dir", str(tmp_path), "--no-progress"]
    for extra, word in ((["--imitate-replay", "100"], "--imitate C"),
                        (["--imitate", "1", "--imitate-replay", "-5"], "--imitate-replay must be"),
                        (["--imitate", "1", "--imitate-replay-batch", "8"], "--imitate-replay N"),
                        (["--imitate", "1", "--imitate-replay", "10", "--imitate-replay-batch", "0"], "batch must be"),
                        (["--imitate", "1", "--imitate-replay", "10", "--imitate-replay-coef", "inf"], "coef must be")):
        name = f"bad{len(list(tmp_path.iterdir()))}"
        assert main(base + ["--name", name] + extra) == 2, extra
        assert word in capsys.readouterr().err, extra
        assert not (tmp_path / name).exists()  # refused before a run folder is written
    assert main(base + ["--name", "ok", "--imitate", "1", "--imitate-replay", "500", "--imitate-replay-batch", "8",
                        "--imitate-replay-coef", "0.5"]) == 0
    ppo = json.loads((tmp_path / "ok" / "config.json").read_text())["train"]["ppo"]
    assert (ppo["imitation_replay_size"], ppo["imitation_replay_batch"], ppo["imitation_replay_coef"]) == (500, 8, 0.5)


@pytest.mark.parametrize("frames, kb", [(1, 28.7), (2, 57.4)])
def test_bytes_per_state_of_a_goal_navigator_as_documented(frames, kb):
    """README and the module docstring give 28.7 kB a state at one frame and 57.4 kB at two (default camera,
    RGB-D, goal vector, the 3-action label); 40k states at two frames are 2.3 GB."""
    from scannav.env.scan_env import make_spaces

    space, _ = make_spaces(EnvConfig(goal_obs=True, frame_stack=frames))
    obs = {k: torch.from_numpy(np.stack([s.sample() for _ in range(3)])) for k, s in space.spaces.items()}
    rb = LabelledReplay(10)
    rb.add(obs, torch.zeros(3, 3), torch.ones(3))
    assert round(rb.bytes_per_state / 1000, 1) == kb
    if frames == 2:
        assert round(40_000 * rb.bytes_per_state / 1e9, 1) == 2.3
