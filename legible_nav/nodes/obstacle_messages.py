"""
The simulator's obstacle messages <-> arrays: LaserScan, OccupancyGrid and a route as a Path.

Pure functions of message objects, like ``conversions``: the simulator builds its ``scan``,
``costmap`` and ``plan`` here and the viewer reads them back. Invalid input raises
``conversions.InvalidMessage`` with a reason.
"""

from __future__ import annotations

from array import array
import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from legible_nav.core.occupancy import laser_points
from legible_nav.nodes import conversions as conv
from legible_nav.nodes.simulator_setup import scan_angles
from legible_nav.sim.occupancy_map import OccupancyMap
from nav_msgs.msg import OccupancyGrid, Path
import numpy as np
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header


# m: returns closer than this to one drawn are not drawn again
DRAWN_SPACING = 0.01


def scan_message(ranges: np.ndarray, stamp: Time, frame_id: str, max_range: float,
                 scan_time: float = 0.0) -> LaserScan:
    """
    sensor_msgs/LaserScan of a full turn of ranges (B,), beam k at ``scan_angles(B)[k]``.

    A beam that hits nothing within max_range is +inf (REP 117); ``time_increment`` is 0:
    every beam is of the same instant.
    """
    ranges = np.asarray(ranges, float)
    msg = LaserScan()
    msg.header = Header(stamp=stamp, frame_id=frame_id)
    angles = scan_angles(len(ranges))
    msg.angle_min = float(angles[0])
    msg.angle_increment = 2.0 * math.pi / len(ranges)
    msg.angle_max = msg.angle_min + (len(ranges) - 1) * msg.angle_increment
    msg.time_increment = 0.0
    msg.scan_time = float(scan_time)
    msg.range_min = 0.0
    msg.range_max = float(max_range)
    msg.ranges = array('f', np.where(ranges <= max_range, ranges, math.inf).astype(np.float32)
                       .tobytes())
    return msg


def scan_points(msg: LaserScan) -> np.ndarray:
    """Return (N, 2) points of the scan's returns in its frame (inf, NaN, out of range left)."""
    scan = conv.scan_data(msg)
    return laser_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min,
                        scan.range_max, (0.0, 0.0, 0.0), spacing=DRAWN_SPACING)[:, :2]


def occupancy_grid_message(grid: OccupancyMap, stamp: Time, frame_id: str) -> OccupancyGrid:
    """nav_msgs/OccupancyGrid of a map (axis-aligned: identity orientation)."""
    msg = OccupancyGrid()
    msg.header = Header(stamp=stamp, frame_id=frame_id)
    msg.info.map_load_time = stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.width, msg.info.height = grid.width, grid.height
    msg.info.origin = Pose()
    msg.info.origin.position.x, msg.info.origin.position.y = grid.origin
    msg.info.origin.orientation.w = 1.0
    msg.data = array('b', grid.cells.astype(np.int8).tobytes())
    return msg


def occupancy_grid_to_map(msg: OccupancyGrid) -> OccupancyMap:
    """Return the map of an OccupancyGrid; InvalidMessage if rotated, non-finite or short."""
    grid = conv.grid_data(msg, msg.header.frame_id)
    x, y, yaw = grid.origin
    if abs(yaw) > 1e-9:
        raise conv.InvalidMessage(f'costmap origin rotated by {yaw:.3f} rad: only '
                                  'axis-aligned maps are drawn')
    return OccupancyMap((x, y), grid.resolution, np.array(grid.cells))


def route_to_path(route: np.ndarray, stamp: Time, frame_id: str) -> Path:
    """nav_msgs/Path of a route (R, 2), each pose heading to the next point, all at stamp."""
    points = np.asarray(route, float).reshape(-1, 2)
    step = np.diff(points, axis=0)
    yaws = np.arctan2(step[:, 1], step[:, 0]) if len(step) else np.zeros(0)
    yaws = np.append(yaws, yaws[-1] if len(yaws) else 0.0)
    states = np.column_stack([points, yaws, np.zeros(len(points))])
    return conv.states_to_path(states, stamp, frame_id, dt=0.0)
