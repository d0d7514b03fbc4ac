"""Episode videos: onboard RGB, colour-mapped depth and the top view side by side, reward terms as text.

:func:`fly_and_capture` flies one episode with ``record_frames=True`` and grabs
``env.render()`` (the top view, ``render_mode="rgb_array"``) at every step;
:func:`compose_frame` lays one step out as ``[RGB | depth | top view]`` with a
text strip below (step, return, this step's reward terms and their running
sums, obstacle distance); :func:`write_video` encodes MP4 (H.264 through
imageio-ffmpeg) or GIF (Pillow), atomically.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..env import rewards as R
from .episodes import EpisodeRecord, PolicyFn, fly_episode

PANEL_PX = 256
"""Height of every panel; the 64x64 images are scaled up by an integer factor (nearest neighbour)."""
TEXT_PX = 64
"""Height of the text strip under the panels."""
FORMATS = ("mp4", "gif")


@dataclass
class CapturedEpisode:
    """An episode with its onboard frames and a top view per frame."""

    record: EpisodeRecord
    """The flown episode (frames recorded: (rgb, depth, info) per observation)."""
    top_views: list[np.ndarray]
    """(h, w, 3) uint8 top view at each recorded observation."""


def fly_and_capture(env, policy: PolicyFn, seed: int | None = None, options: dict | None = None) -> CapturedEpisode:
    """Fly one episode in ``env`` (``render_mode="rgb_array"``) and keep every frame."""
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("fly_and_capture: the env must be built with render_mode='rgb_array'")
    tops: list[np.ndarray] = []

    def capture(obs, info):
        # Called once per step before the action: the top view of the state this observation was taken in.
        tops.append(env.render())
        return policy(obs, info)

    rec = fly_episode(env, capture, seed=seed, options=options, record_frames=True)
    tops.append(env.render())
    return CapturedEpisode(rec, tops)


def depth_to_rgb(depth_m: np.ndarray, max_range_m: float, cmap: str = "turbo_r") -> np.ndarray:
    """(H, W[, 1]) metres → (H, W, 3) uint8; near is red/warm, far (and no return) is dark blue."""
    import matplotlib

    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim == 3:
        d = d[:, :, 0]
    t = np.clip(d / max_range_m, 0.0, 1.0)
    return (matplotlib.colormaps[cmap](t)[:, :, :3] * 255).astype(np.uint8)


def _upscale(img: np.ndarray, height_px: int) -> np.ndarray:
    k = max(1, height_px // img.shape[0])
    out = np.repeat(np.repeat(img, k, axis=0), k, axis=1)
    if out.shape[0] != height_px:
        out = np.asarray(Image.fromarray(out).resize((round(out.shape[1] * height_px / out.shape[0]), height_px),
                                                      Image.NEAREST))
    return out


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # older Pillow: fixed-size bitmap font
        return ImageFont.load_default()


def frame_text(info: dict, step: int, sums: dict[str, float]) -> list[str]:
    """The overlay lines for one frame."""
    ret = sum(sums.values())
    now = "  ".join(f"{t} {info.get(f'reward/{t}', 0.0):+.2f}" for t in R.TERMS)
    tot = "  ".join(f"{t} {sums.get(t, 0.0):+.2f}" for t in R.TERMS)
    flags = [k for k in ("collision", "crash", "success") if info.get(k)]
    dist = info.get("obstacle_distance_m")
    dist_s = f"  obstacle {dist:.2f} m" if dist is not None and np.isfinite(dist) else ""
    return [f"step {step}  return {ret:+.2f}{dist_s}  {' '.join(flags).upper()}",
            f"this step: {now}", f"episode:   {tot}"]


def compose_frame(rgb: np.ndarray | None, depth_m: np.ndarray | None, top_view: np.ndarray, lines: Sequence[str],
                  max_range_m: float) -> np.ndarray:
    """``[RGB | depth | top view]`` over a text strip; (H, W, 3) uint8 with H, W multiples of 16."""
    panels = []
    for img, label in ((rgb, "RGB"), (None if depth_m is None else depth_to_rgb(depth_m, max_range_m), "depth")):
        if img is None:
            img = np.full((64, 64, 3), 40, np.uint8)
            label += " (not observed)"
        panels.append((_upscale(np.asarray(img, np.uint8), PANEL_PX), label))
    panels.append((_upscale(np.asarray(top_view, np.uint8), PANEL_PX), "top view"))
    width = sum(p.shape[1] for p, _ in panels) + 4 * (len(panels) - 1)
    height = PANEL_PX + TEXT_PX
    width16, height16 = -(-width // 16) * 16, -(-height // 16) * 16
    canvas = Image.new("RGB", (width16, height16), (20, 20, 20))
    draw = ImageDraw.Draw(canvas)
    font = _font(12)
    x = 0
    for p, label in panels:
        canvas.paste(Image.fromarray(p), (x, 0))
        draw.text((x + 4, 4), label, fill=(255, 255, 255), font=font, stroke_width=2, stroke_fill=(0, 0, 0))
        x += p.shape[1] + 4
    for k, line in enumerate(lines):
        draw.text((6, PANEL_PX + 4 + 18 * k), line, fill=(235, 235, 235), font=font)
    return np.asarray(canvas)


def episode_frames(cap: CapturedEpisode, max_range_m: float) -> list[np.ndarray]:
    """All composed frames of a captured episode."""
    sums = {t: 0.0 for t in R.TERMS}
    frames = []
    for step, ((rgb, depth, info), top) in enumerate(zip(cap.record.frames, cap.top_views)):
        if step > 0:
            for t in R.TERMS:
                sums[t] += float(info.get(f"reward/{t}", 0.0))
        frames.append(compose_frame(rgb, depth, top, frame_text(info, step, sums), max_range_m))
    return frames


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 4.0, fmt: str | None = None) -> Path:
    """Encode ``frames`` (same-size (H, W, 3) uint8) as MP4 or GIF (by ``fmt`` or the suffix), atomically."""
    path = Path(path)
    fmt = fmt or path.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise ValueError(f"video format must be one of {FORMATS}, got {fmt!r}")
    if not frames:
        raise ValueError("write_video: no frames")
    if not path.parent.is_dir():
        raise ValueError(f"output folder does not exist: {path.parent}")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".{fmt}", dir=path.parent)
    os.close(fd)
    try:
        if fmt == "gif":
            imgs = [Image.fromarray(f) for f in frames]
            imgs[0].save(tmp, save_all=True, append_images=imgs[1:], duration=int(round(1000 / fps)), loop=0)
        else:
            import imageio.v2 as imageio

            with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    pixelformat="yuv420p", macro_block_size=16, quality=8) as w:
                for f in frames:
                    w.append_data(np.asarray(f, np.uint8))
        from .evaluate import file_mode

        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def play_to_folder(policy, env, seed: int, out: str | Path, stochastic: bool = False, fmt: str = "mp4",
                   fps: float = 4.0, map3d_voxel_m: float | None = None) -> tuple[EpisodeRecord, list[str]]:
    """What ``scannav play`` writes: fly one episode of ``env`` (``render_mode="rgb_array"``) with ``policy``
    (its mean, or ``stochastic`` samples seeded ``seed``), showing a progress bar, and write
    ``<course>_<policy>_seed<seed>.<fmt>`` and, with ``map3d_voxel_m``, the fused-depth 3-D map (PLY, HTML,
    PNG) into ``out`` (staged: all or nothing).

    Returns the episode record and the names of the files written."""
    from tqdm import tqdm

    from .evaluate import policy_fn_for, staged_output

    stem = f"{env.course.name}_{policy.name}_seed{seed}"
    fn = policy_fn_for(policy, stochastic, seed)
    with staged_output(out) as tmp:
        with tqdm(total=env.task.max_steps, desc=f"fly {env.course.name}", unit="step", dynamic_ncols=True) as bar:
            def stepping(obs, info):
                bar.update(1)
                return fn(obs, info)

            cap = fly_and_capture(env, stepping, seed=seed)
        rec = cap.record
        frames = episode_frames(cap, env.cfg.world.camera.max_range_m)
        video = write_video(frames, tmp / f"{stem}.{fmt}", fps=fps, fmt=fmt)
        written = [video.name]
        if map3d_voxel_m is not None:
            from .map3d import fuse_episode, write_map3d

            cloud = fuse_episode(rec, env.cfg.world.camera, map3d_voxel_m)
            written += [p.name for p in write_map3d(cloud, rec.path_world_m, tmp, f"{stem}_map3d",
                                                    f"{env.course.name}: {policy.name} (fused depth, "
                                                    f"{map3d_voxel_m:g} m voxels)")]
    return rec, written
