"""A small numpy rasteriser for the lifting task's ``rgb_array`` frames (no GUI dependency), and
the pygame window of ``render_mode="human"`` (pygame imported only when a window opens)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

WIDTH, HEIGHT = 480, 320
ROBOT_COLORS = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44]], dtype=np.uint8)


def _fill(canvas: np.ndarray, x0: float, y0: float, x1: float, y1: float, color) -> None:
    h, w = canvas.shape[:2]
    xa, xb = sorted((int(round(x0)), int(round(x1))))
    ya, yb = sorted((int(round(y0)), int(round(y1))))
    canvas[max(ya, 0):min(yb, h), max(xa, 0):min(xb, w)] = color


def _line(canvas: np.ndarray, p0, p1, color, thickness: int = 3) -> None:
    h, w = canvas.shape[:2]
    n = int(max(abs(p1[0] - p0[0]), abs(p1[1] - p0[1]))) + 2
    xs = np.linspace(p0[0], p1[0], n)
    ys = np.linspace(p0[1], p1[1], n)
    half = thickness // 2
    for dx in range(-half, half + 1):
        for dy in range(-half, half + 1):
            xi = np.clip(np.round(xs + dx).astype(int), 0, w - 1)
            yi = np.clip(np.round(ys + dy).astype(int), 0, h - 1)
            canvas[yi, xi] = color


def draw_lifting_frame(z: np.ndarray, tilt: float, z_goal: float, tau0: float, tilt_limit: float,
                       failed: bool) -> np.ndarray:
    """Schematic side view: three robots (columns) whose forks are at the contact heights, the
    object as the polyline through the contacts, the goal height as a grey line, and a tilt gauge
    on the right (green below τ0, orange up to the stability limit, red once the object slipped).
    """
    canvas = np.full((HEIGHT, WIDTH, 3), 255, dtype=np.uint8)
    ground = HEIGHT - 30
    top_height = max(z_goal * 1.4, float(np.max(z)) + 0.2)
    scale = (ground - 30) / top_height  # pixels per height unit

    def y_of(height: float) -> float:
        return ground - height * scale

    _fill(canvas, 0, ground, WIDTH - 60, HEIGHT, (120, 100, 80))  # floor
    goal_y = y_of(z_goal)
    for x in range(0, WIDTH - 60, 12):  # dashed goal line
        _fill(canvas, x, goal_y - 1, x + 6, goal_y + 1, (150, 150, 150))

    xs = np.array([80.0, 210.0, 340.0])
    contacts = []
    for i, height in enumerate(np.asarray(z, dtype=float)):
        fork_y = y_of(height)
        _fill(canvas, xs[i] - 22, ground - 16, xs[i] + 22, ground, ROBOT_COLORS[i])  # body
        _fill(canvas, xs[i] - 4, fork_y, xs[i] + 4, ground - 16, ROBOT_COLORS[i] // 2 + 60)  # mast
        _fill(canvas, xs[i] - 14, fork_y - 3, xs[i] + 14, fork_y + 3, ROBOT_COLORS[i])  # fork
        contacts.append((xs[i], fork_y - 4))
    object_color = (200, 40, 40) if failed else (90, 90, 90)
    _line(canvas, contacts[0], contacts[1], object_color, 5)
    _line(canvas, contacts[1], contacts[2], object_color, 5)

    # tilt gauge: bar height proportional to tilt, full scale at 1.5 x the stability limit
    gauge_x0, gauge_x1 = WIDTH - 45, WIDTH - 15
    _fill(canvas, gauge_x0, 30, gauge_x1, ground, (230, 230, 230))
    full = 1.5 * tilt_limit
    level = ground - min(float(tilt), full) / full * (ground - 30)
    color = (200, 40, 40) if failed else ((40, 170, 60) if tilt < tau0 else (240, 150, 20))
    _fill(canvas, gauge_x0, level, gauge_x1, ground, color)
    for mark in (tau0, tilt_limit):
        y = ground - mark / full * (ground - 30)
        _fill(canvas, gauge_x0 - 4, y - 1, gauge_x1 + 4, y + 1, (0, 0, 0))
    return canvas


class LiftingWindow:
    """A pygame window showing ``rgb_array`` frames at ``fps`` frames per second.

    pygame (``pip install "ppssa[render]"``) is imported when the first window opens; without a
    display, ``SDL_VIDEODRIVER=dummy`` gives a headless window (what the tests use). pygame has one
    display per process, so every window of a process shares it.
    """

    def __init__(self, fps: float, caption: str = "ppssa") -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout
        try:
            import pygame
        except ImportError as error:
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                'render_mode="human" needs pygame, which is not installed: pip install "ppssa[render]" '
                '(or use render_mode="rgb_array")'
            ) from error
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps!r}")
        self._pygame: Any = pygame
        self.fps = float(fps)
        pygame.display.init()
        pygame.display.set_caption(caption)
        self._screen = pygame.display.set_mode((WIDTH, HEIGHT))
        self._clock = pygame.time.Clock()

    def show(self, frame: np.ndarray) -> None:
        """Draw one ``(HEIGHT, WIDTH, 3)`` uint8 frame and wait for the frame rate."""
        pygame = self._pygame
        if self._screen is None:
            raise RuntimeError("show() called on a closed window")
        pygame.event.pump()  # keeps the window responsive
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        self._screen.blit(surface, (0, 0))
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            self._pygame.display.quit()
            self._screen = None
