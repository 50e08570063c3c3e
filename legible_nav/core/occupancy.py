"""
What a robot's sensors and maps say is in the way, as obstacle points [x, y, radius].

``Observation.obstacle_points`` takes points with a radius; this module makes them from the
two usual sources, once per message, and picks the ones a planning step needs:

- an occupancy grid (a costmap, a map): every occupied cell on the boundary of an occupied
  region (a free or unknown 4-neighbour, or the grid's edge) becomes a point at the cell's
  centre with half the cell size as its radius; cells inside a region are covered by their
  boundary. Unknown cells (-1) count as free, as Nav2's local costmap treats them by default
  (``track_unknown_space: false``). A grid of more than ``MAX_GRID_CELLS`` cells is pooled to
  coarser cells first (a coarse cell is occupied when any of its cells is), and more while
  its boundary has more than ``MAX_GRID_POINTS`` cells, so the work and the number of points
  stay bounded whatever the grid;
- a laser scan: every reading within [range_min, range_max] (NaN and inf are no reading)
  becomes a point of radius 0, thinned to one per ``POINT_SPACING`` square, which keeps a
  wall's returns closer together than ``obstacles.CROSSING_GAP`` needs.

``within_any`` picks the points near some centres: a planning step's reach around the robot
and the people it models, or the points a tracked person is taken to explain.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


# A grid of more cells than this is pooled (by whole factors) to at most this many cells,
# and more coarsely while its boundary makes more points than MAX_GRID_POINTS (noise).
MAX_GRID_CELLS = 1_000_000
MAX_GRID_POINTS = 100_000
# m: laser points are thinned to one per square of this side (the first beam's point kept).
POINT_SPACING = 0.05


def _placed(local: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Return the points local (P, 2) of a frame whose pose is ``pose``, in its parent frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return local @ np.array([[c, s], [-s, c]]) + np.array(pose[:2])


def placed_points(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Return points (P, 3) [x, y, radius] of a frame at ``pose``, in its parent frame."""
    out = np.array(points, float).reshape(-1, 3)
    out[:, :2] = _placed(out[:, :2], pose)
    return out


def thin_points(points: np.ndarray, spacing: float = POINT_SPACING) -> np.ndarray:
    """Return the first point (in order) in each spacing x spacing square that has one."""
    if len(points) < 2:
        return points
    keys = np.floor(points[:, :2] / spacing).astype(np.int64)
    keys -= keys.min(axis=0)
    flat = keys[:, 0] * (int(keys[:, 1].max()) + 1) + keys[:, 1]
    _, first = np.unique(flat, return_index=True)
    return points[np.sort(first)]


def laser_points(ranges: np.ndarray, angle_min: float, angle_increment: float,
                 range_min: float, range_max: float, pose: tuple[float, float, float],
                 spacing: float = POINT_SPACING) -> np.ndarray:
    """
    Return (P, 3) [x, y, 0] of a scan's readings, in the frame where the scanner is at pose.

    Beam i points at angle_min + i angle_increment in the scanner's frame. A reading outside
    [range_min, range_max], NaN or inf is no point (REP 117: +inf is nothing in range).
    """
    r = np.asarray(ranges, float)
    beam = np.flatnonzero(np.isfinite(r) & (r >= range_min) & (r <= range_max))
    angle = angle_min + beam * angle_increment
    local = np.column_stack([r[beam] * np.cos(angle), r[beam] * np.sin(angle)])
    points = np.column_stack([_placed(local, pose), np.zeros(len(beam))])
    return thin_points(points, spacing)


@dataclass(frozen=True)
class GridPoints:
    """An occupancy grid's obstacle points and how they were made."""

    points: np.ndarray        # (P, 3) [x, y, half the (pooled) cell size]
    occupied: int             # occupied cells of the grid as given
    pool: int                 # cells pooled per side (1: the grid's own cells)
    resolution: float         # m: the size of the cells the points stand for


def _pooled(occupied: np.ndarray, factor: int) -> np.ndarray:
    """Return the grid with factor x factor blocks pooled (occupied when any cell is)."""
    if factor == 1:
        return occupied
    rows, cols = occupied.shape
    if rows % factor or cols % factor:
        occupied = np.pad(occupied, ((0, -rows % factor), (0, -cols % factor)))
    # strided slices OR-ed together: whole-array operations, far faster than a reduction
    # over small blocks
    across = occupied[:, 0::factor].copy()
    for k in range(1, factor):
        across |= occupied[:, k::factor]
    pooled = across[0::factor].copy()
    for k in range(1, factor):
        pooled |= across[k::factor]
    return pooled


def boundary_cells(occupied: np.ndarray) -> np.ndarray:
    """Return the occupied cells with a 4-neighbour that is not (outside the grid is not)."""
    p = np.pad(occupied, 1)
    inner = p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    return occupied & ~inner


def pool_factor(rows: int, cols: int, max_cells: int = MAX_GRID_CELLS) -> int:
    """Return the smallest whole factor that pools a rows x cols grid to max_cells or fewer."""
    factor = max(1, math.ceil(math.sqrt(rows * cols / max_cells)))
    while -(-rows // factor) * -(-cols // factor) > max_cells:
        factor += 1
    return factor


def grid_points(cells: np.ndarray, resolution: float, origin: tuple[float, float, float],
                threshold: int, max_cells: int = MAX_GRID_CELLS,
                max_points: int = MAX_GRID_POINTS) -> GridPoints:
    """
    Return the obstacle points of an occupancy grid (rows, cols), row 0 at the origin.

    Cell (row j, column i) spans [i, i + 1] x [j, j + 1] cells from the origin pose (x, y,
    yaw: the corner of cell (0, 0), as nav_msgs/MapMetaData has it); cells with a value at
    or above threshold are occupied (unknown, -1, is free).
    """
    occupied = np.asarray(cells) >= threshold
    rows, cols = occupied.shape
    count = int(np.count_nonzero(occupied))
    factor = pool_factor(rows, cols, max_cells)
    if count == 0:
        return GridPoints(np.zeros((0, 3)), 0, factor, resolution * factor)
    boundary = boundary_cells(_pooled(occupied, factor))
    while np.count_nonzero(boundary) > max_points:
        factor *= 2
        boundary = boundary_cells(_pooled(occupied, factor))
    size = resolution * factor
    j, i = np.nonzero(boundary)
    local = np.column_stack([(i + 0.5) * size, (j + 0.5) * size])
    points = np.column_stack([_placed(local, origin), np.full(len(i), 0.5 * size)])
    return GridPoints(points, count, factor, size)


def within_any(points: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Tell for each of points (P, 2+) whether it is within radius of any of centres (C, 2)."""
    keep = np.zeros(len(points), bool)
    for c in np.asarray(centres, float).reshape(-1, 2):
        offset = points[:, :2] - c
        keep |= np.einsum('pk,pk->p', offset, offset) <= radius * radius
    return keep


__all__ = ['GridPoints', 'MAX_GRID_CELLS', 'MAX_GRID_POINTS', 'POINT_SPACING', 'boundary_cells',
           'grid_points', 'laser_points', 'placed_points', 'pool_factor', 'thin_points',
           'within_any']
