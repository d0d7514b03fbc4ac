"""Policy/value networks: shapes per obs mode, residual blocks, depth normalisation, state-independent noise."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from scannav.agent.config import NetworkConfig
from scannav.agent.networks import (ActorCritic, ObsPreprocessor, ResidualBlock, gaussian_entropy,
                                    gaussian_kl, gaussian_log_prob)

ACT = spaces.Box(-1.0, 1.0, (3,), np.float32)


def _space(mode: str, size: int = 64, range_m: float = 10.0) -> spaces.Dict:
    sp = {}
    if mode in ("rgb", "rgbd"):
        sp["rgb"] = spaces.Box(0, 255, (size, size, 3), np.uint8)
    if mode in ("depth", "rgbd"):
        sp["depth"] = spaces.Box(0.0, range_m, (size, size, 1), np.float32)
    return spaces.Dict(sp)


def _batch(space: spaces.Dict, b: int, seed: int = 0) -> dict[str, torch.Tensor]:
    space.seed(seed)
    samples = [space.sample() for _ in range(b)]
    return {k: torch.from_numpy(np.stack([s[k] for s in samples])) for k in space.spaces}


@pytest.mark.parametrize("mode,channels", [("depth", 1), ("rgb", 3), ("rgbd", 4)])
@pytest.mark.parametrize("stride1,out_hw", [(4, (8, 8)), (2, (16, 16))])
def test_output_shapes_per_obs_mode(mode, channels, stride1, out_hw):
    torch.manual_seed(0)
    space = _space(mode)
    model = ActorCritic(space, ACT, NetworkConfig(conv1_stride=stride1))
    assert model.policy.pre.in_channels == channels
    # 64 px → /stride1 → /2 (the conv output sizes of the trunk)
    assert model.policy.trunk.out_hw == out_hw and model.value.trunk.out_hw == out_hw
    obs = _batch(space, 5)
    action, logp, mean, value = model.act(obs, torch.zeros(5, 3))
    assert action.shape == (5, 3) and mean.shape == (5, 3) and logp.shape == (5,) and value.shape == (5,)
    assert model.policy.trunk.fc.out_features == 256
    assert torch.isfinite(value).all() and torch.isfinite(mean).all()


def test_policy_and_value_are_separate_networks_of_the_same_shape():
    model = ActorCritic(_space("rgbd"), ACT, NetworkConfig())
    p_ids = {id(p) for p in model.policy.parameters()}
    assert not p_ids & {id(p) for p in model.value.parameters()}
    p_shapes = [tuple(p.shape) for n, p in model.policy.trunk.named_parameters()]
    v_shapes = [tuple(p.shape) for n, p in model.value.trunk.named_parameters()]
    assert p_shapes == v_shapes
    assert model.policy.mean_head.out_features == 3 and model.value.value_head.out_features == 1


def test_residual_blocks_present_and_used():
    model = ActorCritic(_space("depth"), ACT, NetworkConfig())
    for net in (model.policy, model.value):
        blocks = [m for m in net.modules() if isinstance(m, ResidualBlock)]
        assert len(blocks) == 2  # one after each of the two convolutions
        calls = []
        hooks = [b.register_forward_hook(lambda m, i, o: calls.append(m)) for b in blocks]
        net(_batch(_space("depth"), 2))
        assert calls == blocks
        for h in hooks:
            h.remove()
    # The skip connection is real: with the inner convs zeroed, the block is the identity,
    # and otherwise output - input is exactly the residual branch.
    block = ResidualBlock(4)
    x = torch.randn(2, 4, 6, 6)
    branch = block.conv_b(torch.relu(block.conv_a(torch.relu(x))))
    torch.testing.assert_close(block(x) - x, branch)
    with torch.no_grad():
        for conv in (block.conv_a, block.conv_b):
            conv.weight.zero_()
            conv.bias.zero_()
    torch.testing.assert_close(block(x), x)


def test_skipping_the_redundant_relu_changes_no_value_or_gradient():
    """In the trunk each block's input is a ReLU output, so it skips its own first ReLU: the output and
    every gradient must be bit-identical to the block that applies it."""
    torch.manual_seed(0)
    full, lean = ResidualBlock(4), ResidualBlock(4, input_is_relu=True)
    lean.load_state_dict(full.state_dict())
    x0 = torch.randn(3, 4, 6, 6)
    outs = []
    for block in (full, lean):
        x = x0.clone().requires_grad_(True)
        y = block(torch.relu(x))
        (y * torch.linspace(-1, 1, y.numel()).reshape(y.shape)).sum().backward()
        outs.append((y.detach(), x.grad, [p.grad for p in block.parameters()]))
    assert torch.equal(outs[0][0], outs[1][0]) and torch.equal(outs[0][1], outs[1][1])
    assert all(torch.equal(a, b) for a, b in zip(outs[0][2], outs[1][2]))
    model = ActorCritic(_space("depth"), ACT, NetworkConfig())
    assert all(b.input_is_relu for b in model.modules() if isinstance(b, ResidualBlock))


def test_depth_normalised_by_camera_range_from_space_high():
    pre = ObsPreprocessor(_space("depth", size=4, range_m=20.0))
    depth = torch.tensor([0.0, 5.0, 20.0, 30.0]).reshape(1, 1, 4, 1).expand(1, 4, 4, 1).contiguous()
    out = pre({"depth": depth})
    assert out.shape == (1, 1, 4, 4)
    # 5 m of a 20 m range → 0.25; the range itself → 1; beyond the range clamps to 1.
    np.testing.assert_allclose(out[0, 0, 0].numpy(), [0.0, 0.25, 1.0, 1.0])
    assert float(pre.depth_scale) == pytest.approx(1 / 20.0)
    assert "depth_scale" in pre.state_dict()  # travels with checkpoints


def test_rgbd_channel_order_and_rgb_scale():
    pre = ObsPreprocessor(_space("rgbd", size=2, range_m=8.0))
    rgb = torch.tensor([51, 102, 255], dtype=torch.uint8).expand(1, 2, 2, 3).contiguous()
    depth = torch.full((1, 2, 2, 1), 2.0)
    out = pre({"rgb": rgb, "depth": depth})
    np.testing.assert_allclose(out[0, :, 0, 0].numpy(), [0.2, 0.4, 1.0, 0.25], rtol=1e-6)


def test_bad_spaces_rejected():
    with pytest.raises(ValueError, match="rgb.*depth"):
        ObsPreprocessor(spaces.Dict({"image": spaces.Box(0, 1, (4, 4, 1))}))
    with pytest.raises(ValueError, match="depth"):
        ObsPreprocessor(spaces.Dict({"depth": spaces.Box(0.0, np.inf, (4, 4, 1), np.float32)}))


def test_log_std_is_state_independent_and_log_prob_uses_raw_action():
    torch.manual_seed(1)
    space = _space("depth", size=16)
    model = ActorCritic(space, ACT, NetworkConfig(init_log_std=-0.3))
    assert isinstance(model.policy.log_std, torch.nn.Parameter) and model.policy.log_std.shape == (3,)
    noise = torch.randn(4, 3) * 3.0  # large: most raw samples leave [-1, 1]
    a1, lp1, m1, _ = model.act(_batch(space, 4, seed=1), noise)
    a2, lp2, m2, _ = model.act(_batch(space, 4, seed=2), noise)
    assert not torch.allclose(m1, m2)  # the means do depend on the state ...
    std = torch.exp(torch.tensor(-0.3))
    torch.testing.assert_close(a1 - m1, noise * std)  # ... the noise scale does not
    torch.testing.assert_close(a2 - m2, noise * std)
    # log-prob of the raw (unclipped) sample, against torch.distributions.
    want = torch.distributions.Normal(m1, std.expand_as(m1)).log_prob(a1).sum(-1)
    torch.testing.assert_close(lp1, want)
    clipped = model.clip_action(a1)
    assert (a1.abs() > 1).any() and clipped.abs().max() <= 1.0
    torch.testing.assert_close(clipped, a1.clamp(-1, 1))
    # the deterministic policy is the mean
    a0, _, m0, _ = model.act(_batch(space, 4, seed=1), None)
    torch.testing.assert_close(a0, m0)


def test_gaussian_helpers_match_torch_distributions():
    g = torch.Generator().manual_seed(0)
    m_p, m_q = torch.randn(6, 3, generator=g), torch.randn(6, 3, generator=g)
    s_p, s_q = torch.randn(3, generator=g) * 0.5, torch.randn(3, generator=g) * 0.5
    p = torch.distributions.Normal(m_p, s_p.exp().expand_as(m_p))
    q = torch.distributions.Normal(m_q, s_q.exp().expand_as(m_q))
    torch.testing.assert_close(gaussian_kl(m_p, s_p.expand_as(m_p), m_q, s_q.expand_as(m_q)),
                               torch.distributions.kl_divergence(p, q).sum(-1))
    x = torch.randn(6, 3, generator=g)
    torch.testing.assert_close(gaussian_log_prob(x, m_p, s_p.expand_as(m_p)), p.log_prob(x).sum(-1))
    torch.testing.assert_close(gaussian_entropy(s_p), p.entropy()[0].sum())


def test_bf16_trunk_is_close_to_float32_and_heads_stay_float32():
    space = _space("rgbd")
    net = ActorCritic(space, spaces.Box(-1, 1, (3,), np.float32), NetworkConfig())
    obs = _batch(space, 8)
    with torch.no_grad():
        mean32, v32 = net.policy(obs), net.value(obs)
        net.set_autocast_bf16(True)
        mean16, v16 = net.policy(obs), net.value(obs)
        net.set_autocast_bf16(False)
        again = net.policy(obs)
    assert mean16.dtype == torch.float32 and v16.dtype == torch.float32
    assert not torch.equal(mean16, mean32)  # really computed differently
    scale = float(mean32.abs().max()) + 1e-6
    assert float((mean16 - mean32).abs().max()) < 0.05 * scale
    assert float((v16 - v32).abs().max()) < 0.05 * (float(v32.abs().max()) + 1e-6)
    assert torch.equal(again, mean32)  # the switch is a runtime mode, nothing in the weights changed
    assert "autocast_bf16" not in "".join(net.state_dict())
