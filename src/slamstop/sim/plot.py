"""Pictures of worlds: plot functions take a matplotlib Axes and return nothing."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..errors import ConfigError
from ..io.atomic import atomic_path
from .laser import Laser
from .world import World

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["plot_world", "plot_scan", "save_world_figure"]


def plot_world(ax: Axes, world: World, *, robot_radius: float = 0.2,
               pose: Sequence[float] | None = None) -> None:
    """Draw the world (free white, obstacles black, unknown-as-obstacle grey) and a robot.

    The robot (a circle with a heading line) is drawn at ``pose``, default the start pose.
    """
    from matplotlib.patches import Circle

    img = np.where(world.occupied, 0.0, 1.0)
    img[world.unknown] = 0.55
    ax.imshow(img, origin="lower", extent=world.extent, cmap="gray", vmin=0.0, vmax=1.0,
              interpolation="nearest")
    p = world.start if pose is None else np.asarray(pose, dtype=float)
    ax.add_patch(Circle((p[0], p[1]), robot_radius, fill=False, color="tab:blue", lw=1.5))
    r = max(robot_radius, 2 * world.resolution)
    ax.plot([p[0], p[0] + 2 * r * np.cos(p[2])], [p[1], p[1] + 2 * r * np.sin(p[2])],
            color="tab:blue", lw=1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def plot_scan(ax: Axes, laser: Laser, pose: npt.ArrayLike, ranges: np.ndarray) -> None:
    """Draw one scan: faint beams, red hit points (max-range beams only as beams)."""
    p = np.asarray(pose, dtype=float)
    ends = laser.endpoints(p, ranges, hits_only=False)
    every = max(1, len(ranges) // 180)
    for e in ends[::every]:
        ax.plot([p[0], e[0]], [p[1], e[1]], color="tab:orange", lw=0.3, alpha=0.5)
    hits = ends[np.asarray(ranges) < laser.max_range]
    ax.plot(hits[:, 0], hits[:, 1], ".", color="tab:red", ms=1.5)


_FORMATS = (".png", ".pdf", ".svg")


def save_world_figure(world: World, out: str | os.PathLike[str], *,
                      laser: Laser | None = None, rng: np.random.Generator | None = None,
                      robot_radius: float = 0.2, dpi: int = 120) -> Path:
    """Save a picture of ``world`` with the robot at its start pose and one scan from there.

    The figure is written to a temporary file beside ``out`` and renamed, so a failure never
    leaves a half-written picture. Returns ``out``.

    Raises:
        ConfigError: the output suffix is not .png, .pdf or .svg, or its folder is missing.
    """
    from matplotlib.figure import Figure  # no pyplot: the global backend is left alone

    out = Path(out)
    if out.suffix.lower() not in _FORMATS:
        raise ConfigError(f"output must end in {', '.join(_FORMATS)}, got {out.name!r}")
    if not out.parent.is_dir():
        raise ConfigError(f"output folder does not exist: {out.parent}")
    laser = laser if laser is not None else Laser()
    ranges = laser.scan(world, world.start, rng)
    w, h = world.size
    fig = Figure(figsize=(min(12.0, 2.0 + 0.6 * w), min(12.0, 1.5 + 0.6 * h)))
    ax = fig.subplots()
    try:
        plot_world(ax, world, robot_radius=robot_radius)
        plot_scan(ax, laser, world.start, ranges)
        s = world.start
        ax.set_title(f"{world.name}: {w:.1f} x {h:.1f} m, free {world.free_area:.1f} m², "
                     f"start ({s[0]:.2f}, {s[1]:.2f}, {np.degrees(s[2]):.0f}°)", fontsize=9)
        fig.tight_layout()
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=dpi, format=out.suffix.lstrip(".") or None)
    finally:
        fig.clear()
    return out
