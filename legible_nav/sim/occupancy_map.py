"""
Static obstacles as an occupancy grid: what the simulator publishes as its costmap.

The grid is axis-aligned in the world frame and covers the obstacles plus a margin; its
origin is a multiple of the resolution, so that a cell's edges lie on round coordinates. A
cell is occupied (``OCCUPIED``) when its centre is inside an obstacle or within half a cell of
a surface -- a thin wall (a two-vertex polygon) has no inside, and a surface passing through a
cell marks it; one along the edge between two cells marks both -- and free (``FREE``)
otherwise; these are nav_msgs/OccupancyGrid's values.
Rows run along y, columns along x, the first cell at the origin (the message's row-major
order).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from legible_nav.core.obstacles import StaticObstacles
import numpy as np


OCCUPIED = 100
FREE = 0
#: Cells whose distance is computed at once (bounds the memory of a large map).
_CHUNK = 20000
#: A surface on a cell edge (a wall on round coordinates) marks the cells on both sides.
_TOUCH = 1e-9


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """An axis-aligned grid of cells: ``cells`` (rows = y, columns = x) of OCCUPIED / FREE."""

    origin: tuple[float, float]     # world position of the first cell's outer corner
    resolution: float               # m per cell
    cells: np.ndarray               # (height, width) int8

    @property
    def width(self) -> int:
        """Return the number of columns (along x)."""
        return int(self.cells.shape[1])

    @property
    def height(self) -> int:
        """Return the number of rows (along y)."""
        return int(self.cells.shape[0])

    def cell_centers(self) -> np.ndarray:
        """Return (height, width, 2) world positions of the cells' centres."""
        xs = self.origin[0] + (np.arange(self.width) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(self.height) + 0.5) * self.resolution
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx, gy], axis=-1)

    def occupied_points(self) -> np.ndarray:
        """Return (P, 3) [x, y, half a cell] of the occupied cells: Observation points."""
        centres = self.cell_centers()[self.cells >= OCCUPIED]
        return np.column_stack([centres, np.full(len(centres), self.resolution / 2)])


def obstacle_bounds(obstacles: StaticObstacles) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the (lower, upper) corners of the obstacles' bounding box, None if there are none."""
    corners = [obstacles.points[:, :2] - obstacles.points[:, 2:],
               obstacles.points[:, :2] + obstacles.points[:, 2:], *obstacles.polygons]
    corners = [c for c in corners if len(c)]
    if not corners:
        return None
    xy = np.concatenate(corners)
    return xy.min(axis=0), xy.max(axis=0)


def occupancy_map(obstacles: StaticObstacles, resolution: float, margin: float
                  ) -> OccupancyMap | None:
    """
    Return the grid of the obstacles with ``margin`` (m) around them; None without obstacles.

    Raises ValueError for a resolution that is not positive or a negative margin.
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f'the map resolution must be > 0 m, got {resolution}')
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f'the map margin must be >= 0 m, got {margin}')
    bounds = obstacle_bounds(obstacles)
    if bounds is None:
        return None
    # (a bound on a multiple of the resolution stays there despite rounding)
    low = np.floor((bounds[0] - margin) / resolution + 1e-9) * resolution
    high = np.ceil((bounds[1] + margin) / resolution - 1e-9) * resolution
    width, height = (max(1, int(round(n))) for n in (high - low) / resolution)
    grid = OccupancyMap((float(low[0]), float(low[1])), float(resolution),
                        np.zeros((height, width), np.int8))
    centres = grid.cell_centers().reshape(-1, 2)
    near = np.empty(len(centres), bool)
    for start in range(0, len(centres), _CHUNK):
        part = centres[start:start + _CHUNK]
        near[start:start + _CHUNK] = obstacles.distance(part) <= resolution / 2 + _TOUCH
    grid.cells[near.reshape(height, width)] = OCCUPIED
    return grid
