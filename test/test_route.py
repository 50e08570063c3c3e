"""
RouteFollower (core/route.py): projection, the goal a lookahead ahead, the final goal.

Every expected value is worked out by hand from the route's geometry.
"""

import math

from legible_nav.core.route import RouteFollower
import numpy as np
import pytest


# an L: 10 m along +x, then 5 m along +y
L_ROUTE = [[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]]


def test_position_beside_the_route_projects_on_its_nearest_point():
    route = RouteFollower(L_ROUTE)
    assert route.length == 15.0
    assert route.project(np.array([4.0, 0.7])) == pytest.approx(4.0)
    assert route.project(np.array([8.0, 0.3])) == pytest.approx(8.0)
    # past the corner, on the outside: the nearest point is the corner's leg along +y
    assert route.project(np.array([10.6, 2.0])) == pytest.approx(12.0)


def test_the_first_projection_searches_the_whole_route_later_ones_a_window_ahead():
    # a route taken up midway (a new plan) projects anywhere; then no jump beyond 5 m ahead
    route = RouteFollower(L_ROUTE)
    assert route.project(np.array([10.6, 2.0])) == pytest.approx(12.0)
    route = RouteFollower(L_ROUTE)
    route.project(np.array([4.0, 0.0]))
    assert route.project(np.array([10.6, 2.0])) == pytest.approx(9.0)


def test_goal_is_the_route_point_a_lookahead_ahead_round_a_corner():
    route = RouteFollower(L_ROUTE)
    assert np.allclose(route.goal(np.array([2.0, 0.3]), 3.0), [5.0, 0.0])
    assert np.allclose(route.goal(np.array([5.5, 0.1]), 3.0), [8.5, 0.0])
    # 8.5 m along plus 3 m: 1.5 m up the second leg
    assert np.allclose(route.goal(np.array([8.5, -0.2]), 3.0), [10.0, 1.5])


def test_within_lookahead_of_the_end_the_goal_is_the_final_goal_with_its_heading():
    route = RouteFollower(L_ROUTE, final_heading=math.pi / 2)
    goal = route.goal(np.array([10.0, 2.5]), 3.0)
    assert goal.shape == (3,) and np.allclose(goal, [10.0, 5.0, math.pi / 2])
    plain = RouteFollower(L_ROUTE).goal(np.array([10.0, 2.5]), 3.0)
    assert plain.shape == (2,) and np.allclose(plain, [10.0, 5.0])
    assert np.allclose(route.final_goal, [10.0, 5.0, math.pi / 2])


def test_progress_never_goes_back():
    route = RouteFollower(L_ROUTE)
    route.project(np.array([6.0, 0.0]))
    # pushed back 0.8 m (a person in the way): the progress stays, the goal does not go back
    assert route.project(np.array([5.2, 0.0])) == pytest.approx(6.0)
    assert np.allclose(route.goal(np.array([5.2, 0.0]), 3.0), [9.0, 0.0])


def test_pushed_back_beyond_the_backtrack_the_progress_stays_on_its_segment():
    route = RouteFollower(L_ROUTE)
    route.project(np.array([6.0, 0.0]))
    # pushed back 1.5 m along the first leg: its search window starts at arc 5, so the
    # progress stays 6, the goal 9 m along (not the corner, arc 10, and (10, 3))
    assert route.project(np.array([4.5, 0.0])) == pytest.approx(6.0)
    assert np.allclose(route.goal(np.array([4.5, 0.0]), 3.0), [9.0, 0.0])


def test_a_hairpin_is_followed_in_order_on_the_way_back():
    # out along y = 0 and back along y = 1: on the way back the first leg is 1 m away
    route = RouteFollower([[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [0.0, 1.0]])
    for x in (2.0, 5.0, 8.0):
        route.project(np.array([x, 0.2]))
    route.project(np.array([10.0, 0.5]))
    assert route.project(np.array([6.0, 0.9])) == pytest.approx(15.0)
    # drifted to 0.3 m off the first leg on the way back: still on the way back
    assert route.project(np.array([4.0, 0.3])) == pytest.approx(17.0)


def test_a_route_crossing_itself_keeps_to_the_first_pass_at_the_crossing():
    # out along +x through (5, 0), round a loop, and back down through (5, 0) along x = 5
    route = RouteFollower([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0], [5.0, 5.0], [5.0, -5.0]])
    route.project(np.array([4.0, 0.0]))
    # 5 cm below the first pass, exactly on the last leg (arc 25.05): the robot is at arc 5
    assert route.project(np.array([5.0, -0.05])) == pytest.approx(5.0)


def test_a_single_point_route_is_its_final_goal_from_anywhere():
    route = RouteFollower([[3.0, 4.0]], final_heading=1.0)
    assert route.length == 0.0
    for position in ([0.0, 0.0], [3.0, 4.0], [-7.0, 2.0]):
        assert np.allclose(route.goal(np.array(position), 3.0), [3.0, 4.0, 1.0])


def test_repeated_points_are_the_same_route_without_them():
    repeated = RouteFollower([[0.0, 0.0], [0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 5.0],
                              [10.0, 5.0]])
    plain = RouteFollower(L_ROUTE)
    assert repeated.length == plain.length
    for position in ([1.0, 0.4], [9.0, -0.3], [10.2, 1.0], [10.0, 5.0]):
        goal = repeated.goal(np.array(position), 3.0)
        assert np.all(np.isfinite(goal))
        assert np.allclose(goal, plain.goal(np.array(position), 3.0))
    assert np.allclose(RouteFollower([[2.0, 2.0], [2.0, 2.0]]).goal(np.zeros(2), 1.0),
                       [2.0, 2.0])


def test_a_dense_route_of_ten_thousand_points_gives_the_same_goals():
    # a half circle of radius 10 about the origin from (10, 0), counter-clockwise
    phi = np.linspace(0.0, math.pi, 10_000)
    route = RouteFollower(np.column_stack([10 * np.cos(phi), 10 * np.sin(phi)]))
    assert route.length == pytest.approx(10 * math.pi, rel=1e-6)
    position = 10.3 * np.array([math.cos(0.5), math.sin(0.5)])      # 0.3 m outside, at 0.5 rad
    assert route.project(position) == pytest.approx(5.0, abs=1e-4)
    ahead = 0.5 + 3.0 / 10                                          # 3 m further: 0.3 rad
    assert np.allclose(route.goal(position, 3.0), 10 * np.array([math.cos(ahead),
                                                                 math.sin(ahead)]), atol=1e-4)


@pytest.mark.parametrize('points,message', [
    (np.zeros((0, 2)), 'at least one point'),
    ([[0.0, 0.0], [math.nan, 1.0]], 'finite'),
])
def test_a_route_without_points_or_with_non_finite_ones_is_refused(points, message):
    with pytest.raises(ValueError, match=message):
        RouteFollower(points)
