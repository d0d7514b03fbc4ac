"""The learner device (TrainConfig.device, --device): "auto" here, the GPU-copy path on the CPU, checkpoints.

No GPU is lent to this project's test machines, so the CUDA path itself is not run here. What is tested
is everything around it on the CPU: "auto" resolves to the CPU, "cuda" without a GPU is a clear error,
and the path a CUDA learner takes (a copy of the model on the learner's device, weights copied back
after each update, CPU tensors in checkpoints) is forced on the CPU, where it must give exactly the
bits of the one-model path, and its checkpoints resume on the one-model path bit-identically.
"""

from __future__ import annotations

import pytest
import torch

from fake_env import env_state_hooks, make_envs
from scannav import runs
from scannav.agent import trainer as trainer_mod
from scannav.agent.config import PPOConfig, TrainConfig, resolve_device
from scannav.agent.trainer import Trainer
from scannav.cli import main

CFG = TrainConfig(seed=3, total_env_steps=10**6, torch_threads=1, checkpoint_every_updates=0,
                  ppo=PPOConfig(horizon_steps=16, update_epochs=2, num_minibatches=2, learning_rate=1e-3))


def _same(a: Trainer, b: Trainer) -> None:
    for (k, x), y in zip(a.model.state_dict().items(), b.model.state_dict().values()):
        assert torch.equal(x, y), k
    for x, y in zip(a.optimizer.state_dict()["state"].values(), b.optimizer.state_dict()["state"].values()):
        assert torch.equal(x["exp_avg"].cpu(), y["exp_avg"].cpu()) and torch.equal(x["exp_avg_sq"].cpu(), y["exp_avg_sq"].cpu())
    assert a.kl_beta == b.kl_beta and a.rng.bit_generator.state == b.rng.bit_generator.state


def test_auto_is_the_cpu_here_and_cuda_without_a_gpu_is_a_clear_error():
    if torch.cuda.is_available():
        pytest.skip("a GPU is visible: auto means cuda here")
    assert resolve_device("auto") == torch.device("cpu")
    with pytest.raises(ValueError, match="no CUDA device"):
        resolve_device("cuda")
    with pytest.raises(ValueError, match="device must be one of"):
        TrainConfig(device="tpu")
    assert main(["train", "--course", "tiny", "--device", "cuda", "--total-steps", "16", "--runs-dir", "/nonexistent"]) == 2


def test_amp_on_a_cpu_learner_warns_and_runs_float32():
    with pytest.warns(UserWarning, match="CUDA learner only"):
        tr = Trainer(make_envs(2), TrainConfig.from_dict({**CFG.to_dict(), "amp": "bf16"}))
    assert tr.learner is tr.model and tr._amp_dtype is None


def test_learner_copy_path_gives_the_bits_of_the_one_model_path(monkeypatch):
    a = Trainer(make_envs(2), CFG)
    a.train(num_updates=3)
    monkeypatch.setattr(trainer_mod, "_needs_learner_copy", lambda device: True)
    b = Trainer(make_envs(2), CFG)
    assert b.learner is not b.model
    b.train(num_updates=3)
    _same(a, b)


def test_checkpoint_of_the_copy_path_resumes_on_the_one_model_path(tmp_path, monkeypatch):
    envs_a = make_envs(2)
    extra_a, load_a, _ = env_state_hooks(envs_a)
    a = Trainer(envs_a, CFG, tmp_path / "a", extra_state_fn=extra_a, load_extra_state_fn=load_a)
    a.train(num_updates=4)
    a.close()
    with monkeypatch.context() as m:
        m.setattr(trainer_mod, "_needs_learner_copy", lambda device: True)
        envs_b = make_envs(2)
        extra_b, load_b, _ = env_state_hooks(envs_b)
        b = Trainer(envs_b, CFG, tmp_path / "b", extra_state_fn=extra_b, load_extra_state_fn=load_b)
        b.train(num_updates=2)
        b.close()
    data = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "b"))
    assert all(t.device.type == "cpu" for s in data["optimizer"]["state"].values() for t in s.values()
               if isinstance(t, torch.Tensor))
    envs_c = make_envs(2)
    extra_c, load_c, _ = env_state_hooks(envs_c)
    c = Trainer.resume(envs_c, tmp_path / "b", extra_state_fn=extra_c, load_extra_state_fn=load_c, device="auto")
    assert c.learner is c.model and c.config.device == "auto"
    c.train(num_updates=2)
    c.close()
    _same(a, c)


def test_fp16_loss_scale_travels_in_checkpoints(tmp_path, monkeypatch):
    """A resumed fp16 run keeps the loss scale it had reached (not the initial one). The CUDA scaler is
    replaced by a CPU one that doubles its scale after every finite step, so the scale counts the steps taken;
    the learner-copy path (a CUDA learner's) is forced on the CPU."""
    monkeypatch.setattr(trainer_mod, "_needs_learner_copy", lambda device: True)
    monkeypatch.setattr(trainer_mod, "_grad_scaler_for",
                        lambda device, amp: torch.amp.GradScaler("cpu", init_scale=2.0**4, growth_interval=1))
    envs_a = make_envs(2)
    extra_a, load_a, _ = env_state_hooks(envs_a)
    cfg = TrainConfig.from_dict({**CFG.to_dict(), "checkpoint_every_updates": 1})
    a = Trainer(envs_a, cfg, tmp_path / "a", extra_state_fn=extra_a, load_extra_state_fn=load_a)
    a.train(num_updates=2)
    a.close()
    scale = a._grad_scaler.get_scale()
    assert scale > 2.0**4, "the scaler never stepped: the test would prove nothing"
    data = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "a"))
    assert data["grad_scaler"]["scale"] == scale
    envs_b = make_envs(2)
    extra_b, load_b, _ = env_state_hooks(envs_b)
    b = Trainer.resume(envs_b, tmp_path / "a", extra_state_fn=extra_b, load_extra_state_fn=load_b)
    assert b._grad_scaler.get_scale() == scale
    b.train(num_updates=1)
    b.close()
    assert b._grad_scaler.get_scale() > scale
