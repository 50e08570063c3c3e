"""
The paper's metrics (§V-B) and the extras of docs/algorithm.md §8, on state arrays.

States are (T+1, 4) arrays [px, py, theta, v] sampled every dt. Angles are wrapped only where
compared (intent-reveal time).
"""

from __future__ import annotations

from functools import lru_cache
import math
from typing import Any, Sequence

from legible_nav.core import dynamics
from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.inconvenience import convenience, goal_vector
from legible_nav.core.obstacles import StaticObstacles
from legible_nav.core.params import AgentCost, method_preset
from legible_nav.core.planner import Planner
from legible_nav.core.scp import goal_heading_near
import numpy as np


INTENT_THRESHOLD = 0.05      # rad: heading change that reveals the passing side
GOAL_REACHED = 0.3           # m: distance that counts as at the goal for time_to_goal


def velocities(states: np.ndarray) -> np.ndarray:
    """Vector velocities v [cos(theta), sin(theta)], (T+1, 2)."""
    return states[:, 3:4] * np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], -1)


def min_dist(robot: np.ndarray, humans: np.ndarray | list[np.ndarray]) -> float:
    """Smallest robot-human distance over all states and humans (m)."""
    humans = np.asarray(humans, float).reshape(-1, len(robot), 4)
    if len(humans) == 0:
        return math.inf
    d = np.hypot(humans[:, :, 0] - robot[None, :, 0], humans[:, :, 1] - robot[None, :, 1])
    return float(d.min())


def path_irregularity(states: np.ndarray, goal: np.ndarray) -> float:
    """PI: sum over t of the angle between the velocity and the direction to the goal."""
    vel = velocities(states)
    to_goal = np.asarray(goal, float)[:2] - states[:, :2]
    norm = np.linalg.norm(vel, axis=1) * np.linalg.norm(to_goal, axis=1)
    keep = norm > 0
    cos = np.sum(vel[keep] * to_goal[keep], axis=1) / norm[keep]
    return float(np.sum(np.arccos(np.clip(cos, -1.0, 1.0))))


def distance_to_goal(states: np.ndarray, goal: np.ndarray) -> float:
    """D2G: final distance to the goal position (m)."""
    return float(np.hypot(*(states[-1, :2] - np.asarray(goal, float)[:2])))


def acceleration_sum(states: np.ndarray, dt: float) -> float:
    """ACC: (1/dt) sum_t ||v_{t+1} - v_t|| with vector velocities (m/s^2 summed)."""
    dv = np.diff(velocities(states), axis=0)
    return float(np.sum(np.linalg.norm(dv, axis=1)) / dt)


def path_length(states: np.ndarray) -> float:
    """Length of the travelled polyline (m)."""
    return float(np.sum(np.linalg.norm(np.diff(states[:, :2], axis=0), axis=1)))


def jerk(states: np.ndarray, dt: float) -> float:
    """Mean norm of the second difference of vector velocity over dt^2 (m/s^3)."""
    vel = velocities(states)
    if len(vel) < 3:
        return 0.0
    d2 = vel[2:] - 2 * vel[1:-1] + vel[:-2]
    return float(np.mean(np.linalg.norm(d2, axis=1)) / dt**2)


def intent_reveal_time(states: np.ndarray, dt: float,
                       threshold: float = INTENT_THRESHOLD) -> float | None:
    """First time (s) the heading leaves the initial heading by more than threshold."""
    dev = np.abs(dynamics.wrap_angle(states[:, 2] - states[0, 2]))
    idx = np.flatnonzero(dev > threshold)
    return float(idx[0] * dt) if idx.size else None


def time_to_goal(states: np.ndarray, goal: np.ndarray, dt: float,
                 tolerance: float = GOAL_REACHED) -> float | None:
    """First time (s) within tolerance of the goal, None if never."""
    d = np.hypot(*(states[:, :2] - np.asarray(goal, float)[:2]).T)
    idx = np.flatnonzero(d <= tolerance)
    return float(idx[0] * dt) if idx.size else None


def goal_reached_tolerance(goal_tolerance: float) -> float:
    """Return the distance (m) that counts as at the goal: the scenario's, else GOAL_REACHED."""
    return goal_tolerance if goal_tolerance > 0 else GOAL_REACHED


def min_clearance(states: np.ndarray, walls: Sequence[Wall] = (),
                  obstacles: StaticObstacles | None = None) -> float | None:
    """
    Return the smallest distance (m) from the agent's centre to a wall or obstacle surface.

    Over every state: to each wall's line on its free side (negative beyond it) and to the
    obstacles' surfaces (``StaticObstacles.distance``, negative inside a polygon); None when
    there is neither.
    """
    positions = np.asarray(states, float)[:, :2]
    found = [float(np.min(positions @ n - b)) for n, b in (w.halfplane() for w in walls)]
    if obstacles is not None and len(obstacles):
        found.append(float(np.min(obstacles.distance(positions))))
    return min(found) if found else None


def min_time_to_collision(robot: np.ndarray, humans: np.ndarray | list[np.ndarray],
                          radius: float = 1.0) -> float | None:
    """
    Smallest constant-velocity time to reach ``radius`` over the episode (s).

    0 when already within radius; None when no extrapolation ever reaches it.
    """
    humans = np.asarray(humans, float).reshape(-1, len(robot), 4)
    best = math.inf
    vr = velocities(robot)
    for h in humans:
        dp = h[:, :2] - robot[:, :2]
        dv = velocities(h) - vr
        a = np.sum(dv * dv, 1)
        b = 2 * np.sum(dp * dv, 1)
        c = np.sum(dp * dp, 1) - radius**2
        if np.any(c <= 0):
            return 0.0
        disc = b * b - 4 * a * c
        ok = (a > 1e-12) & (disc >= 0)
        tau = np.where(ok, (-b - np.sqrt(np.where(ok, disc, 0))) / (2 * np.where(ok, a, 1)),
                       np.inf)
        tau = tau[(tau >= 0)]
        if tau.size:
            best = min(best, float(tau.min()))
    return None if math.isinf(best) else best


@lru_cache(maxsize=1024)
def solo_convenience(start: tuple, goal: tuple, steps: int, dt: float) -> float:
    """
    Return c of the trajectory the agent would drive alone over the episode.

    Closed loop with the 'ours' planner and nobody around (its ideal plan every step), no
    noise, exact dynamics: the yardstick every agent's realised inconvenience is measured
    against, whatever method drove it.
    """
    planner = Planner(method_preset('ours'), name='solo')
    x = np.array(start, float)
    states = [x]
    for _ in range(steps):
        u = planner.plan(Observation(robot_state=x, robot_goal=np.array(goal),
                                     human_states=np.zeros((0, 4)),
                                     human_goals=np.zeros((0, 3)))).control
        x = np.array(dynamics.step_scalar(x, u, dt))
        states.append(x)
    g = goal_heading_near(np.array(goal), np.array(start, float))
    g4 = goal_vector(g)
    return convenience(np.array(states), g4, AgentCost().inconvenience_weights)


def realised_inconvenience(states: np.ndarray, goal: np.ndarray, dt: float) -> float:
    """
    J_incon of the executed trajectory: c(executed) / c(alone) - 1.

    c is the paper's convenience (weights [1, 1, 0.1], goal [gx, gy, heading, 0]) over the
    whole episode; "alone" is ``solo_convenience``. 0 means the interaction cost the agent
    nothing; the robot/human ratio of these is the equity ratio.
    """
    x0 = states[0]
    g = goal_heading_near(np.asarray(goal, float), x0)
    g4 = goal_vector(g)
    c_exec = convenience(states, g4, AgentCost().inconvenience_weights)
    c_solo = solo_convenience(tuple(float(v) for v in x0), tuple(float(v) for v in g),
                              len(states) - 1, float(dt))
    return float(c_exec / max(c_solo, 1e-9) - 1.0)


def agent_metrics(states: np.ndarray, goal: np.ndarray, dt: float) -> dict[str, Any]:
    """Every per-agent metric of one trajectory."""
    return {
        'pi': path_irregularity(states, goal),
        'd2g': distance_to_goal(states, goal),
        'acc': acceleration_sum(states, dt),
        'path_length': path_length(states),
        'inconvenience': realised_inconvenience(states, goal, dt),
        'jerk': jerk(states, dt),
        'intent_reveal_time': intent_reveal_time(states, dt),
        'time_to_goal': time_to_goal(states, goal, dt),
    }


def timing_stats(values_ms: Sequence[float] | np.ndarray, key: str = '{}',
                 empty: float | None = None) -> dict[str, float | None]:
    """
    Return the median, p95 and max of times (ms): the one home of these statistics.

    ``key`` names the entries from 'median', 'p95' and 'max' ('{}_ms' gives 'median_ms',
    'cpu_{}_ms' gives 'cpu_median_ms'); ``empty`` is every entry's value without times.
    """
    names = [key.format(stat) for stat in ('median', 'p95', 'max')]
    arr = np.asarray(values_ms, float)
    if not arr.size:
        return dict.fromkeys(names, empty)
    return dict(zip(names, (float(np.median(arr)), float(np.percentile(arr, 95)),
                            float(arr.max()))))


def episode_metrics(result) -> dict[str, Any]:
    """Return the JSON-ready metrics of an EpisodeResult (the `episode --json` schema)."""
    humans = [agent_metrics(result.human_states[i], result.human_goals[i], result.dt)
              for i in range(len(result.human_states))]
    robot = agent_metrics(result.robot_states, result.robot_goal, result.dt)
    human_incon = humans[0]['inconvenience'] if humans else None
    equity = None
    if human_incon is not None and abs(human_incon) > 1e-9:
        equity = robot['inconvenience'] / human_incon
    fallbacks = sum(1 for m in result.modes if m != 'planning')
    scenario = result.scenario
    reached = time_to_goal(result.robot_states, result.robot_goal, result.dt,
                           goal_reached_tolerance(scenario.goal_tolerance))
    obstacles = StaticObstacles(scenario.obstacle_points(), scenario.obstacle_polygons())
    return {
        'scenario': result.scenario.name, 'method': result.method,
        'human_model': ','.join(sorted(set(result.human_models))), 'seed': result.seed,
        'steps': int(len(result.robot_states) - 1),
        'min_dist': min_dist(result.robot_states, result.human_states),
        'min_ttc': min_time_to_collision(result.robot_states, result.human_states),
        # the robot at its goal within the scenario's goal_tolerance (GOAL_REACHED if 0)
        'success': reached is not None, 'time_to_goal': reached,
        'min_clearance': min_clearance(result.robot_states, scenario.walls, obstacles),
        'equity_ratio': equity,
        'robot': robot,
        'human': humans[0] if humans else None,
        'humans': humans,
        'planning_ms': timing_stats(result.planning_ms),
        'fallback_steps': fallbacks,
    }


# --- the planner's /diagnostics as episode metrics ------------------------------------------

#: The name of the planner node's DiagnosticStatus ends with this (nodes/planner.py).
PLANNER_STATUS_SUFFIX = 'legible_nav planner'
#: The planning-time statistics of the ``episode --json`` schema (those of ``timing_stats``).
EPISODE_PLANNING_STATS = ('median', 'p95', 'max')


def planner_status_values(statuses: list[Any]) -> list[dict[str, str]]:
    """
    Return the key/values of each legible_nav planner status among statuses, in order.

    statuses are the DiagnosticStatus messages of one /diagnostics message, as rclpy, rosbags
    or mcap_ros2 decode them (only ``name`` and ``values`` are read).
    """
    return [{kv.key: kv.value for kv in status.values} for status in statuses
            if status.name.endswith(PLANNER_STATUS_SUFFIX)]


def diagnostic_number(text: str | None) -> float | None:
    """
    Parse one /diagnostics value as a finite float, else None.

    The planner sends a missing number as '' (older versions as 'None'); what is absent,
    not a number, or not finite (no JSON value) becomes None.
    """
    try:
        number = float(text)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def planner_episode_metrics(values: dict[str, str],
                            planning_stats: tuple[str, ...] = EPISODE_PLANNING_STATS,
                            ) -> dict[str, Any]:
    """
    Return the episode metrics in the planner's /diagnostics key/values (its last status).

    ``planning_ms`` maps each of planning_stats (of median, p95, mean, max) to the planner's
    ``planning_ms_<stat>``, None when absent; the counts ``plans``, ``deadline_overruns``,
    ``deadline_hits`` and ``fallback_steps`` are 0 when absent.
    """
    def count(key: str) -> int:
        return int(diagnostic_number(values.get(key)) or 0)

    return {
        'plans': count('plans'),
        'planning_ms': {stat: diagnostic_number(values.get(f'planning_ms_{stat}'))
                        for stat in planning_stats},
        'deadline_overruns': count('deadline_overruns'),
        'deadline_hits': count('deadline_hits'),
        'fallback_steps': count('fallback_steps'),
    }
