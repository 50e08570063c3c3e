"""
Planar headings as ROS quaternions, exactly: yaw <-> (z, w) and unwrapping (no ROS).

The ROS nodes and the offline bag analysis share these, so a state sent as a message and a
state read back from a bag are the state the simulator integrated, to the last bit. That
matters because the closed loop (iterative QP solves with warm starts) amplifies a 1e-16
change of a heading into a visibly different episode.
"""

from __future__ import annotations

import math
from typing import Any


# How many units in the last place yaw_to_zw searches around (sin, cos)(yaw / 2).
SEARCH_ULPS = 6
# A quaternion whose norm is this far from 1 is garbage, not rounding.
NORM_TOLERANCE = 0.1


def _ulp_neighbours(value: float, count: int) -> list[float]:
    """Return value and its count nearest floats on either side, nearest first."""
    out, up, down = [value], value, value
    for _ in range(count):
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
        out += [up, down]
    return out


def yaw_to_zw(yaw: float) -> tuple[float, float]:
    """
    (z, w) of the rotation by yaw about z, chosen so that zw_to_yaw returns yaw exactly.

    (sin, cos)(yaw / 2) rounded to floats does not always decode to the same yaw to the last
    bit, so among the floats within SEARCH_ULPS of them (all unit quaternions to rounding)
    the first pair that decodes to exactly yaw is used; all but subnormal yaws have one
    (docs/deviations.md #24). |yaw| > pi gives w < 0, the same rotation, which keeps the
    decoded yaw continuous across +-pi.
    """
    yaw = float(yaw)
    half = 0.5 * yaw
    z0, w0 = math.sin(half), math.cos(half)
    if math.isfinite(yaw) and 2.0 * math.atan2(z0, w0) != yaw:
        for z in _ulp_neighbours(z0, SEARCH_ULPS):
            for w in _ulp_neighbours(w0, SEARCH_ULPS):
                if 2.0 * math.atan2(z, w) == yaw:
                    return z, w
    return z0, w0


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """
    Yaw of a (near-)unit quaternion; ValueError when it is not finite or not unit.

    A pure-yaw quaternion (x = y = 0, what planar publishers send) decodes to
    2 atan2(z, w) in (-2 pi, 2 pi], exactly the yaw yaw_to_zw encoded; any other rotation to
    the yaw of its z-y-x Euler angles, in (-pi, pi].
    """
    comps = (float(x), float(y), float(z), float(w))
    if not all(math.isfinite(c) for c in comps):
        raise ValueError(f'orientation is not finite: {list(comps)}')
    norm = math.sqrt(sum(c * c for c in comps))
    if abs(norm - 1.0) > NORM_TOLERANCE:
        raise ValueError(f'orientation quaternion has norm {norm:.3g}, not 1')
    x, y, z, w = comps
    if x == 0.0 and y == 0.0:
        return 2.0 * math.atan2(z, w)     # atan2 needs no normalisation: every bit kept
    x, y, z, w = (c / norm for c in comps)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def orientation_yaw(q: Any) -> float:
    """quaternion_yaw of anything with x, y, z, w (rclpy or rosbags messages)."""
    return quaternion_yaw(q.x, q.y, q.z, q.w)


def unwrap_yaw(yaw: float, previous: float | None) -> float:
    """
    Return the yaw equal to ``yaw`` modulo 2 pi that lies within pi of ``previous``.

    The planner never wraps headings (its warm starts and goal headings are continuous), so
    each agent's measured yaw is unwrapped against the previous one. Within pi already, the
    yaw is returned untouched, so an exactly transmitted yaw stays exact.
    """
    yaw = float(yaw)
    if previous is None or not math.isfinite(previous) or abs(yaw - previous) <= math.pi:
        return yaw
    turns = round((previous - yaw) / (2.0 * math.pi))
    return yaw + 2.0 * math.pi * turns
