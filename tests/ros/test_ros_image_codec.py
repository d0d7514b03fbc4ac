"""Image decoding/encoding and fitting to the policy size (no ROS needed)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from scannav.config import CameraConfig
from scannav.ros.image_codec import (ImageFormatError, Intrinsics, camera_config_from_intrinsics, crop_box,
                                     decode_depth_m, decode_rgb, encode_depth, encode_rgb, fit_image,
                                     fit_intrinsics, intrinsics_from_ros_k, ros_k_from_config)


def _msg(arr: np.ndarray, encoding: str, pad: int = 0, bigendian: bool = False) -> SimpleNamespace:
    """A duck-typed sensor_msgs/Image with ``pad`` junk bytes at the end of each row."""
    h, w = arr.shape[:2]
    a = arr.astype(arr.dtype.newbyteorder(">" if bigendian else "<"))
    rows = a.reshape(h, -1).view(np.uint8).reshape(h, -1)
    junk = np.full((h, pad), 0xAB, np.uint8)
    data = np.concatenate([rows, junk], axis=1).tobytes()
    return SimpleNamespace(height=h, width=w, encoding=encoding, is_bigendian=int(bigendian),
                           step=rows.shape[1] + pad, data=data)


@pytest.mark.parametrize("pad", [0, 7])
def test_rgb_encodings_decode_to_rgb(pad):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    alpha = rng.integers(0, 256, (5, 7, 1), dtype=np.uint8)
    cases = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1], "rgba8": np.concatenate([rgb, alpha], 2),
             "bgra8": np.concatenate([rgb[:, :, ::-1], alpha], 2)}
    for enc, raw in cases.items():
        out = decode_rgb(_msg(np.ascontiguousarray(raw), enc, pad))
        assert out.dtype == np.uint8 and out.shape == (5, 7, 3)
        np.testing.assert_array_equal(out, rgb, err_msg=enc)


def test_encode_rgb_round_trip():
    rgb = np.random.default_rng(1).integers(0, 256, (4, 6, 3), dtype=np.uint8)
    np.testing.assert_array_equal(decode_rgb(SimpleNamespace(**encode_rgb(rgb))), rgb)


@pytest.mark.parametrize("bigendian", [False, True])
def test_depth_32fc1_special_values(bigendian):
    d = np.array([[1.5, np.nan, np.inf], [-np.inf, 12.0, 0.25]], np.float32)
    out = decode_depth_m(_msg(d, "32FC1", pad=4, bigendian=bigendian), max_range_m=10.0)
    # REP 118: NaN and +inf carry no return -> max range; -inf is "too close" -> 0; beyond range clips.
    np.testing.assert_array_equal(out, np.array([[1.5, 10.0, 10.0], [0.0, 10.0, 0.25]], np.float32))


def test_depth_16uc1_millimetres():
    mm = np.array([[0, 1, 1500], [9999, 10001, 65535]], np.uint16)
    out = decode_depth_m(_msg(mm, "16UC1"), max_range_m=10.0)
    np.testing.assert_allclose(out, [[10.0, 0.001, 1.5], [9.999, 10.0, 10.0]], rtol=0, atol=1e-6)


@pytest.mark.parametrize("encoding", ["32FC1", "16UC1"])
def test_encode_depth_round_trip(encoding):
    d = np.random.default_rng(2).uniform(0.1, 9.9, (6, 5)).astype(np.float32)
    out = decode_depth_m(SimpleNamespace(**encode_depth(d, encoding)), 10.0)
    np.testing.assert_allclose(out, d, atol=5e-4 if encoding == "16UC1" else 0.0)


def test_malformed_images_are_rejected_with_a_reason():
    good = _msg(np.zeros((4, 4, 3), np.uint8), "rgb8")
    bad = {
        "encoding": (dict(encoding="mono8"), "encoding 'mono8'"),
        "step small": (dict(step=11), "step 11"),
        "short data": (dict(data=good.data[:-1]), "data has 47 bytes"),
        "long data": (dict(data=good.data + b"x"), "data has 49 bytes"),
        "empty": (dict(width=0, step=0, data=b""), "empty image"),
        "height lies": (dict(height=5), r"expected step\*height = 12\*5"),
    }
    for name, (change, text) in bad.items():
        with pytest.raises(ImageFormatError, match=text):
            decode_rgb(SimpleNamespace(**{**vars(good), **change}))
    d = _msg(np.zeros((2, 2), np.float32), "32FC1")
    with pytest.raises(ImageFormatError, match="multiple of the element size"):
        decode_depth_m(SimpleNamespace(**{**vars(d), "step": 10, "data": b"\0" * 20}), 10.0)
    with pytest.raises(ImageFormatError, match="encoding 'rgb8'"):
        decode_depth_m(good, 10.0)


def _brute_reduce(img, dst_hw, fn):
    """Reference: loop over destination pixels, reduce the source block of the crop (fit_image's doc)."""
    v0, u0, h, w = crop_box(img.shape[:2], dst_hw)
    crop = img[v0:v0 + h, u0:u0 + w].astype(np.float64)
    dh, dw = dst_hw
    out = np.empty((dh, dw) + img.shape[2:])
    for v in range(dh):
        for u in range(dw):
            r0, r1 = math.floor(v * h / dh), math.floor((v + 1) * h / dh)
            c0, c1 = math.floor(u * w / dw), math.floor((u + 1) * w / dw)
            out[v, u] = fn(crop[r0:r1, c0:c1].reshape(-1, *img.shape[2:]), axis=0)
    return out


@pytest.mark.parametrize("src_hw", [(480, 640), (100, 70), (128, 128), (64, 64)])
def test_fit_image_matches_brute_force(src_hw):
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.2, 10.0, src_hw).astype(np.float32)
    rgb = rng.integers(0, 256, src_hw + (3,), dtype=np.uint8)
    np.testing.assert_array_equal(fit_image(depth, (64, 64), "min"),
                                  _brute_reduce(depth, (64, 64), np.min).astype(np.float32))
    ref = np.clip(np.rint(_brute_reduce(rgb, (64, 64), np.mean)), 0, 255)
    np.testing.assert_array_equal(fit_image(rgb, (64, 64), "mean"), ref)


def test_fit_image_refuses_upsampling():
    with pytest.raises(ImageFormatError, match="smaller than the policy input"):
        fit_image(np.zeros((32, 32), np.float32), (64, 64), "min")


def test_fitted_intrinsics_keep_the_rays():
    """A destination pixel centre must see the same ray as the source point it maps to."""
    src = Intrinsics(640, 480, 300.0, 310.0, 322.0, 236.0)
    dst = fit_intrinsics(src, (64, 64))
    v0, u0, h, w = crop_box((480, 640), (64, 64))
    s_u, s_v = w / 64, h / 64
    for u in (0, 17, 63):
        x_src = u0 + (u + 0.5) * s_u  # continuous source coordinate of the destination pixel centre
        assert ((u + 0.5) - dst.cx_px) / dst.fx_px == pytest.approx((x_src - src.cx_px) / src.fx_px, rel=1e-12)
    for v in (0, 40, 63):
        y_src = v0 + (v + 0.5) * s_v
        assert ((v + 0.5) - dst.cy_px) / dst.fy_px == pytest.approx((y_src - src.cy_px) / src.fy_px, rel=1e-12)


def test_camera_config_round_trips_through_ros_k():
    cfg = CameraConfig(width_px=64, height_px=48, hfov_deg=80.0)
    intr = intrinsics_from_ros_k(ros_k_from_config(cfg), 64, 48)
    assert (intr.cx_px, intr.cy_px) == (32.0, 24.0)  # ROS K has (W-1)/2; our centres are at u + 0.5
    back = camera_config_from_intrinsics(intr, CameraConfig())
    assert (back.width_px, back.height_px) == (64, 48)
    assert back.hfov_deg == pytest.approx(80.0, abs=1e-9)


def test_gazebo_style_camera_info_fits_to_64():
    # Gazebo's camera plugin writes cx = (W + 1) / 2; a 640x480, 90 deg camera has fx = 320.
    k = [320.0, 0, 320.5, 0, 320.0, 240.5, 0, 0, 1]
    intr = fit_intrinsics(intrinsics_from_ros_k(k, 640, 480), (64, 64))
    cfg = camera_config_from_intrinsics(intr, CameraConfig())
    # The centre 480x480 crop of a 90 deg, 640 px wide image spans 2 atan(240 / 320).
    assert cfg.hfov_deg == pytest.approx(math.degrees(2 * math.atan(240 / 320)), abs=1e-9)
    assert (cfg.width_px, cfg.height_px) == (64, 64)


def test_intrinsics_that_do_not_fit_the_pinhole_model_are_rejected():
    tmpl = CameraConfig()
    with pytest.raises(ValueError, match="square pixels"):
        camera_config_from_intrinsics(Intrinsics(64, 64, 32.0, 40.0, 32.0, 32.0), tmpl)
    with pytest.raises(ValueError, match="cx=35.000"):
        camera_config_from_intrinsics(Intrinsics(64, 64, 32.0, 32.0, 35.0, 32.0), tmpl)
    with pytest.raises(ValueError, match="non-positive focal length"):
        intrinsics_from_ros_k([0.0] * 9, 64, 64)
