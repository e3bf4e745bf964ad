"""Rendering: robots as heading triangles, sensing links and trails, as ``uint8`` images.

Drawn with Pillow (the ``plot`` extra), imported lazily with a clear message when
missing. The renderer reads positions and headings handed to it and never touches the
simulation; it can also draw a recorded :class:`~swarm_env.sim.Trajectory`
(:func:`trajectory_frames`), and :func:`save_video` writes frames to GIF (Pillow) or MP4
(imageio with ffmpeg, if installed).
"""

from __future__ import annotations

import os
import warnings
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SwarmRenderer", "draw_swarm", "trajectory_frames", "save_video", "require_pillow"]

BACKGROUND = (250, 250, 250)
LINK = (150, 180, 215)
TRAIL = (185, 185, 185)
ROBOT = (31, 119, 180)
START = (214, 39, 40)
GRID = (232, 232, 232)


def require_pillow():
    """Import Pillow's drawing modules or raise an ImportError saying what to install."""
    try:
        from PIL import Image, ImageDraw
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("rendering needs Pillow: pip install 'swarm_env[plot]'") from exc
    return Image, ImageDraw


def _view(points: np.ndarray, min_half: float) -> tuple[np.ndarray, float]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = max(0.5 * float(np.max(hi - lo)) * 1.1, min_half)
    return centre, half


def draw_swarm(
    pos: np.ndarray,
    beta: np.ndarray,
    *,
    sensing_range: float,
    diameter: float,
    trails: np.ndarray | None = None,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    size: int = 600,
    view: tuple[np.ndarray, float] | None = None,
    links: bool = True,
    walls: np.ndarray | None = None,
) -> np.ndarray:
    """One frame ``uint8 (size, size, 3)`` of a swarm.

    Args:
        pos: positions ``(N, 2)`` [m]; beta: headings ``(N,)`` [rad].
        sensing_range: pairs closer than this are joined by a link [m].
        diameter: robot diameter, the triangle size [m].
        trails: optional past positions ``(T, N, 2)`` drawn as grey paths.
        start: optional initial ``(pos, beta)`` drawn in red.
        view: ``(centre (2,), half-width)`` in metres; default fits everything drawn.
        walls: optional wall segments ``(L, 4)``: ``x1, y1, x2, y2`` [m].
    """
    Image, ImageDraw = require_pillow()
    pts = [pos] + ([trails.reshape(-1, 2)] if trails is not None and len(trails) else [])
    if start is not None:
        pts.append(start[0])
    if walls is not None and len(walls):
        pts.append(np.asarray(walls, float).reshape(-1, 2))
    centre, half = view if view is not None else _view(np.concatenate(pts), 1.2 * sensing_range)
    scale = size / (2.0 * half)

    def px(p: np.ndarray) -> np.ndarray:
        q = (p - centre) * scale + size / 2.0
        q[..., 1] = size - q[..., 1]  # y up
        return q

    img = Image.new("RGB", (size, size), BACKGROUND)
    draw = ImageDraw.Draw(img)
    # 1 m grid
    step = 1.0 if half < 15 else 10.0 ** np.floor(np.log10(half))
    for g in np.arange(np.floor((centre[0] - half) / step), np.ceil((centre[0] + half) / step) + 1) * step:
        x = px(np.array([g, 0.0]))[0]
        draw.line([(x, 0), (x, size)], fill=GRID)
    for g in np.arange(np.floor((centre[1] - half) / step), np.ceil((centre[1] + half) / step) + 1) * step:
        y = px(np.array([0.0, g]))[1]
        draw.line([(0, y), (size, y)], fill=GRID)
    if trails is not None and len(trails) > 1:
        tp = px(trails.astype(float))
        for i in range(tp.shape[1]):
            draw.line([tuple(p) for p in tp[:, i]], fill=TRAIL, width=1)
    n = len(pos)
    if links and n > 1 and n <= 2000:
        from .sensing import sense

        sn = sense(pos, 0.0, sensing_range, k=min(n - 1, 12))
        ends = px(pos[:, None, :] + sn.nearest)
        p0 = px(pos.copy())
        mask = sn.nearest_mask
        for i, j in zip(*np.nonzero(mask), strict=True):
            draw.line([tuple(p0[i]), tuple(ends[i, j])], fill=LINK, width=1)
    r = max(0.5 * diameter * scale * 0.95, 3.0)  # the heading triangle inside the body
    local = np.array([[1.0, 0.0], [-0.7, 0.6], [-0.7, -0.6]])

    def triangles(p: np.ndarray, b: np.ndarray, colour) -> None:
        c, s = np.cos(b)[:, None], np.sin(b)[:, None]
        vx = local[:, 0] * c - local[:, 1] * s
        vy = local[:, 0] * s + local[:, 1] * c
        q = px(p.copy())
        for k in range(len(p)):
            poly = [(q[k, 0] + r * vx[k, m], q[k, 1] - r * vy[k, m]) for m in range(3)]
            draw.polygon(poly, fill=colour, outline=(20, 20, 20))

    body = 0.5 * diameter * scale  # the bodies, discs of the collision diameter
    if body >= 2.0:
        for q in px(np.asarray(pos, float).copy()):
            draw.ellipse([q[0] - body, q[1] - body, q[0] + body, q[1] + body], outline=ROBOT)
    if walls is not None:
        for x1, y1, x2, y2 in walls:
            a, b = px(np.array([x1, y1], float)), px(np.array([x2, y2], float))
            draw.line([tuple(a), tuple(b)], fill=(20, 20, 20), width=3)
    if start is not None:
        triangles(np.asarray(start[0], float), np.asarray(start[1], float), START)
    triangles(np.asarray(pos, float), np.asarray(beta, float), ROBOT)
    return np.asarray(img, dtype=np.uint8)


class SwarmRenderer:
    """Keeps a bounded trail of recorded poses and draws frames of it.

    ``record`` is called by the environment after each reset and step; ``frame`` draws
    the latest pose. In ``human`` mode ``show`` displays frames in a matplotlib window
    where a display exists, and warns once (drawing nothing) where none does.
    """

    def __init__(self, config: Any, *, human: bool = False, trail: int = 400, size: int = 600):
        self.sr = config.swarm.sr
        self.diameter = config.robot.diameter
        from .engine import static_bodies

        geo = static_bodies(config, 1)[0]
        self.walls = geo[geo[:, 0] == 1, 1:5] if len(geo) else None
        self.size = size
        self.human = human
        self.trail: deque = deque(maxlen=trail)
        self.start: tuple[np.ndarray, np.ndarray] | None = None
        self._fig = None
        self._warned = False

    def reset(self) -> None:
        self.trail.clear()
        self.start = None

    def record(self, pos: np.ndarray, beta: np.ndarray) -> None:
        pos = np.array(pos, dtype=float)
        beta = np.array(beta, dtype=float)
        if self.start is None:
            self.start = (pos, beta)
        self.trail.append((pos, beta))

    def frame(self) -> np.ndarray:
        if not self.trail:
            raise RuntimeError("render() before reset()")
        pos, beta = self.trail[-1]
        trails = np.stack([p for p, _ in self.trail])
        return draw_swarm(pos, beta, sensing_range=self.sr, diameter=self.diameter,
                          trails=trails, start=self.start, size=self.size, walls=self.walls)

    def show(self, frame: np.ndarray) -> None:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            if not self._warned:
                warnings.warn("render_mode='human' needs a display; none found, nothing is shown",
                              stacklevel=3)
                self._warned = True
            return
        import matplotlib.pyplot as plt  # pragma: no cover - needs a display

        if self._fig is None:  # pragma: no cover
            self._fig, ax = plt.subplots()
            self._im = ax.imshow(frame)
            ax.set_axis_off()
            plt.ion()
            plt.show(block=False)
        self._im.set_data(frame)  # pragma: no cover
        self._fig.canvas.draw_idle()  # pragma: no cover
        plt.pause(0.001)  # pragma: no cover

    def close(self) -> None:
        if self._fig is not None:  # pragma: no cover - needs a display
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None


def trajectory_frames(traj: Any, *, every: int = 10, size: int = 500, trail: int = 300) -> list[np.ndarray]:
    """Frames of a recorded trajectory, one every ``every`` samples, in a fixed view."""
    cfg = traj.config
    sr = cfg["swarm"]["sensing_range"] or 1.2 * cfg["swarm"]["delta"]
    pos = traj.pos
    view = _view(pos.reshape(-1, 2), 1.2 * sr)
    frames = []
    for k in range(0, len(traj.t), every):
        lo = max(0, k - trail)
        frames.append(draw_swarm(pos[k], traj.beta[k], sensing_range=sr, diameter=cfg["robot"]["diameter"],
                                 trails=pos[lo : k + 1], start=(pos[0], traj.beta[0]), size=size, view=view))
    return frames


def save_video(frames: list[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """Write frames to ``.gif`` (Pillow) or ``.mp4`` (needs ``imageio`` with ffmpeg)."""
    path = Path(path)
    if not frames:
        raise ValueError("save_video: no frames")
    if path.suffix.lower() == ".gif":
        Image, _ = require_pillow()
        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
        return path
    if path.suffix.lower() == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError as exc:
            raise ImportError("MP4 needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg; "
                              "or save as .gif") from exc
        imageio.mimsave(path, frames, fps=fps)
        return path
    raise ValueError(f"save_video: unknown format {path.suffix!r}; allowed .gif, .mp4")


def record_episode(env: Any, policy: Any, path: str | Path, *, seed: int | None = None,
                   every: int = 4, fps: int = 25) -> Path:
    """Roll out ``policy`` (a dict-call policy) in an ``rgb_array`` env and save a video."""
    if env.render_mode != "rgb_array":
        raise ValueError("record_episode needs an env with render_mode='rgb_array'")
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    k = 0
    while env.agents:
        obs, *_ = env.step(policy(obs))
        k += 1
        if k % every == 0:
            frames.append(env.render())
    return save_video(frames, path, fps=fps)


__all__ += ["record_episode"]
