"""
The benchmark's obstacle cases: the robot among static obstacles and two people.

A closed-loop episode of a shipped obstacle scenario (robot: this package with the safety
behaviour, as the planner node runs it; two IBR humans) is recorded once; its observations
are then given the obstacles as a planner node would see them: a 360-beam laser scan ray
cast from the robot's pose (the people visible too, and their returns within
``HUMAN_SCAN_RADIUS`` left to their model, as the node does), or the cells of a costmap.
(the planner node's conversion of the simulator's costmap: boundary cells, half a cell in
radius). Each variant is replayed with the obstacle rows of the shipped configuration and
with other numbers of rows per step, alternately, for the cost of one row.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from legible_nav.core.datatypes import Observation
from legible_nav.core.obstacles import StaticObstacles
from legible_nav.core.occupancy import grid_points, within_any
from legible_nav.core.params import method_preset, PlannerParams
from legible_nav.core.planner import Planner
from legible_nav.evaluation.bench_problems import Episode, record_episode
from legible_nav.sim.data_files import config_path
from legible_nav.sim.occupancy_map import occupancy_map
from legible_nav.sim.scenarios import load_scenario_file, Scenario
import numpy as np


OBSTACLE_SCENARIO = 'furnished_room.yaml'
SCAN_BEAMS = 360
SCAN_RANGE = 10.0
HUMAN_SCAN_RADIUS = 0.6       # m: the planner node's default
BODY_RADIUS = 0.5             # m: a person as the laser sees them
ROW_COUNTS = (0, 1, 3, 5)     # obstacle rows per step replayed for the cost of a row
QUICK_STEPS = 15
COSTMAP_RESOLUTION = 0.05     # m: the simulator's default
OCCUPIED = 100


def scan_points(obs: Observation, scenario: Scenario) -> np.ndarray:
    """Return (P, 3) laser returns from the robot's pose of obs, away from the people."""
    shapes = StaticObstacles(scenario.obstacle_points(), scenario.obstacle_polygons())
    x, y, heading = obs.robot_state[:3]
    angles = heading + np.linspace(-np.pi, np.pi, SCAN_BEAMS, endpoint=False)
    people = np.column_stack([obs.human_states[:, :2],
                              np.full(len(obs.human_states), BODY_RADIUS)])
    ranges = shapes.ray_cast(np.array([x, y]), angles, SCAN_RANGE, discs=people)
    hit = np.isfinite(ranges)
    points = np.column_stack([x + ranges[hit] * np.cos(angles[hit]),
                              y + ranges[hit] * np.sin(angles[hit]), np.zeros(hit.sum())])
    return points[~within_any(points, obs.human_states[:, :2], HUMAN_SCAN_RADIUS)]


def costmap_points(scenario: Scenario) -> np.ndarray:
    """Return (P, 3) the points the planner node makes of the simulator's costmap."""
    shapes = StaticObstacles(scenario.obstacle_points(), scenario.obstacle_polygons())
    grid = occupancy_map(shapes, COSTMAP_RESOLUTION, 1.0)
    return grid_points(grid.cells, grid.resolution, (*grid.origin, 0.0), OCCUPIED).points


def with_static(obs: Observation, points: np.ndarray) -> Observation:
    """Return obs with its static obstacles replaced by points (no polygons)."""
    return dataclasses.replace(obs, obstacle_points=points, obstacle_polygons=())


def obstacle_episodes(quick: bool, seed: int) -> list[Episode]:
    """Record the obstacle scenario once; return its scan and costmap variants."""
    scenario = load_scenario_file(config_path('scenarios') / OBSTACLE_SCENARIO)
    recorded = record_episode(scenario, 'ibr', seed, QUICK_STEPS if quick else None,
                              params=node_params())
    out = [Episode(f'{scenario.name}, 360-beam scan',
                   [with_static(o, scan_points(o, scenario)) for o in recorded.observations])]
    cells = costmap_points(scenario)
    out.append(Episode(f'{scenario.name}, costmap ({len(cells)} boundary cells)',
                       [with_static(o, cells[~within_any(cells, o.human_states[:, :2],
                                                         HUMAN_SCAN_RADIUS)])
                        for o in recorded.observations]))
    return out


def node_params(rows: int | None = None) -> PlannerParams:
    """Return the planner node's parameters (safety on), with ``rows`` obstacle rows."""
    params = method_preset('ours_safe')
    return params if rows is None else dataclasses.replace(params, obstacle_rows=rows)


def compare_rows(episodes: list[Episode], replay: Callable[[Any, Episode], list]
                 ) -> dict[str, Any]:
    """
    Replay each episode with every ROW_COUNTS number of rows, alternating the order.

    Returns per episode and row count the wall and CPU times, and the cost of one row per
    step (the least-squares slope of the CPU median over the row counts).
    """
    out: dict[str, Any] = {}
    for k, ep in enumerate(episodes):
        order = ROW_COUNTS if k % 2 == 0 else ROW_COUNTS[::-1]
        times = {}
        for rows in order:
            steps = replay(Planner(node_params(rows)), ep)
            times[rows] = {'wall': [s.wall_ms for s in steps], 'cpu': [s.cpu_ms for s in steps]}
        counts = np.array(ROW_COUNTS, float)
        cpu_median = np.array([np.median(times[r]['cpu']) for r in ROW_COUNTS])
        slope = float(np.polyfit(counts, cpu_median, 1)[0])
        out[ep.name] = {'steps': len(ep.observations), 'points': _mean_points(ep),
                        'by_rows': times, 'cpu_ms_per_row': slope}
    return out


def _mean_points(ep: Episode) -> float:
    """Return the mean number of obstacle points per observation."""
    return float(np.mean([len(o.obstacle_points) for o in ep.observations]))


__all__ = ['compare_rows', 'costmap_points', 'node_params', 'obstacle_episodes', 'scan_points',
           'with_static']
