"""Rendering: robots as heading triangles, sensing links and trails, as ``uint8`` images.

Drawn with Pillow (the ``plot`` extra), imported lazily with a clear message when
missing. The renderer reads positions and headings handed to it and never touches the
simulation; it can also draw a recorded :class:`~swarm_env.sim.Trajectory`
(:func:`trajectory_frames`), and :func:`save_video` writes frames to GIF (Pillow) or MP4
(imageio with ffmpeg, if installed).

The scene of a scenario is drawn with the swarm: obstacle discs (brown) and walls
(black), the goal region's outline (green), the scripted leader's path (dashed, light
orange) with the leader itself in orange, failed (stopped) robots in grey; robots absent
from the episode are not drawn at all. A frame of the paper's scenarios (no static body
but the arena's walls, no leader, no goal) is drawn exactly as before these were added.
"""

from __future__ import annotations

import math
import os
import warnings
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SwarmRenderer", "draw_swarm", "frame_view", "pixel", "split_geo", "leader_path",
           "trajectory_scene", "trajectory_frames", "save_video", "require_pillow"]

BACKGROUND = (250, 250, 250)
LINK = (150, 180, 215)
TRAIL = (185, 185, 185)
ROBOT = (31, 119, 180)
START = (214, 39, 40)
GRID = (232, 232, 232)
WALL = (20, 20, 20)
#: the scripted leader (its triangle and body) and its trail
LEADER = (255, 127, 14)
#: the leader's triangle is this much larger than the others'
LEADER_GROW = 1.5
#: the leader's scripted path (dashed)
LEADER_PATH = (255, 187, 120)
#: a recorded leader's path is drawn this share of the recorded span beyond its end
PATH_AHEAD = 0.25
#: failed robots (``ROLE_STOPPED``): still bodies, no longer members
STOPPED = (127, 127, 127)
#: static disc obstacles (filled) and their outline
OBSTACLE = (140, 86, 75)
OBSTACLE_EDGE = (90, 55, 48)
#: the goal region's outline
GOAL = (44, 160, 44)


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


def split_geo(geo: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The static bodies ``geo`` ``(G, 5)`` (:attr:`SwarmState.geo` of one world) as
    ``(walls (L, 4): x1, y1, x2, y2, discs (D, 3): x, y, radius)``, each ``None`` if empty."""
    from .kernel import GEO_DISC, GEO_WALL

    if geo is None or len(geo) == 0:
        return None, None
    geo = np.asarray(geo, dtype=float)
    walls = geo[geo[:, 0] == GEO_WALL, 1:5]
    discs = geo[geo[:, 0] == GEO_DISC, 1:4]
    return (walls if len(walls) else None), (discs if len(discs) else None)


def leader_path(scenario: Any, t0: float = 0.0, t1: float | None = None, n: int = 721) -> np.ndarray:
    """Points ``(n, 2)`` of the scripted leader's path (:func:`swarm_env.controllers.path_point`)
    of a :class:`~swarm_env.config.ScenarioParams` (or its dict) from ``t0`` to ``t1`` [s];
    ``t1 = None``: one period of the path, ``t0 + 2π/Ω``."""
    from .config import LEADER_PATHS, ScenarioParams
    from .controllers import path_point

    if isinstance(scenario, dict):
        scenario = ScenarioParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in scenario.items()})
    kind = LEADER_PATHS.index(scenario.leader_path)
    a, omega = scenario.leader_path_size, scenario.leader_rate
    if t1 is None:
        t1 = t0 + 2.0 * math.pi / omega
    return np.array([path_point(float(t), kind, a, omega)[:2] for t in np.linspace(t0, t1, n)])


def _present(roles: np.ndarray | None, n: int) -> np.ndarray | None:
    """The robots to draw (all but ``ROLE_ABSENT``), or ``None`` where every one is."""
    from .dynamics import ROLE_ABSENT

    if roles is None:
        return None
    keep = np.asarray(roles) != ROLE_ABSENT
    if keep.shape != (n,):
        raise ValueError(f"draw_swarm: roles must have shape ({n},), got {keep.shape}")
    return None if keep.all() else keep


def frame_view(
    pos: np.ndarray,
    *,
    sensing_range: float,
    trails: np.ndarray | None = None,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    walls: np.ndarray | None = None,
    roles: np.ndarray | None = None,
    discs: np.ndarray | None = None,
    goal: tuple[float, float, float] | None = None,
    path: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """The view ``(centre (2,), half-width)`` [m] that :func:`draw_swarm` fits to what it
    draws (the same arguments); absent robots do not count."""
    keep = _present(roles, len(pos))
    if keep is not None:
        pos = pos[keep]
        trails = trails[:, keep] if trails is not None else None
        start = (start[0][keep], start[1][keep]) if start is not None else None
    pts = [pos] + ([trails.reshape(-1, 2)] if trails is not None and len(trails) else [])
    if start is not None:
        pts.append(start[0])
    if walls is not None and len(walls):
        pts.append(np.asarray(walls, float).reshape(-1, 2))
    if discs is not None and len(discs):
        d = np.asarray(discs, float)
        pts.append(np.concatenate([d[:, :2] - d[:, 2:3], d[:, :2] + d[:, 2:3]]))
    if goal is not None:
        gx, gy, gr = goal
        pts.append(np.array([[gx - gr, gy - gr], [gx + gr, gy + gr]], float))
    if path is not None and len(path):
        pts.append(np.asarray(path, float))
    return _view(np.concatenate(pts), 1.2 * sensing_range)


def pixel(p: np.ndarray, view: tuple[np.ndarray, float], size: int) -> np.ndarray:
    """Image coordinates ``(..., 2)`` (column, row; float) of points ``p`` [m] in a frame of
    ``size`` pixels drawn with ``view`` (:func:`frame_view`)."""
    centre, half = view
    q = (np.asarray(p, float) - centre) * (size / (2.0 * half)) + size / 2.0
    q[..., 1] = size - q[..., 1]  # y up
    return q


def _dashed(draw: Any, pts: np.ndarray, fill, dash: float = 8.0, width: int = 1) -> None:
    """A dashed polyline through pixel points ``pts`` ``(P, 2)``: dashes and gaps of ``dash`` px."""
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    on = (np.floor(0.5 * (s[:-1] + s[1:]) / dash) % 2) == 0
    run: list[tuple[float, float]] = []
    for k in range(len(seg)):
        if on[k]:
            if not run:
                run.append(tuple(pts[k]))
            run.append(tuple(pts[k + 1]))
        elif run:
            draw.line(run, fill=fill, width=width)
            run = []
    if run:
        draw.line(run, fill=fill, width=width)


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
    roles: np.ndarray | None = None,
    discs: np.ndarray | None = None,
    goal: tuple[float, float, float] | None = None,
    path: np.ndarray | None = None,
) -> np.ndarray:
    """One frame ``uint8 (size, size, 3)`` of a swarm.

    Args:
        pos: positions ``(N, 2)`` [m]; beta: headings ``(N,)`` [rad].
        sensing_range: pairs closer than this are joined by a link [m].
        diameter: robot diameter, the triangle size [m].
        trails: optional past positions ``(T, N, 2)`` drawn as grey paths.
        start: optional initial ``(pos, beta)`` drawn in red.
        view: ``(centre (2,), half-width)`` in metres; default fits everything drawn
            (:func:`frame_view`).
        walls: optional wall segments ``(L, 4)``: ``x1, y1, x2, y2`` [m].
        roles: optional ``ROLE_*`` of each robot ``(N,)`` (:mod:`swarm_env.dynamics`): the
            leader is drawn in orange, stopped robots in grey, absent ones not at all.
        discs: optional disc obstacles ``(D, 3)``: ``x, y, radius`` [m], filled brown.
        goal: optional goal region ``(x, y, radius)`` [m], a green outline.
        path: optional points ``(P, 2)`` [m] of the leader's scripted path, dashed.
    """
    Image, ImageDraw = require_pillow()
    keep = _present(roles, len(pos))
    if keep is not None:  # absent robots: not drawn, not in the view, no links
        pos, beta, roles = np.asarray(pos)[keep], np.asarray(beta)[keep], np.asarray(roles)[keep]
        trails = trails[:, keep] if trails is not None else None
        start = (np.asarray(start[0])[keep], np.asarray(start[1])[keep]) if start is not None else None
    if view is None:
        view = frame_view(pos, sensing_range=sensing_range, trails=trails, start=start, walls=walls,
                          discs=discs, goal=goal, path=path)
    centre, half = view
    scale = size / (2.0 * half)

    def px(p: np.ndarray) -> np.ndarray:
        q = (p - centre) * scale + size / 2.0
        q[..., 1] = size - q[..., 1]  # y up
        return q

    from .dynamics import ROLE_LEADER, ROLE_STOPPED

    leader = stopped = None
    if roles is not None:
        r_ = np.asarray(roles)
        leader = r_ == ROLE_LEADER if np.any(r_ == ROLE_LEADER) else None
        stopped = r_ == ROLE_STOPPED if np.any(r_ == ROLE_STOPPED) else None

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
    if goal is not None:
        gx, gy, gr = goal
        c, rad = px(np.array([gx, gy], float)), gr * scale
        draw.ellipse([c[0] - rad, c[1] - rad, c[0] + rad, c[1] + rad], outline=GOAL, width=2)
    if trails is not None and len(trails) > 1:
        tp = px(trails.astype(float))
        for i in range(tp.shape[1]):
            lead = leader is not None and leader[i]
            draw.line([tuple(p) for p in tp[:, i]], fill=LEADER if lead else TRAIL, width=1)
    n = len(pos)
    if links and n > 1 and n <= 2000:
        from .sensing import sense

        sn = sense(pos, 0.0, sensing_range, k=min(n - 1, 12))
        ends = px(pos[:, None, :] + sn.nearest)
        p0 = px(pos.copy())
        mask = sn.nearest_mask
        for i, j in zip(*np.nonzero(mask), strict=True):
            draw.line([tuple(p0[i]), tuple(ends[i, j])], fill=LINK, width=1)
    if path is not None and len(path) > 1:  # over the trails: the leader's own runs along it
        _dashed(draw, px(np.asarray(path, float).copy()), LEADER_PATH, dash=max(4.0, size / 75.0))
    if discs is not None:
        for cx, cy, rad in np.asarray(discs, float):
            c, rp = px(np.array([cx, cy])), rad * scale
            draw.ellipse([c[0] - rp, c[1] - rp, c[0] + rp, c[1] + rp], fill=OBSTACLE, outline=OBSTACLE_EDGE)
    r = max(0.5 * diameter * scale * 0.95, 3.0)  # the heading triangle inside the body
    local = np.array([[1.0, 0.0], [-0.7, 0.6], [-0.7, -0.6]])

    def triangles(p: np.ndarray, b: np.ndarray, colour, grow: float = 1.0) -> None:
        c, s = np.cos(b)[:, None], np.sin(b)[:, None]
        vx = local[:, 0] * c - local[:, 1] * s
        vy = local[:, 0] * s + local[:, 1] * c
        q = px(p.copy())
        rr = r * grow
        for k in range(len(p)):
            poly = [(q[k, 0] + rr * vx[k, m], q[k, 1] - rr * vy[k, m]) for m in range(3)]
            draw.polygon(poly, fill=colour, outline=(20, 20, 20))

    body = 0.5 * diameter * scale  # the bodies, discs of the collision diameter
    if body >= 2.0:
        for k, q in enumerate(px(np.asarray(pos, float).copy())):
            if leader is not None and leader[k]:  # a ring of twice the width
                draw.ellipse([q[0] - body, q[1] - body, q[0] + body, q[1] + body], outline=LEADER, width=2)
                continue
            colour = STOPPED if stopped is not None and stopped[k] else ROBOT
            draw.ellipse([q[0] - body, q[1] - body, q[0] + body, q[1] + body], outline=colour)
    if walls is not None:
        for x1, y1, x2, y2 in walls:
            a, b = px(np.array([x1, y1], float)), px(np.array([x2, y2], float))
            draw.line([tuple(a), tuple(b)], fill=WALL, width=3)
    if start is not None:
        triangles(np.asarray(start[0], float), np.asarray(start[1], float), START)
    p_all, b_all = np.asarray(pos, float), np.asarray(beta, float)
    if leader is None and stopped is None:
        triangles(p_all, b_all, ROBOT)
    else:
        other = np.zeros(n, bool)
        for mask in (leader, stopped):
            if mask is not None:
                other |= mask
        triangles(p_all[~other], b_all[~other], ROBOT)
        for mask, colour, grow in ((stopped, STOPPED, 1.0), (leader, LEADER, LEADER_GROW)):
            if mask is not None:
                triangles(p_all[mask], b_all[mask], colour, grow)
    return np.asarray(img, dtype=np.uint8)


class SwarmRenderer:
    """Keeps a bounded trail of recorded poses and draws frames of it.

    ``record`` is called by the environment after each reset and step; ``frame`` draws
    the latest pose. In ``human`` mode ``show`` displays frames in a matplotlib window
    where a display exists, and warns once (drawing nothing) where none does.

    Built from a :class:`~swarm_env.config.TaskParams` it draws the task's scene too: the
    goal region and the leader's scripted path (one period) from its ``ScenarioParams``,
    and, from what ``record`` is given, the robots' roles and the world's static bodies
    (``SwarmState.geo``). Built from a bare :class:`~swarm_env.config.SwarmConfig` it
    draws the swarm and the arena's walls only.
    """

    def __init__(self, config: Any, *, human: bool = False, trail: int = 400, size: int = 600):
        from .config import TaskParams

        task = config if isinstance(config, TaskParams) else None
        if task is not None:
            config = task.config
        self.sr = config.swarm.sr
        self.diameter = config.robot.diameter
        from .engine import static_bodies

        geo = static_bodies(config, 1)[0]
        self.walls = geo[geo[:, 0] == 1, 1:5] if len(geo) else None
        self.discs: np.ndarray | None = None
        self.goal: tuple[float, float, float] | None = None
        self.path: np.ndarray | None = None
        if task is not None:
            sc = task.scenario
            if sc.has_goal:
                self.goal = (float(sc.goal_distance), 0.0, float(sc.goal_radius))
            if sc.has_leader:
                self.path = leader_path(sc)
        self.roles: np.ndarray | None = None
        #: the view of the last frame drawn (``(centre, half-width)`` [m]; :func:`pixel`)
        self.view: tuple[np.ndarray, float] | None = None
        self.size = size
        self.human = human
        self.trail: deque = deque(maxlen=trail)
        self.start: tuple[np.ndarray, np.ndarray] | None = None
        self._fig = None
        self._warned = False

    def reset(self) -> None:
        self.trail.clear()
        self.start = None
        self.roles = None

    def record(self, pos: np.ndarray, beta: np.ndarray, roles: np.ndarray | None = None,
               geo: np.ndarray | None = None) -> None:
        """Add a pose: positions ``(N, 2)``, headings ``(N,)``, and optionally the robots'
        roles ``(N,)`` and the world's static bodies ``(G, 5)`` (both kept until the next)."""
        pos = np.array(pos, dtype=float)
        beta = np.array(beta, dtype=float)
        if self.start is None:
            self.start = (pos, beta)
        self.trail.append((pos, beta))
        if roles is not None:
            self.roles = np.array(roles, dtype=float)
        if geo is not None:
            self.walls, self.discs = split_geo(geo)

    def frame(self) -> np.ndarray:
        if not self.trail:
            raise RuntimeError("render() before reset()")
        pos, beta = self.trail[-1]
        trails = np.stack([p for p, _ in self.trail])
        scene = dict(walls=self.walls, roles=self.roles, discs=self.discs, goal=self.goal, path=self.path)
        self.view = frame_view(pos, sensing_range=self.sr, trails=trails, start=self.start, **scene)
        return draw_swarm(pos, beta, sensing_range=self.sr, diameter=self.diameter, trails=trails,
                          start=self.start, size=self.size, view=self.view, **scene)

    def pixel(self, p: np.ndarray) -> np.ndarray:
        """Image coordinates (column, row) of points ``p`` [m] in the last frame drawn."""
        if self.view is None:
            raise RuntimeError("pixel() before frame()")
        return pixel(p, self.view, self.size)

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


def trajectory_scene(traj: Any) -> dict[str, Any]:
    """What :func:`draw_swarm` draws besides the swarm for a recorded trajectory: the static
    bodies, the goal region and the leader's path of a
    :class:`~swarm_env.sim.ScenarioTrajectory` (the scripted path over the recorded span
    and :data:`PATH_AHEAD` of it beyond); empty for a plain :class:`~swarm_env.sim.Trajectory`."""
    scene: dict[str, Any] = {}
    geo = getattr(traj, "geo", None)
    if geo is not None:
        walls, discs = split_geo(geo)
        scene.update(walls=walls, discs=discs)
    goal = getattr(traj, "goal", None)
    if goal is not None:
        scene["goal"] = goal
    if getattr(traj, "leader_ref", None) is not None:
        t_end = float(traj.t[-1])
        scene["path"] = leader_path(traj.scenario, 0.0, t_end + PATH_AHEAD * max(t_end, 1.0))
    return scene


def trajectory_frames(traj: Any, *, every: int = 10, size: int = 500, trail: int = 300,
                      progress: Any = None) -> list[np.ndarray]:
    """Frames of a recorded trajectory, one every ``every`` samples, in a fixed view.

    A :class:`~swarm_env.sim.ScenarioTrajectory` is drawn with its scene
    (:func:`trajectory_scene`) and its robots' roles at each sample. ``progress``: an
    optional callback ``progress(k, K)`` after each frame.
    """
    cfg = traj.config
    sr = cfg["swarm"]["sensing_range"] or 1.2 * cfg["swarm"]["delta"]
    pos = traj.pos
    roles = getattr(traj, "roles", None)
    scene = trajectory_scene(traj)
    if roles is None and not scene:
        view = _view(pos.reshape(-1, 2), 1.2 * sr)
    else:
        view = frame_view(pos[-1], sensing_range=sr, trails=pos, roles=None if roles is None else roles[0],
                          **scene)
    frames = []
    ks = range(0, len(traj.t), every)
    for n_done, k in enumerate(ks):
        lo = max(0, k - trail)
        extra = dict(scene, roles=roles[k]) if roles is not None else scene
        frames.append(draw_swarm(pos[k], traj.beta[k], sensing_range=sr, diameter=cfg["robot"]["diameter"],
                                 trails=pos[lo : k + 1], start=(pos[0], traj.beta[0]), size=size, view=view,
                                 **extra))
        if progress is not None:
            progress(n_done, len(ks))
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
