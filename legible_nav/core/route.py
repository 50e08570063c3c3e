"""
A route to follow: the robot's goal for the horizon is a point a lookahead distance ahead.

A route (from a global planner: Nav2's planner server, or a scenario file) is a polyline
in the world frame whose last point is the final goal. At each step the robot's position is
projected on the route, never behind the progress it has already made (a route that comes
back near itself is followed in order), and the goal is the route point ``lookahead``
metres further along; within ``lookahead`` of the end, the final goal itself.
"""

from __future__ import annotations

import numpy as np


# m ahead of the robot's projection on the route that its goal is set (the node's
# route_lookahead and the in-process episode's default): about the distance the horizon
# covers at a walking pace, so the plan neither slows for a goal just ahead nor cuts corners
ROUTE_LOOKAHEAD = 3.0


class RouteFollower:
    """Progress along one route, and the goal ahead of the robot on it."""

    def __init__(self, points: np.ndarray, final_heading: float | None = None) -> None:
        """``points`` (R, 2), R >= 1; ``final_heading`` (rad): the heading at the end, if any."""
        pts = np.asarray(points, float).reshape(-1, 2)
        if not len(pts):
            raise ValueError('a route needs at least one point')
        if not np.all(np.isfinite(pts)):
            raise ValueError('the points of a route must be finite')
        # repeated points make zero-length segments: drop them (the route is the same)
        keep = np.concatenate([[True], np.any(np.diff(pts, axis=0) != 0.0, axis=1)])
        self.points = pts[keep]
        steps = np.hypot(*np.diff(self.points, axis=0).T) if len(self.points) > 1 \
            else np.zeros(0)
        self.arc = np.concatenate([[0.0], np.cumsum(steps)])    # (R,) length to each point
        self.final_heading = final_heading
        self.progress = 0.0
        self._projected = False

    @property
    def length(self) -> float:
        """Return the length of the route (m)."""
        return float(self.arc[-1])

    @property
    def final_goal(self) -> np.ndarray:
        """Return the last point, with the final heading when one is given: (2,) or (3,)."""
        end = self.points[-1]
        if self.final_heading is None:
            return end.copy()
        return np.array([end[0], end[1], self.final_heading])

    def project(self, position: np.ndarray, backtrack: float = 1.0, ahead: float = 5.0
                ) -> float:
        """
        Return (and keep) the arc length of the nearest route point to position.

        After the first projection only the part of the route from ``backtrack`` metres
        behind the progress so far to ``ahead`` metres beyond it is searched: a robot
        pushed back stays on its segment, and a route passing near itself later is not cut
        short (a robot moves far less than ``ahead`` between two planning steps).
        """
        if len(self.points) == 1:
            return 0.0
        p = np.asarray(position, float)[:2]
        a, b = self.points[:-1], self.points[1:]
        d = b - a
        length = np.sqrt(np.einsum('sk,sk->s', d, d))
        start, end = self.arc[:-1], self.arc[1:]
        lo, hi = start, end
        if self._projected:
            lo = np.maximum(start, self.progress - backtrack)
            hi = np.minimum(end, self.progress + ahead)
        usable = lo <= hi
        along = np.clip((np.einsum('sk,sk->s', p - a, d) / length + start), lo, hi)
        nearest = a + ((along - start) / length)[:, None] * d
        gap = np.where(usable, np.hypot(*(nearest - p).T), np.inf)
        best = int(np.argmin(gap))
        self.progress = max(self.progress, float(along[best])) if self._projected \
            else float(along[best])
        self._projected = True
        return self.progress

    def point_at(self, arc_length: float) -> np.ndarray:
        """Return the route point (2,) at arc_length (clipped to the route)."""
        s = float(np.clip(arc_length, 0.0, self.length))
        return np.array([np.interp(s, self.arc, self.points[:, 0]),
                         np.interp(s, self.arc, self.points[:, 1])])

    def goal(self, position: np.ndarray, lookahead: float) -> np.ndarray:
        """Return the goal for this step: (2,) on the route, or the final goal near the end."""
        s = self.project(position)
        if s + lookahead >= self.length:
            return self.final_goal
        return self.point_at(s + lookahead)


__all__ = ['ROUTE_LOOKAHEAD', 'RouteFollower']
