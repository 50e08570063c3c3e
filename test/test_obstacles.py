"""
StaticObstacles (core/obstacles.py): distances, the half-plane rows, ray casting.

Every expected value is worked out by hand from the geometry.
"""

import math

from legible_nav.core.obstacles import INACTIVE_BOUND, StaticObstacles
import numpy as np
import pytest


SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])    # 2 m x 2 m


def test_distance_to_a_polygon_is_to_its_nearest_edge_or_corner_and_negative_inside():
    square = StaticObstacles(polygons=(SQUARE,))
    d = square.distance(np.array([[3.0, 1.0], [3.0, 3.0], [1.0, 1.0]]))
    assert np.allclose(d, [1.0, math.sqrt(2.0), -1.0])


def test_inside_a_polygon_the_nearest_edge_gives_the_distance_and_the_row():
    square = StaticObstacles(polygons=(SQUARE,))
    inside = np.array([[1.0, 1.9]])                    # 0.1 m below the top edge y = 2
    assert square.distance(inside)[0] == pytest.approx(-0.1)
    rows = square.halfplanes(inside, inside[0], clearance=0.5, n_rows=1, reach=5.0)
    assert np.allclose(rows[0, 0], [0.0, 1.0, 2.5])    # out through the top: y >= 2.5


def test_distance_to_a_circle_is_from_its_surface_and_to_a_thin_wall_from_the_segment():
    circle = StaticObstacles(points=np.array([[0.0, 0.0, 0.5]]))
    assert np.allclose(circle.distance(np.array([[2.0, 0.0], [0.0, 0.2]])), [1.5, -0.3])
    wall = StaticObstacles(polygons=(np.array([[0.0, 0.0], [4.0, 0.0]]),))
    assert np.allclose(wall.distance(np.array([[2.0, 0.3], [2.0, -0.3], [5.0, 0.0]])),
                       [0.3, 0.3, 1.0])
    assert np.all(np.isinf(StaticObstacles().distance(np.zeros((2, 2)))))


def test_distance_finds_a_big_circle_behind_many_small_points():
    # eight laser returns 3 m away, a 2.5 m pillar whose centre is 3.5 m away (surface 1 m)
    angles = np.linspace(2.0, 4.0, 8)
    returns = np.column_stack([3 * np.cos(angles), 3 * np.sin(angles), np.zeros(8)])
    pillar = np.array([[3.5, 0.0, 2.5]])
    both = StaticObstacles(points=np.vstack([returns, pillar]))
    assert both.distance(np.zeros((1, 2)))[0] == pytest.approx(1.0)


def rows_hold(rows: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Tell for each of points (T, 2) whether it meets every row (K, T, 3) of its step."""
    return np.all(np.einsum('ktj,tj->kt', rows[..., :2], points) >= rows[..., 2] - 1e-9,
                  axis=0)


def test_halfplanes_keep_every_point_that_meets_them_clear_of_a_convex_polygon():
    square = StaticObstacles(polygons=(SQUARE,))
    # a straight linearisation passing above and to the right of the square, 0.6 m away
    positions = np.column_stack([np.linspace(-1.0, 4.0, 11), np.full(11, 2.6)])
    rows = square.halfplanes(positions, np.array([-1.5, 2.6]), clearance=0.5, n_rows=3,
                             reach=5.0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        moved = positions + rng.uniform(-2.0, 2.0, positions.shape)
        keep = rows_hold(rows, moved)
        # a point that meets its step's rows is at least the clearance from the square
        assert np.all(square.distance(moved[keep]) >= 0.5 - 1e-9)
    assert np.all(rows_hold(rows, positions))        # the linearisation itself meets them


def test_halfplanes_keep_a_plan_clear_of_a_circle_by_the_clearance():
    pillar = StaticObstacles(points=np.array([[2.0, 0.0, 0.4]]))
    positions = np.column_stack([np.linspace(0.0, 4.0, 9), np.full(9, 1.2)])
    rows = pillar.halfplanes(positions, np.array([-0.5, 1.2]), clearance=0.5, n_rows=2,
                             reach=3.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        moved = positions + rng.uniform(-1.5, 1.5, positions.shape)
        keep = rows_hold(rows, moved)
        assert np.all(pillar.distance(moved[keep]) >= 0.5 - 1e-9)


def test_a_point_behind_the_first_row_is_covered_and_makes_no_row():
    # two points on the x axis beyond each other, seen from (0, 0): the farther one is
    # behind the nearer one's row x <= 1 - clearance, so it is covered
    points = StaticObstacles(points=np.array([[1.0, 0.0, 0.0], [1.5, 0.0, 0.0]]))
    rows = points.halfplanes(np.array([[0.0, 0.0]]), np.array([-0.1, 0.0]), clearance=0.2,
                             n_rows=3, reach=5.0)
    assert np.allclose(rows[0, 0], [-1.0, 0.0, -1.0 + 0.2])
    assert np.all(rows[1:, 0, :2] == 0.0) and np.all(rows[1:, 0, 2] == INACTIVE_BOUND)


def test_a_point_on_the_other_side_makes_a_second_row_and_far_ones_none():
    points = StaticObstacles(points=np.array([[1.0, 0.0, 0.0], [-1.5, 0.0, 0.0],
                                              [0.0, 9.0, 0.0]]))
    rows = points.halfplanes(np.array([[0.0, 0.0]]), np.array([0.0, -0.1]), clearance=0.2,
                             n_rows=3, reach=3.0)
    assert np.allclose(rows[0, 0], [-1.0, 0.0, -0.8])       # x <= 0.8
    assert np.allclose(rows[1, 0], [1.0, 0.0, -1.3])        # x >= -1.3
    assert rows[2, 0, 2] == INACTIVE_BOUND                  # (0, 9) is beyond reach


def test_steps_after_a_linearisation_crosses_a_wall_take_their_rows_before_it():
    # a thin wall along x = 0; the linearisation walks straight through it from x = -2
    wall = StaticObstacles(polygons=(np.array([[0.0, -5.0], [0.0, 5.0]]),))
    positions = np.column_stack([np.linspace(-1.5, 2.0, 8), np.zeros(8)])
    rows = wall.halfplanes(positions, np.array([-2.0, 0.0]), clearance=0.5, n_rows=1,
                           reach=10.0)
    # every step, those beyond the wall too, is kept on the start's side: x <= -0.5
    assert np.allclose(rows[0, :, :2], [[-1.0, 0.0]] * 8)
    assert np.allclose(rows[0, :, 2], 0.5)
    assert np.all(wall.crossed(np.array([[-0.5, 0.0]]), np.array([[0.5, 0.0]])))
    assert not np.any(wall.crossed(np.array([[-0.5, 0.0]]), np.array([[-0.1, 3.0]])))


def test_ray_cast_hits_the_nearest_polygon_edge_or_circle():
    obstacles = StaticObstacles(points=np.array([[5.0, 0.0, 1.0], [0.0, 3.0, 0.0]]),
                                polygons=(np.array([[-3.0, -1.0], [-3.0, 1.0]]),
                                          SQUARE + [-1.0, -6.0]))
    angles = np.array([0.0, math.pi, math.pi / 2, -math.pi / 2, math.pi / 4])
    ranges = obstacles.ray_cast(np.zeros(2), angles, max_range=10.0)
    # +x: the circle's near side at 4; -x: the thin wall at 3; +y: only a radius-0 point
    # (not hit); -y: the square's top edge at y = -4; 45 degrees: nothing
    assert np.allclose(ranges[:4], [4.0, 3.0, np.inf, 4.0])
    assert np.isinf(ranges[4])


def test_ray_cast_adds_discs_and_leaves_out_what_is_beyond_max_range():
    circle = StaticObstacles(points=np.array([[5.0, 0.0, 1.0]]))
    angles = np.array([0.0, math.pi])
    assert np.allclose(circle.ray_cast(np.zeros(2), angles, 3.0), [np.inf, np.inf])
    person = np.array([[-2.0, 0.0, 0.5]])
    assert np.allclose(circle.ray_cast(np.zeros(2), angles, 10.0, discs=person), [4.0, 1.5])
    # from inside a circle the ray leaves through its far side
    assert circle.ray_cast(np.array([5.0, 0.0]), np.array([0.0]), 10.0)[0] == \
        pytest.approx(1.0)


def test_an_ibr_round_builds_every_agent_s_rows_in_one_call_each_solve_then_finds_them(
        monkeypatch):
    from legible_nav.core.datatypes import Observation
    from legible_nav.core.params import method_preset
    from legible_nav.core.planner import Planner

    params = method_preset('ours')
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 0.8], robot_goal=[8.0, 0.0],
                      human_states=[[6.0, 1.5, math.pi, 0.8], [5.0, -2.0, 1.2, 0.8]],
                      human_goals=[[0.0, 1.5], [6.0, 4.0]],
                      obstacle_points=np.array([[3.0, 0.6, 0.3], [4.0, -0.8, 0.0]]))
    calls = []
    halfplanes = StaticObstacles.halfplanes

    def counted(self, positions, *args, **kwargs):
        calls.append(np.asarray(positions).ndim)
        return halfplanes(self, positions, *args, **kwargs)

    monkeypatch.setattr(StaticObstacles, 'halfplanes', counted)
    planner = Planner(params)
    planner.plan(obs)
    calls.clear()
    planner.plan(obs)
    # one call per ideal SCP iteration and per IBR round, each for all three agents
    assert 0 < len(calls) <= params.ego.ideal_iterations + params.ibr_rounds
    assert all(ndim == 3 for ndim in calls)


def test_among_obstacles_ibr_rounds_before_the_last_take_the_early_tolerance(osqp_tolerances):
    from legible_nav.core.datatypes import Observation
    from legible_nav.core.params import method_preset
    from legible_nav.core.planner import Planner

    params = method_preset('ours')
    early = params.solver.early_tolerance
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 0.8], robot_goal=[8.0, 0.0],
                      human_states=[[6.0, 1.5, math.pi, 0.8], [5.0, -2.0, 1.2, 0.8]],
                      human_goals=[[0.0, 1.5], [6.0, 4.0]],
                      obstacle_points=np.array([[3.0, 0.6, 0.3]]))
    used = osqp_tolerances
    Planner(params).plan(obs)
    n_ideal = params.ego.ideal_iterations
    assert used[:n_ideal] == [early] * (n_ideal - 1) + [None]
    rounds = used[n_ideal:]
    # the first K - 1 rounds (three agents each) early, the last at the full tolerance
    first_full = rounds.index(None)
    assert first_full >= 3 * (params.ibr_rounds - 1)
    assert set(rounds[:first_full]) == {early} and set(rounds[first_full:]) == {None}
    assert len(rounds) - first_full >= 3
