"""
The paper's metrics (PI, D2G, ACC, MinDist) and path length on hand-built trajectories.

Each trajectory is built from its definition (positions, headings, speeds), not by the
simulator, and every expected value is worked out by hand in the test.
"""

import math

from legible_nav.core.datatypes import Wall
from legible_nav.core.obstacles import StaticObstacles
from legible_nav.evaluation import metrics
import numpy as np
import pytest


DT = 0.1
T = 50          # steps: states 0..T, as in a 5 s episode


def straight_line(speed: float = 1.0, start=(0.0, 0.0), heading: float = 0.0,
                  steps: int = T) -> np.ndarray:
    """Constant speed along a straight line."""
    t = np.arange(steps + 1) * DT
    x = start[0] + speed * t * math.cos(heading)
    y = start[1] + speed * t * math.sin(heading)
    return np.column_stack([x, y, np.full_like(t, heading), np.full_like(t, speed)])


def circle(radius: float = 2.0, rate: float = 0.4, steps: int = T) -> np.ndarray:
    """Constant-rate turn on a circle about the origin, counter-clockwise, from (radius, 0)."""
    phi = rate * np.arange(steps + 1) * DT            # polar angle of the position
    speed = rate * radius
    return np.column_stack([radius * np.cos(phi), radius * np.sin(phi), phi + math.pi / 2,
                            np.full_like(phi, speed)])


def stop(heading: float = 0.0) -> np.ndarray:
    """From 1 m/s brake at 1 m/s^2 to rest in 1 s (10 steps), then stand for 40 steps."""
    v = np.concatenate([1.0 - np.arange(11) * DT, np.zeros(T - 10)])
    v[10] = 0.0
    # Exact positions of constant deceleration: the step advances by the mean speed.
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT)])
    return np.column_stack([s * math.cos(heading), s * math.sin(heading),
                            np.full_like(v, heading), v])


def test_straight_line_to_goal_has_no_irregularity_and_no_acceleration():
    states = straight_line()
    goal = np.array([10.0, 0.0])
    assert metrics.path_irregularity(states, goal) == pytest.approx(0.0, abs=1e-12)
    assert metrics.acceleration_sum(states, DT) == pytest.approx(0.0, abs=1e-12)
    assert metrics.path_length(states) == pytest.approx(5.0)        # 1 m/s for 5 s
    assert metrics.distance_to_goal(states, goal) == pytest.approx(5.0)
    assert metrics.jerk(states, DT) == pytest.approx(0.0, abs=1e-9)


def test_straight_line_off_the_goal_direction_sums_the_angle_over_every_state():
    # Heading 0 with the goal straight up from the start: the angle to the goal grows from
    # pi/2 as the agent moves; compute each term from the geometry.
    states = straight_line()
    goal = np.array([0.0, 3.0])
    expected = sum(math.atan2(3.0, -x) for x in states[:, 0])    # angle of (-x, 3) to +x
    assert metrics.path_irregularity(states, goal) == pytest.approx(expected)
    assert metrics.distance_to_goal(states, goal) == pytest.approx(math.hypot(5.0, 3.0))


def test_constant_rate_turn_about_the_goal():
    radius, rate = 2.0, 0.4
    states = circle(radius, rate)
    goal = np.array([0.0, 0.0])                 # the centre: always at right angles
    assert metrics.path_irregularity(states, goal) == pytest.approx((T + 1) * math.pi / 2)
    assert metrics.distance_to_goal(states, goal) == pytest.approx(radius)
    # Each step turns the velocity vector by rate*dt: |dv| = 2 v sin(rate dt / 2).
    speed = rate * radius
    chord = 2 * math.sin(rate * DT / 2)
    assert metrics.acceleration_sum(states, DT) == pytest.approx(T * speed * chord / DT)
    assert metrics.path_length(states) == pytest.approx(T * radius * chord)
    # The heading turns 0.04 rad per step: more than 0.05 rad from step 2 (0.2 s) on.
    assert metrics.intent_reveal_time(states, DT) == pytest.approx(0.2)


def test_stop_skips_the_at_rest_terms_of_pi_and_counts_the_braking_in_acc():
    states = stop()
    goal = np.array([10.0, 0.0])
    assert metrics.path_irregularity(states, goal) == pytest.approx(0.0, abs=1e-12)
    # Speed falls 1 -> 0 along one line: sum |dv| = 1 m/s, over dt.
    assert metrics.acceleration_sum(states, DT) == pytest.approx(1.0 / DT)
    assert metrics.path_length(states) == pytest.approx(0.5)       # v0^2 / (2 b)
    assert metrics.distance_to_goal(states, goal) == pytest.approx(9.5)


def test_stop_facing_away_counts_pi_only_while_moving():
    states = stop(heading=math.pi)
    goal = np.array([10.0, 0.0])
    moving = int(np.sum(states[:, 3] > 0))      # 10 states; the 41 at rest are skipped
    assert moving == 10
    assert metrics.path_irregularity(states, goal) == pytest.approx(moving * math.pi)
    assert math.isfinite(metrics.path_irregularity(states, states[-1, :2]))


def test_min_dist_of_two_agents_passing_with_a_lateral_offset():
    robot = straight_line()                                     # (0, 0) -> (5, 0)
    human = straight_line(start=(10.0, 1.5), heading=math.pi)   # (10, 1.5) -> (5, 1.5)
    assert metrics.min_dist(robot, human[None]) == pytest.approx(1.5)
    # Halfway (t = 2.5 s) they are 5 m apart in x: check a sample that is not the minimum.
    assert math.hypot(*(robot[25, :2] - human[25, :2])) == pytest.approx(math.hypot(5, 1.5))


def test_min_dist_takes_the_closest_of_several_humans():
    robot = straight_line()
    far = straight_line(start=(10.0, 3.0), heading=math.pi)
    standing = np.tile([2.0, 0.4, 0.0, 0.0], (T + 1, 1))     # next to the robot's path
    assert metrics.min_dist(robot, np.stack([far, standing])) == pytest.approx(0.4)


def test_min_dist_without_humans_is_infinite():
    assert metrics.min_dist(straight_line(), np.zeros((0, T + 1, 4))) == math.inf


def test_min_clearance_is_to_the_nearest_wall_or_obstacle_surface():
    robot = straight_line()                                     # (0, 0) -> (5, 0)
    wall = Wall((-1.0, 1.0), (6.0, 1.0), (0.0, 0.0))            # the line y = 1
    assert metrics.min_clearance(robot, (wall,)) == pytest.approx(1.0)
    pillar = StaticObstacles(points=np.array([[2.5, -0.8, 0.3]]))
    assert metrics.min_clearance(robot, (wall,), pillar) == pytest.approx(0.5)
    table = StaticObstacles(polygons=(np.array([[6.0, -1.0], [7.0, -1.0], [7.0, 1.0],
                                                [6.0, 1.0]]),))
    assert metrics.min_clearance(robot, (), table) == pytest.approx(1.0)   # from (5, 0)


def test_min_clearance_is_negative_beyond_a_wall_and_none_without_any():
    robot = straight_line()
    wall = Wall((3.0, -2.0), (3.0, 2.0), (0.0, 0.0))            # x = 3, crossed by 2 m
    assert metrics.min_clearance(robot, (wall,)) == pytest.approx(-2.0)
    assert metrics.min_clearance(robot) is None
    assert metrics.min_clearance(robot, (), StaticObstacles()) is None
