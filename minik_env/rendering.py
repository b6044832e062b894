"""Pictures of the world: OpenCV frames, GIF/MP4 videos, and trajectory plots.

``render_frame`` draws robots (with heading and camera field-of-view wedge), the goal edges (green when satisfied,
red when violated; a non-adjacent pair that is too close is drawn in orange), optional rho circles and the arena.

Plots are drawn on :func:`new_figure` figures (a ``matplotlib.figure.Figure`` on its own Agg canvas, not pyplot): they
work headless without ``matplotlib.use("Agg")``, which would switch the backend of the whole process and break
``render_mode="human"`` windows opened afterwards.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from minik_env.task import Task

if TYPE_CHECKING:  # matplotlib is imported only when a plot is drawn
    from matplotlib.figure import Figure

#: Robot colours (RGB), cycled.
PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
], dtype=np.uint8)


@dataclass(frozen=True)
class View:
    """World rectangle ``(xmin, xmax, ymin, ymax)`` mapped onto a square image of ``size`` pixels."""

    bounds: tuple[float, float, float, float]
    size: int

    @classmethod
    def around(cls, points: np.ndarray, margin: float, size: int) -> View:
        """A square view containing ``points (K, 2)`` with ``margin`` metres around."""
        lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
        centre, half = (lo + hi) / 2, (hi - lo).max() / 2
        return cls((centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half), size)

    @property
    def scale(self) -> float:
        """Pixels per metre."""
        xmin, xmax, ymin, ymax = self.bounds
        return self.size / max(xmax - xmin, ymax - ymin)

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """World ``(..., 2)`` -> integer pixel ``(..., 2)`` (y up in the world, down in the image)."""
        xmin, _, _, ymax = self.bounds
        u = (xy[..., 0] - xmin) * self.scale
        v = (ymax - xy[..., 1]) * self.scale
        return np.round(np.stack([u, v], axis=-1)).astype(np.int32)


def render_frame(poses: np.ndarray, task: Task, view: View, *, radius: float, fov: float | None = None,
                 camera_offset: float = 0.15, arena: tuple[float, float, float, float] | None = None,
                 show_rho: bool = False, caption: str = "") -> np.ndarray:
    """Draw one frame, ``uint8 (size, size, 3)`` RGB. poses ``(N, 3)`` true world poses."""
    img = np.full((view.size, view.size, 3), 255, dtype=np.uint8)
    _draw_grid(img, view)
    if arena is not None:
        xmin, xmax, ymin, ymax = arena
        corners = view.to_pixels(np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]]))
        cv2.polylines(img, [corners], True, (60, 60, 60), 2, cv2.LINE_AA)
    pix = view.to_pixels(poses[:, :2])
    r_px = max(2, int(round(radius * view.scale)))
    if fov is not None:
        overlay = img.copy()
        reach = 2.0 * view.scale  # a short wedge: enough to show where each camera looks
        for k, (x, y, th) in enumerate(poses):
            cam = view.to_pixels(np.array([x + camera_offset * np.cos(th), y + camera_offset * np.sin(th)]))
            start = -np.degrees(th + fov / 2)  # image angles run clockwise
            cv2.ellipse(overlay, tuple(int(c) for c in cam), (int(reach), int(reach)), 0, start,
                        start + np.degrees(fov), tuple(int(c) for c in PALETTE[k % len(PALETTE)]), -1, cv2.LINE_AA)
        img = cv2.addWeighted(overlay, 0.12, img, 0.88, 0)
    if show_rho:
        for k in range(len(poses)):
            cv2.circle(img, tuple(int(c) for c in pix[k]), int(round(task.rho * view.scale)),
                       (170, 170, 170), 1, cv2.LINE_AA)
    i_idx, j_idx = np.triu_indices(task.n, 1)
    satisfied = task.satisfied(poses[:, :2])
    for i, j, ok in zip(i_idx, j_idx, satisfied):
        if task.A[i, j]:
            color = (40, 170, 60) if ok else (220, 40, 40)
        elif not ok:
            color = (255, 150, 0)
        else:
            continue
        cv2.line(img, tuple(int(c) for c in pix[i]), tuple(int(c) for c in pix[j]), color, 2, cv2.LINE_AA)
    for k, (x, y, th) in enumerate(poses):
        color = tuple(int(c) for c in PALETTE[k % len(PALETTE)])
        centre = tuple(int(c) for c in pix[k])
        cv2.circle(img, centre, r_px, color, -1, cv2.LINE_AA)
        tip = view.to_pixels(np.array([x + 1.5 * radius * np.cos(th), y + 1.5 * radius * np.sin(th)]))
        cv2.line(img, centre, tuple(int(c) for c in tip), (0, 0, 0), 2, cv2.LINE_AA)
        cv2.putText(img, str(k), (centre[0] + r_px, centre[1] - r_px), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 0, 0), 1, cv2.LINE_AA)
    if caption:
        (w, h), _ = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        cv2.rectangle(img, (4, 4), (12 + w, 12 + h), (255, 255, 255), -1)
        cv2.putText(img, caption, (8, 8 + h), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _draw_grid(img: np.ndarray, view: View) -> None:
    xmin, xmax, ymin, ymax = view.bounds
    step = 1.0 if view.scale > 15 else 5.0
    for x in np.arange(np.ceil(xmin / step) * step, xmax, step):
        u = view.to_pixels(np.array([x, 0.0]))[0]
        cv2.line(img, (int(u), 0), (int(u), view.size), (235, 235, 235), 1)
    for y in np.arange(np.ceil(ymin / step) * step, ymax, step):
        v = view.to_pixels(np.array([0.0, y]))[1]
        cv2.line(img, (0, int(v)), (view.size, int(v)), (235, 235, 235), 1)


#: The video formats :func:`write_video` writes.
VIDEO_SUFFIXES = (".gif", ".mp4")


def check_video_path(path: str | Path) -> Path:
    """Refuse a video path :func:`write_video` could not write, before any frame is rendered: a suffix other than
    ``.gif``/``.mp4``, a folder, or a parent that is a file or not writable. Creates nothing."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"video path must end in .gif or .mp4, got {path.name!r}")
    if path.is_dir():
        raise ValueError(f"video path {str(path)!r} is a folder")
    check_writable_folder(path.parent, what="the folder of the video")
    return path


def check_writable_folder(folder: str | Path, what: str = "output folder") -> Path:
    """Refuse a folder that exists as a file, or whose nearest existing ancestor is a file or not writable, so that a
    command fails before it computes anything. Creates nothing."""
    folder = Path(folder)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"{what} {str(folder)!r}: {str(existing)!r} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {str(folder)!r}: {str(existing)!r} is not writable")
    return folder


def write_video(frames: list[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames to ``.gif`` (Pillow) or ``.mp4`` (OpenCV, mp4v). Returns the path."""
    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video path must end in .gif or .mp4, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    elif suffix == ".mp4":
        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise RuntimeError(f"OpenCV could not open an MP4 writer for {path}")
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        writer.release()
    else:
        raise ValueError(f"video path must end in .gif or .mp4, got {path.name!r}")
    return path


def new_figure(**kwargs) -> Figure:
    """A ``matplotlib.figure.Figure(**kwargs)`` on its own Agg canvas: savefig works on any backend, pyplot never
    sees it (nothing to close) and the process's backend stays as it is."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def plot_trajectories(trajectory: np.ndarray, task: Task, path: str | Path, *, title: str = "",
                      radius: float = 0.21) -> Path:
    """Trajectories ``(T, N, 3)`` with start (hollow) and final (filled) configuration and the goal edges at the end.

    Final goal edges: green when satisfied, red when violated. Written as PNG with matplotlib.
    """
    from matplotlib.patches import Circle

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = new_figure(figsize=(6, 6))
    ax = fig.subplots()
    final = trajectory[-1]
    satisfied = task.satisfied(final[:, :2])
    for (i, j), ok in zip(zip(*np.triu_indices(task.n, 1)), satisfied):
        if task.A[i, j]:
            ax.plot(final[[i, j], 0], final[[i, j], 1], color="tab:green" if ok else "tab:red", lw=2, zorder=1)
    for k in range(task.n):
        color = PALETTE[k % len(PALETTE)] / 255
        ax.plot(trajectory[:, k, 0], trajectory[:, k, 1], color=color, lw=1, alpha=0.8)
        ax.add_patch(Circle(trajectory[0, k, :2], radius, fill=False, color=color, lw=1.5))
        ax.add_patch(Circle(final[k, :2], radius, color=color, zorder=3))
        ax.annotate(str(k), final[k, :2] + radius, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.set_title(title or f"{task.n} robots, rho = {task.rho} m (hollow: start, filled: end)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
