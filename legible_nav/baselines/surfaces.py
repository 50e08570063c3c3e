"""
The static surfaces near one agent, for the reactive crowd models (social forces, ORCA).

Each surface is a unit normal n pointing into free space and the gap from the agent's centre
to the surface along it (negative inside an obstacle). Walls are the scenario's straight
lines (``Wall.halfplane``, infinite as the planner treats them); obstacles are the
observation's static points, discs and polygons, queried through
``core.obstacles.StaticObstacles.halfplanes``: the nearest surface point first, then the
nearest not already behind a chosen surface's plane, so a long polygon edge gives one
surface rather than many.
"""

from __future__ import annotations

from collections import OrderedDict

from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.obstacles import INACTIVE_BOUND, StaticObstacles
import numpy as np


# One StaticObstacles (and its KD-trees) per scene: every agent of an episode asks about the
# same obstacles every step.
_CACHE_SIZE = 8
_scenes: OrderedDict[tuple, StaticObstacles] = OrderedDict()


def _scene(obs: Observation) -> StaticObstacles | None:
    """Return the observation's static obstacles (points, discs, polygons), cached."""
    points = np.vstack([obs.obstacle_points, obs.obstacles])
    if not len(points) and not obs.obstacle_polygons:
        return None
    key = (points.tobytes(),) + tuple(p.tobytes() for p in obs.obstacle_polygons)
    scene = _scenes.get(key)
    if scene is None:
        scene = StaticObstacles(points, obs.obstacle_polygons)
        _scenes[key] = scene
        if len(_scenes) > _CACHE_SIZE:
            _scenes.popitem(last=False)
    else:
        _scenes.move_to_end(key)
    return scene


def wall_surfaces(walls: tuple[Wall, ...], position: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Return (normals (W, 2), gaps (W,)) of every wall line seen from position."""
    if not walls:
        return np.zeros((0, 2)), np.zeros(0)
    planes = [w.halfplane() for w in walls]
    normals = np.array([n for n, _ in planes])
    offsets = np.array([b for _, b in planes])
    return normals, normals @ np.asarray(position, float)[:2] - offsets


def obstacle_surfaces(obs: Observation, position: np.ndarray, reach: float, count: int = 4
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Return (normals (K, 2), gaps (K,)): up to count obstacle surfaces within reach."""
    scene = _scene(obs)
    if scene is None or count <= 0:
        return np.zeros((0, 2)), np.zeros(0)
    p = np.asarray(position, float)[:2]
    rows = scene.halfplanes(p[None], p, 0.0, count, reach)[:, 0]      # (count, 3)
    rows = rows[rows[:, 2] > 0.5 * INACTIVE_BOUND]
    return rows[:, :2].copy(), rows[:, :2] @ p - rows[:, 2]


def static_surfaces(obs: Observation, position: np.ndarray, reach: float, count: int = 4
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Return the walls within reach and the obstacle surfaces, as (normals, gaps)."""
    wn, wg = wall_surfaces(obs.walls, position)
    near = wg <= reach
    on, og = obstacle_surfaces(obs, position, reach, count)
    return np.vstack([wn[near], on]), np.concatenate([wg[near], og])
