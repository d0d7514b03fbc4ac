"""Camera noise models (paper §6.2): statistics against the stated models."""

from __future__ import annotations

import numpy as np
import pytest

from scannav.env.noise import NoiseConfig, apply_noise

MAX_R = 10.0


def _frames(b=4, h=64, w=64, depth=3.0, grey=128):
    d = np.full((b, h, w), depth, np.float32)
    rgb = np.full((b, h, w, 3), grey, np.uint8)
    return d, rgb


def _only(**kw):
    """Enabled config with every effect off except those given."""
    base = dict(enabled=True, depth_sigma_base_m=0.0, depth_sigma_quad_per_m=0.0, depth_dropout_prob=0.0,
                depth_quant_step_m=0.0, disparity_fb_px_m=0.0, rgb_noise_std=0.0, rgb_brightness_jitter=0.0)
    base.update(kw)
    return NoiseConfig(**base)


def test_off_by_default_is_identity_on_new_arrays():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.2, MAX_R, (3, 8, 9)).astype(np.float32)
    d[0, 0, 0] = MAX_R
    rgb = rng.integers(0, 256, (3, 8, 9, 3), dtype=np.uint8)
    assert not NoiseConfig().enabled
    state = rng.bit_generator.state
    d2, rgb2 = apply_noise(d, rgb, NoiseConfig(), rng, max_range_m=MAX_R)
    np.testing.assert_array_equal(d2, d)
    np.testing.assert_array_equal(rgb2, rgb)
    assert not np.shares_memory(d2, d) and not np.shares_memory(rgb2, rgb)
    assert rng.bit_generator.state == state  # no draws when off


@pytest.mark.parametrize("z", [1.0, 2.5, 5.0])
def test_depth_noise_std_follows_the_quadratic_model(z):
    a, b = 0.002, 0.003
    d, rgb = _frames(b=16, depth=z)
    out, _ = apply_noise(d, rgb, _only(depth_sigma_base_m=a, depth_sigma_quad_per_m=b),
                         np.random.default_rng(1), max_range_m=MAX_R)
    err = out.astype(np.float64) - z
    n = err.size
    sigma = a + b * z * z
    assert abs(err.mean()) < 4 * sigma / np.sqrt(n)
    # Sample std of N normals has relative standard error 1/sqrt(2N) (~0.2% here).
    assert abs(err.std() / sigma - 1) < 0.02
    # Gaussian tails: about 0.27% beyond 3 sigma.
    assert abs((np.abs(err) > 3 * sigma).mean() - 0.0027) < 0.0015


def test_no_return_and_existing_dropouts_get_no_noise():
    d, rgb = _frames(b=2, depth=2.0)
    d[:, :10] = MAX_R
    d[:, 10:12] = 0.0
    out, _ = apply_noise(d, rgb, _only(depth_sigma_base_m=0.05), np.random.default_rng(2), max_range_m=MAX_R)
    assert (out[:, :10] == MAX_R).all() and (out[:, 10:12] == 0).all()
    assert (out[:, 12:] != 2.0).mean() > 0.99


def test_dropout_fraction_and_value():
    p = 0.07
    d, rgb = _frames(b=8, depth=4.0)
    out, _ = apply_noise(d, rgb, _only(depth_dropout_prob=p), np.random.default_rng(3), max_range_m=MAX_R)
    dropped = out == 0
    n = out.size
    assert abs(dropped.mean() - p) < 4 * np.sqrt(p * (1 - p) / n)
    assert (out[~dropped] == 4.0).all()


def test_uniform_quantisation_step():
    step = 0.005
    rng = np.random.default_rng(4)
    d = rng.uniform(0.3, 9.0, (2, 32, 32)).astype(np.float32)
    rgb = np.zeros(d.shape + (3,), np.uint8)
    out, _ = apply_noise(d, rgb, _only(depth_quant_step_m=step), rng, max_range_m=MAX_R)
    k = out.astype(np.float64) / step
    assert np.abs(k - np.round(k)).max() < 1e-3
    assert np.abs(out.astype(np.float64) - d).max() <= step / 2 + 1e-6


def test_disparity_quantisation_grows_with_depth():
    fb, sub = 43.5, 0.125
    z = np.linspace(0.5, 9.5, 64 * 64).reshape(1, 64, 64).astype(np.float32)
    rgb = np.zeros(z.shape + (3,), np.uint8)
    out, _ = apply_noise(z, rgb, _only(disparity_fb_px_m=fb, disparity_subpixel=sub),
                         np.random.default_rng(5), max_range_m=MAX_R)
    disp = fb / out.astype(np.float64)
    k = disp / sub
    assert np.abs(k - np.round(k)).max() < 1e-3  # depths are f*b / (integer * subpixel)
    # Rounding disparity by at most sub/2 moves depth by about z^2 sub / (2 f b).
    zz = z.astype(np.float64)
    bound = zz**2 * sub / (2 * fb) * 1.1 + 1e-6
    err = np.abs(out - zz)
    assert (err <= bound).all()
    assert err[zz > 8].mean() > 10 * err[zz < 1.5].mean()


def test_depth_is_clipped_to_the_range():
    d, rgb = _frames(b=2, depth=9.8)
    d[:, :32] = 0.05
    out, _ = apply_noise(d, rgb, _only(depth_sigma_base_m=0.5), np.random.default_rng(6), max_range_m=MAX_R)
    assert out.dtype == np.float32
    assert out.min() >= 0.0 and out.max() <= MAX_R
    assert (out == MAX_R).any() and (out == 0.0).any()


def test_rgb_brightness_jitter_is_per_frame_and_bounded():
    j = 0.2
    d, rgb = _frames(b=32, grey=100)
    _, out = apply_noise(d, rgb, _only(rgb_brightness_jitter=j), np.random.default_rng(7), max_range_m=MAX_R)
    per_frame = out.reshape(32, -1)
    assert (per_frame == per_frame[:, :1]).all()  # one gain per frame
    g = per_frame[:, 0].astype(np.float64) / 100
    assert (g >= 1 - j - 0.006).all() and (g <= 1 + j + 0.006).all()
    assert g.std() > 0.05  # U(-0.2, 0.2) has std 0.115


def test_rgb_noise_std_and_clipping():
    s = 6.0
    d, rgb = _frames(b=8, grey=128)
    _, out = apply_noise(d, rgb, _only(rgb_noise_std=s), np.random.default_rng(8), max_range_m=MAX_R)
    assert out.dtype == np.uint8
    err = out.astype(np.float64) - 128
    # Rounding adds variance 1/12.
    assert abs(err.std() / np.sqrt(s * s + 1 / 12) - 1) < 0.02
    assert abs(err.mean()) < 0.05
    _, hi = apply_noise(d, np.full_like(rgb, 250), _only(rgb_noise_std=40.0), np.random.default_rng(8),
                        max_range_m=MAX_R)
    assert hi.max() == 255 and (hi == 255).mean() > 0.3


def test_max_range_defaults_to_the_default_camera():
    d, rgb = _frames(b=2, depth=2.0)
    d[:, 0] = MAX_R
    cfg = _only(depth_sigma_base_m=0.5)
    a = apply_noise(d, rgb, cfg, np.random.default_rng(9))
    b = apply_noise(d, rgb, cfg, np.random.default_rng(9), max_range_m=MAX_R)
    np.testing.assert_array_equal(a[0], b[0])
    assert (a[0][:, 0] == MAX_R).all()


def test_seeded_determinism():
    cfg = NoiseConfig(enabled=True, depth_dropout_prob=0.05, disparity_fb_px_m=43.5)
    rng0 = np.random.default_rng(0)
    d = rng0.uniform(0.5, MAX_R, (4, 16, 16)).astype(np.float32)
    rgb = rng0.integers(0, 256, (4, 16, 16, 3), dtype=np.uint8)
    a = apply_noise(d, rgb, cfg, np.random.default_rng(42), max_range_m=MAX_R)
    b = apply_noise(d, rgb, cfg, np.random.default_rng(42), max_range_m=MAX_R)
    c = apply_noise(d, rgb, cfg, np.random.default_rng(43), max_range_m=MAX_R)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])


def test_bad_inputs_raise():
    d, rgb = _frames(b=2, h=4, w=5)
    rng = np.random.default_rng(0)
    cfg = NoiseConfig(enabled=True)
    with pytest.raises(ValueError, match="depth_m"):
        apply_noise(d[0], rgb[0], cfg, rng, max_range_m=MAX_R)
    with pytest.raises(ValueError, match="rgb"):
        apply_noise(d, rgb[:, :, :4], cfg, rng, max_range_m=MAX_R)
    with pytest.raises(ValueError, match="rgb"):
        apply_noise(d, rgb.astype(np.float32), cfg, rng, max_range_m=MAX_R)
    bad = d.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="depth_m"):
        apply_noise(bad, rgb, cfg, rng, max_range_m=MAX_R)
    with pytest.raises(ValueError, match="max_range_m"):
        apply_noise(d, rgb, cfg, rng, max_range_m=0.0)
    with pytest.raises(ValueError, match="rng"):
        apply_noise(d, rgb, cfg, 0, max_range_m=MAX_R)
    with pytest.raises(ValueError, match="max_range_m"):
        apply_noise(np.full_like(d, 15.0), rgb, cfg, rng)  # beyond the default camera's 10 m
    for kw in (dict(depth_dropout_prob=1.5), dict(depth_sigma_base_m=-1.0), dict(rgb_brightness_jitter=1.0),
               dict(disparity_subpixel=0.0)):
        with pytest.raises(ValueError, match="NoiseConfig"):
            NoiseConfig(**kw)


def test_apply_noise_frames_per_frame_configs():
    """Domain randomisation: a config per frame. Same config everywhere = apply_noise bit for bit; a disabled
    frame comes back unchanged; each enabled frame gets its own model (here: its own dropout and sigma)."""
    from scannav.env.noise import apply_noise_frames

    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 6.0, (3, 64, 64)).astype(np.float32)
    rgb = rng.integers(0, 256, (3, 64, 64, 3), dtype=np.uint8)
    kin = NoiseConfig(enabled=True, disparity_fb_px_m=43.5, depth_dropout_prob=0.05, rgb_noise_std=6,
                      rgb_brightness_jitter=0.2)
    d1, c1 = apply_noise_frames(depth, rgb, [kin] * 3, np.random.default_rng(7))
    d2, c2 = apply_noise(depth, rgb, kin, np.random.default_rng(7))
    np.testing.assert_array_equal(d1, d2)
    np.testing.assert_array_equal(c1, c2)
    loud = NoiseConfig(enabled=True, depth_sigma_base_m=0.05, depth_sigma_quad_per_m=0.0, depth_dropout_prob=0.3,
                       depth_quant_step_m=0.0, rgb_noise_std=0.0, rgb_brightness_jitter=0.0)
    d, c = apply_noise_frames(depth, rgb, [NoiseConfig(), loud, kin], np.random.default_rng(1))
    np.testing.assert_array_equal(d[0], depth[0])  # disabled: unchanged
    np.testing.assert_array_equal(c[0], rgb[0])
    np.testing.assert_array_equal(c[1], rgb[1])  # no RGB noise in `loud`
    assert abs(np.mean(d[1] == 0) - 0.3) < 0.03 and abs(np.mean(d[2] == 0) - 0.05) < 0.02
    kept = d[1] > 0
    assert abs(np.std(d[1][kept] - depth[1][kept]) - 0.05) < 0.005
    with pytest.raises(ValueError, match="one NoiseConfig per frame"):
        apply_noise_frames(depth, rgb, [kin], np.random.default_rng(0))
