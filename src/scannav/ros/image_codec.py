"""Decode/encode ``sensor_msgs/Image`` payloads and fit images to the policy's size.

Pure numpy, no ROS import: the decoders read only the attributes a
``sensor_msgs/Image`` has (``height``, ``width``, ``encoding``,
``is_bigendian``, ``step``, ``data``), so any object with them works.

Conventions (``docs/conventions.md``, REP 118 for depth):

* RGB: ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8`` are accepted and returned as
  (H, W, 3) uint8 RGB.
* Depth: ``32FC1`` in metres or ``16UC1`` in millimetres, returned as (H, W)
  float32 z-depth in metres clipped to ``[0, max_range_m]``. Invalid readings
  read ``max_range_m``, the embedded camera's "no hit" value: NaN and +inf in
  ``32FC1`` and 0 in ``16UC1`` (REP 118). ``-inf`` ("too close") reads 0, so
  the onboard detector sees an obstacle at the camera rather than free space.
* Pixel centres are at ``(u + 0.5, v + 0.5)``; ROS's ``CameraInfo.K`` puts
  them at integers, so ``cx_ours = cx_ros + 0.5`` (:func:`intrinsics_from_ros_k`).

Anything malformed (unknown encoding, ``step`` too small, ``len(data) !=
step * height``, wrong dimensions) raises :class:`ImageFormatError` naming the
topic-independent problem; the node logs it and drops the frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from scannav.config import CameraConfig

RGB_ENCODINGS: dict[str, tuple[int, tuple[int, int, int]]] = {
    "rgb8": (3, (0, 1, 2)),
    "bgr8": (3, (2, 1, 0)),
    "rgba8": (4, (0, 1, 2)),
    "bgra8": (4, (2, 1, 0)),
}
"""Encoding -> (channels, indices of R, G, B)."""

DEPTH_ENCODINGS: dict[str, tuple[type, float]] = {"32FC1": (np.float32, 1.0), "16UC1": (np.uint16, 1e-3)}
"""Encoding -> (element dtype, metres per unit)."""


class ImageFormatError(ValueError):
    """A ``sensor_msgs/Image`` whose encoding, size, step or data length is unusable."""


def _pixels(msg, channels: int, dtype, what: str) -> np.ndarray:
    """(H, W, C) view of ``msg.data`` after checking dimensions, step and length."""
    h, w = int(msg.height), int(msg.width)
    if h <= 0 or w <= 0:
        raise ImageFormatError(f"{what}: empty image {w}x{h}")
    itemsize = np.dtype(dtype).itemsize
    row_bytes = w * channels * itemsize
    step = int(msg.step)
    if step < row_bytes:
        raise ImageFormatError(f"{what}: step {step} < width*bytes_per_pixel = {row_bytes} ({msg.encoding!r}, {w} px)")
    if step % itemsize:
        raise ImageFormatError(f"{what}: step {step} is not a multiple of the element size {itemsize}")
    data = msg.data
    buf = np.frombuffer(bytes(data) if isinstance(data, list) else data, dtype=np.uint8)
    if buf.size != step * h:
        raise ImageFormatError(f"{what}: data has {buf.size} bytes, expected step*height = {step}*{h} = {step * h}")
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<") if itemsize > 1 else np.dtype(dtype)
    rows = buf.reshape(h, step)[:, :row_bytes]
    return np.ascontiguousarray(rows).view(dt).reshape(h, w, channels)


def decode_rgb(msg) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an ``rgb8``/``bgr8``/``rgba8``/``bgra8`` image message."""
    enc = str(msg.encoding)
    if enc not in RGB_ENCODINGS:
        raise ImageFormatError(f"rgb image: encoding {enc!r} not supported (use one of {sorted(RGB_ENCODINGS)})")
    channels, order = RGB_ENCODINGS[enc]
    px = _pixels(msg, channels, np.uint8, "rgb image")
    return np.ascontiguousarray(px[:, :, list(order)])


def decode_depth_m(msg, max_range_m: float) -> np.ndarray:
    """(H, W) float32 z-depth in metres from a ``32FC1`` (m) or ``16UC1`` (mm) image (see module doc)."""
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise ImageFormatError(f"depth image: encoding {enc!r} not supported (use 32FC1 metres or 16UC1 millimetres)")
    dtype, scale = DEPTH_ENCODINGS[enc]
    raw = _pixels(msg, 1, dtype, "depth image")[:, :, 0]
    if dtype is np.uint16:
        depth = raw.astype(np.float32) * np.float32(scale)
        depth[raw == 0] = max_range_m
    else:
        depth = raw.astype(np.float32)
        depth[np.isnan(depth) | (depth == np.inf)] = max_range_m
        depth[depth == -np.inf] = 0.0
    return np.clip(depth, 0.0, max_range_m).astype(np.float32)


def encode_rgb(rgb: np.ndarray) -> dict:
    """Fields (height, width, encoding, is_bigendian, step, data) of an ``rgb8`` image of (H, W, 3) uint8."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {a.shape} {a.dtype}")
    h, w = a.shape[:2]
    return dict(height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w,
                data=np.ascontiguousarray(a).tobytes())


def encode_depth(depth_m: np.ndarray, encoding: str = "32FC1") -> dict:
    """Image fields of (H, W) depth in metres as ``32FC1`` (m) or ``16UC1`` (mm, rounded, saturating at 65.535 m)."""
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[:, :, 0]
    if d.ndim != 2:
        raise ValueError(f"depth_m must be (H, W) or (H, W, 1), got {np.shape(depth_m)}")
    h, w = d.shape
    if encoding == "32FC1":
        payload = d.astype("<f4")
    elif encoding == "16UC1":
        payload = np.clip(np.rint(d * 1000.0), 1, 65535).astype("<u2")  # 0 would mean "invalid"
    else:
        raise ValueError(f"depth encoding must be '32FC1' or '16UC1', got {encoding!r}")
    return dict(height=h, width=w, encoding=encoding, is_bigendian=0, step=w * payload.itemsize,
                data=payload.tobytes())


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, pixel centres at (u + 0.5, v + 0.5) (our convention)."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float


def intrinsics_from_ros_k(k, width_px: int, height_px: int) -> Intrinsics:
    """Our :class:`Intrinsics` from a row-major ROS ``CameraInfo.K`` (pixel centres at integers)."""
    km = np.asarray(k, dtype=np.float64).reshape(-1)
    if km.shape != (9,) or not np.isfinite(km).all():
        raise ValueError(f"CameraInfo.K must be 9 finite numbers, got {k!r}")
    if km[0] <= 0 or km[4] <= 0:
        raise ValueError(f"CameraInfo.K has non-positive focal length fx={km[0]}, fy={km[4]} (uncalibrated camera?)")
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"CameraInfo size must be positive, got {width_px}x{height_px}")
    return Intrinsics(int(width_px), int(height_px), float(km[0]), float(km[4]), float(km[2]) + 0.5, float(km[5]) + 0.5)


def ros_k_from_config(cfg: CameraConfig) -> list[float]:
    """Row-major ROS ``K`` for a :class:`CameraConfig` (inverse of :func:`intrinsics_from_ros_k`)."""
    return [cfg.fx_px, 0.0, cfg.cx_px - 0.5, 0.0, cfg.fy_px, cfg.cy_px - 0.5, 0.0, 0.0, 1.0]


def crop_box(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> tuple[int, int, int, int]:
    """Centred crop ``(v0, u0, h, w)`` of a ``src_hw`` image with the aspect ratio of ``dst_hw``."""
    (sh, sw), (dh, dw) = src_hw, dst_hw
    if sw * dh > dw * sh:  # source is wider: crop columns
        w = max(dw, round(sh * dw / dh))
        return 0, (sw - w) // 2, sh, w
    h = max(dh, round(sw * dh / dw))
    return (sh - h) // 2, 0, h, sw


def fit_image(img: np.ndarray, dst_hw: tuple[int, int], reduce: str) -> np.ndarray:
    """Centre-crop ``img`` (H, W[, C]) to the aspect of ``dst_hw``, then block-reduce it to ``dst_hw``.

    ``reduce`` is ``"mean"`` (RGB) or ``"min"`` (depth: the nearest surface in a
    block wins, so down-sampling never hides an obstacle). Destination pixel
    ``u`` covers source columns ``[floor(u s), floor((u + 1) s))`` with
    ``s = w_crop / w_dst``, so the continuous image maps as ``x' = (x - u0) / s``
    (see :func:`fit_intrinsics`). Up-sampling (a source smaller than ``dst_hw``)
    is refused: it would invent detail the policy never saw in training.
    """
    dh, dw = dst_hw
    sh, sw = img.shape[:2]
    if (sh, sw) == (dh, dw):
        return img
    if sh < dh or sw < dw:
        raise ImageFormatError(f"image {sw}x{sh} is smaller than the policy input {dw}x{dh}; up-sampling is not supported")
    v0, u0, h, w = crop_box((sh, sw), (dh, dw))
    if h < dh or w < dw:
        raise ImageFormatError(f"image {sw}x{sh} cropped to the policy aspect is {w}x{h} < {dw}x{dh}")
    crop = img[v0:v0 + h, u0:u0 + w]
    rows = (np.arange(dh) * h) // dh
    cols = (np.arange(dw) * w) // dw
    if reduce == "min":
        return np.minimum.reduceat(np.minimum.reduceat(crop, rows, axis=0), cols, axis=1)
    if reduce == "mean":
        s = np.add.reduceat(np.add.reduceat(crop.astype(np.float64), rows, axis=0), cols, axis=1)
        nr = np.diff(np.append(rows, h))
        nc = np.diff(np.append(cols, w))
        cnt = nr[:, None] * nc[None, :]
        mean = s / (cnt[:, :, None] if s.ndim == 3 else cnt)
        return np.clip(np.rint(mean), 0, 255).astype(img.dtype) if img.dtype == np.uint8 else mean.astype(img.dtype)
    raise ValueError(f"reduce must be 'mean' or 'min', got {reduce!r}")


def fit_intrinsics(intr: Intrinsics, dst_hw: tuple[int, int]) -> Intrinsics:
    """Intrinsics of the image :func:`fit_image` makes from an image with ``intr``."""
    dh, dw = dst_hw
    if (intr.height_px, intr.width_px) == (dh, dw):
        return intr
    v0, u0, h, w = crop_box((intr.height_px, intr.width_px), dst_hw)
    sx, sy = w / dw, h / dh
    return Intrinsics(dw, dh, intr.fx_px / sx, intr.fy_px / sy, (intr.cx_px - u0) / sx, (intr.cy_px - v0) / sy)


def camera_config_from_intrinsics(intr: Intrinsics, template: CameraConfig, *, rel_tol: float = 0.02,
                                  principal_tol_px: float = 1.0) -> CameraConfig:
    """The :class:`CameraConfig` (square pixels, centred principal point) that ``intr`` describes.

    The embedded camera and the onboard detector assume ``fx == fy`` and
    ``(cx, cy) = (W/2, H/2)``; a camera off by more than ``rel_tol`` (relative)
    or ``principal_tol_px`` raises ValueError saying which. ``template``
    supplies everything intrinsics do not (range, mount pose).
    """
    if abs(intr.fx_px - intr.fy_px) > rel_tol * intr.fx_px:
        raise ValueError(f"camera_info: fx={intr.fx_px:.3f} and fy={intr.fy_px:.3f} differ by more than "
                         f"{100 * rel_tol:.0f}%; the detector assumes square pixels")
    for name, c, half in (("cx", intr.cx_px, intr.width_px / 2), ("cy", intr.cy_px, intr.height_px / 2)):
        if abs(c - half) > principal_tol_px + 1e-9:
            raise ValueError(f"camera_info: principal point {name}={c:.3f} px (pixel-centre convention) is more "
                             f"than {principal_tol_px} px from the image centre {half:.3f}")
    f = 0.5 * (intr.fx_px + intr.fy_px)
    hfov = math.degrees(2.0 * math.atan(0.5 * intr.width_px / f))
    return replace(template, width_px=intr.width_px, height_px=intr.height_px, hfov_deg=hfov)
