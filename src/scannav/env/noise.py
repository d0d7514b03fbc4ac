"""Camera noise models for sim-to-real transfer (paper §6.2).

The paper names RGB-D noise as the main obstacle to flying a simulator-trained
SCAN on a real drone, and proposes adding artificial noise to the simulated
camera. :func:`apply_noise` corrupts a batch of rendered frames:

Depth (z-depth, metres, float32), in this order:

1. Gaussian noise with a standard deviation growing with distance,
   ``sigma(z) = depth_sigma_base_m + depth_sigma_quad_per_m * z**2``; the
   defaults approximate the Kinect axial noise model of Nguyen, Izadi and
   Lovell (3DIMPVT 2012), ``0.0012 + 0.0019 (z - 0.4)^2`` m, without the offset.
2. Quantisation: optionally in disparity (a structured-light / stereo sensor
   measures disparity ``f b / z`` in sub-pixel steps, so the depth step grows
   as ``z^2``), then to a uniform ``depth_quant_step_m`` (e.g. 1 mm, the
   resolution of a 16-bit millimetre depth image).
3. Clipping to ``[0, max_range_m]``.
4. Dropout: each pixel independently, with probability ``depth_dropout_prob``,
   reads **0** (invalid), as OpenNI / RealSense drivers report missing depth.
   The onboard detector (:mod:`scannav.perception.obstacles`) ignores 0.

Pixels that read exactly ``max_range_m`` (no return) get no noise: there was no
measurement to corrupt. They can still drop out to 0. Input pixels that
already read 0 stay 0.

RGB (uint8): a per-frame brightness gain ``1 + U(-j, j)`` (auto-exposure
changes), then per-channel Gaussian noise of ``rgb_noise_std`` levels, rounded
and clipped to [0, 255].

Off by default (``enabled=False``): the frames come back unchanged (as copies).
Randomness only through the passed ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scannav.config import CameraConfig

__all__ = ["NoiseConfig", "apply_noise", "apply_noise_frames"]


@dataclass(frozen=True)
class NoiseConfig:
    """RGB-D sensor noise (paper §6.2). All off unless ``enabled``."""

    enabled: bool = False
    """Apply the noise at all; False returns the frames unchanged."""
    depth_sigma_base_m: float = 0.0012
    """Constant part of the depth noise standard deviation, m."""
    depth_sigma_quad_per_m: float = 0.0019
    """Distance-growing part: sigma = depth_sigma_base_m + this * z^2 (z in m), per metre."""
    depth_dropout_prob: float = 0.01
    """Probability that a depth pixel is missing; missing pixels read 0."""
    depth_quant_step_m: float = 0.001
    """Uniform depth quantisation step, m (0 disables)."""
    disparity_fb_px_m: float = 0.0
    """Focal length (px) times baseline (m) for disparity quantisation (0 disables; a Kinect v1 is about 580 * 0.075 = 43.5)."""
    disparity_subpixel: float = 0.125
    """Disparity quantisation step, pixels (Kinect v1: 1/8)."""
    rgb_noise_std: float = 3.0
    """Per-pixel, per-channel Gaussian RGB noise, in uint8 levels."""
    rgb_brightness_jitter: float = 0.1
    """Per-frame brightness gain drawn uniformly from [1 - j, 1 + j]."""

    def __post_init__(self) -> None:
        for name in ("depth_sigma_base_m", "depth_sigma_quad_per_m", "depth_quant_step_m",
                     "disparity_fb_px_m", "rgb_noise_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"NoiseConfig.{name} must be finite and >= 0, got {v}")
        if not 0.0 <= self.depth_dropout_prob <= 1.0:
            raise ValueError(f"NoiseConfig.depth_dropout_prob must be in [0, 1], got {self.depth_dropout_prob}")
        if not (math.isfinite(self.disparity_subpixel) and self.disparity_subpixel > 0):
            raise ValueError(f"NoiseConfig.disparity_subpixel must be > 0, got {self.disparity_subpixel}")
        if not 0.0 <= self.rgb_brightness_jitter < 1.0:
            raise ValueError(f"NoiseConfig.rgb_brightness_jitter must be in [0, 1), got {self.rgb_brightness_jitter}")


def _check(depth_m, rgb, cfg, rng, max_range_m) -> tuple[np.ndarray, np.ndarray]:
    if max_range_m is None:
        max_range_m = CameraConfig().max_range_m
    if not isinstance(cfg, NoiseConfig):
        raise ValueError(f"cfg must be a NoiseConfig, got {type(cfg).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not (math.isfinite(max_range_m) and max_range_m > 0):
        raise ValueError(f"max_range_m must be finite and > 0, got {max_range_m}")
    d = np.asarray(depth_m)
    c = np.asarray(rgb)
    if d.ndim != 3:
        raise ValueError(f"depth_m must have shape (B, H, W), got {d.shape}")
    if c.shape != d.shape + (3,):
        raise ValueError(f"rgb must have shape {d.shape + (3,)} to match depth_m, got {c.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"depth_m must be a float array of metres, got dtype {d.dtype}")
    if c.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got dtype {c.dtype}")
    if not np.isfinite(d).all():
        raise ValueError("depth_m contains NaN or inf")
    if d.size and d.max() > max_range_m * (1 + 1e-6):
        raise ValueError(f"depth_m exceeds max_range_m = {max_range_m}; pass the camera's max_range_m")
    return d, c, float(max_range_m)


def apply_noise(depth_m: np.ndarray, rgb: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator,
                *, max_range_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Corrupt a batch of frames; returns new ``(depth_m, rgb)`` arrays.

    ``depth_m`` (B, H, W) float z-depth, m, where ``max_range_m`` means no
    return; ``rgb`` (B, H, W, 3) uint8. Pass the camera's
    ``CameraConfig.max_range_m``; None means the default camera's range, and a
    depth beyond it raises. Output depth is float32 in [0, max_range_m]
    (0 = dropout), rgb uint8.
    """
    d, c, max_range_m = _check(depth_m, rgb, cfg, rng, max_range_m)
    depth = d.astype(np.float32, copy=True)
    out_rgb = c.copy()
    if not cfg.enabled:
        return depth, out_rgb

    # Depth: noise and quantisation only where there was a return (input 0 is
    # already a dropout, max range is no return).
    ret = (depth > 0) & (depth < np.float32(max_range_m * (1 - 1e-6)))
    z = depth[ret].astype(np.float64)
    if cfg.depth_sigma_base_m > 0 or cfg.depth_sigma_quad_per_m > 0:
        sigma = cfg.depth_sigma_base_m + cfg.depth_sigma_quad_per_m * z * z
        z = z + sigma * rng.standard_normal(z.shape)
    if cfg.disparity_fb_px_m > 0:
        # Disparity f*b/z quantised to sub-pixel steps; zero disparity = out of range.
        disp = cfg.disparity_fb_px_m / np.maximum(z, 1e-6)
        disp_q = np.round(disp / cfg.disparity_subpixel) * cfg.disparity_subpixel
        with np.errstate(divide="ignore"):
            z = np.where(disp_q > 0, cfg.disparity_fb_px_m / disp_q, max_range_m)
    if cfg.depth_quant_step_m > 0:
        z = np.round(z / cfg.depth_quant_step_m) * cfg.depth_quant_step_m
    depth[ret] = np.clip(z, 0.0, max_range_m)
    if cfg.depth_dropout_prob > 0:
        depth[rng.random(depth.shape) < cfg.depth_dropout_prob] = 0.0

    # RGB: per-frame gain, then per-pixel noise.
    if cfg.rgb_brightness_jitter > 0 or cfg.rgb_noise_std > 0:
        nb = c.shape[0]
        img = c.astype(np.float32)
        if cfg.rgb_brightness_jitter > 0:
            j = cfg.rgb_brightness_jitter
            gain = 1.0 + rng.uniform(-j, j, size=nb).astype(np.float32)
            img *= gain[:, None, None, None]
        if cfg.rgb_noise_std > 0:
            img += np.float32(cfg.rgb_noise_std) * rng.standard_normal(img.shape, dtype=np.float32)
        out_rgb = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return depth, out_rgb


def apply_noise_frames(depth_m: np.ndarray, rgb: np.ndarray, cfgs: "list[NoiseConfig]", rng: np.random.Generator,
                       *, max_range_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`apply_noise` with a config per frame (domain randomisation), vectorised over the batch.

    ``cfgs`` holds one :class:`NoiseConfig` per frame; frames whose config is disabled come back
    unchanged. The model and the order of the random draws are those of :func:`apply_noise`, so when
    every config is the same (and enabled) the result is bit-identical to ``apply_noise(..., cfg, rng)``.
    ``disparity_subpixel`` is taken per frame too.
    """
    if len(cfgs) != np.shape(depth_m)[0]:
        raise ValueError(f"cfgs: expected one NoiseConfig per frame ({np.shape(depth_m)[0]}), got {len(cfgs)}")
    if all(c == cfgs[0] for c in cfgs):
        return apply_noise(depth_m, rgb, cfgs[0], rng, max_range_m=max_range_m)
    d, c, max_range_m = _check(depth_m, rgb, NoiseConfig(), rng, max_range_m)
    depth = d.astype(np.float32, copy=True)
    out_rgb = c.copy()
    on = np.array([k.enabled for k in cfgs])
    if not on.any():
        return depth, out_rgb

    def per(name: str) -> np.ndarray:  # (B,) parameter, 0 where the frame's noise is off
        return np.where(on, np.array([getattr(k, name) for k in cfgs], dtype=np.float64), 0.0)

    base, quad, drop, qstep = per("depth_sigma_base_m"), per("depth_sigma_quad_per_m"), per("depth_dropout_prob"), \
        per("depth_quant_step_m")
    fb, sub = per("disparity_fb_px_m"), np.array([k.disparity_subpixel for k in cfgs], dtype=np.float64)
    jit, std = per("rgb_brightness_jitter"), per("rgb_noise_std")
    nb = depth.shape[0]
    frame = np.broadcast_to(np.arange(nb)[:, None, None], depth.shape)
    ret = (depth > 0) & (depth < np.float32(max_range_m * (1 - 1e-6)))
    z = depth[ret].astype(np.float64)
    f = frame[ret]
    if np.any((base > 0) | (quad > 0)):
        z = z + (base[f] + quad[f] * z * z) * rng.standard_normal(z.shape)
    if np.any(fb > 0):
        fz = fb[f]
        with np.errstate(divide="ignore", invalid="ignore"):
            disp_q = np.round(fz / np.maximum(z, 1e-6) / sub[f]) * sub[f]
            z = np.where(fz > 0, np.where(disp_q > 0, fz / disp_q, max_range_m), z)
    if np.any(qstep > 0):
        q = qstep[f]
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(q > 0, np.round(z / np.where(q > 0, q, 1.0)) * q, z)
    depth[ret] = np.clip(z, 0.0, max_range_m)
    if np.any(drop > 0):
        depth[rng.random(depth.shape) < drop[:, None, None]] = 0.0
    if np.any(jit > 0) or np.any(std > 0):
        img = c.astype(np.float32)
        if np.any(jit > 0):
            img *= (1.0 + rng.uniform(-jit, jit).astype(np.float32))[:, None, None, None]
        if np.any(std > 0):
            img += std.astype(np.float32)[:, None, None, None] * rng.standard_normal(img.shape, dtype=np.float32)
        noisy = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        out_rgb = np.where(on[:, None, None, None], noisy, c)
    return depth, out_rgb
