"""Obstacle points from occupancy grids and laser scans (legible_nav.core.occupancy)."""

import math

from legible_nav.core import occupancy
from legible_nav.core.obstacles import CROSSING_GAP, StaticObstacles
import numpy as np


def test_a_solid_block_gives_its_boundary_cells_at_their_centres_with_half_a_cell():
    cells = np.zeros((6, 8), np.int8)
    cells[1:5, 2:6] = 100                       # 4 x 4 occupied, 2 x 2 inside
    result = occupancy.grid_points(cells, 0.5, (0.0, 0.0, 0.0), 100)
    assert result.occupied == 16 and result.pool == 1
    assert len(result.points) == 12              # the ring, not the 4 inner cells
    np.testing.assert_allclose(result.points[:, 2], 0.25)
    xy = {(float(x), float(y)) for x, y in result.points[:, :2]}
    assert (1.25, 0.75) in xy and (2.75, 2.25) in xy     # corner cells (2, 1) and (5, 4)
    assert (1.75, 1.25) not in xy                          # inner cell (3, 2)


def test_grid_points_honour_the_origin_position_and_yaw():
    cells = np.zeros((3, 3), np.int8)
    cells[0, 2] = 100                 # column 2, row 0: centre (2.5, 0.5) cells from the corner
    result = occupancy.grid_points(cells, 0.2, (1.0, -2.0, math.pi / 2), 100)
    # rotated a quarter turn: +x of the grid is +y of the world
    np.testing.assert_allclose(result.points, [[1.0 - 0.1, -2.0 + 0.5, 0.1]], atol=1e-12)


def test_unknown_and_cells_below_the_threshold_are_free():
    cells = np.array([[-1, 99, 100, 64, 65]], np.int8)
    assert len(occupancy.grid_points(cells, 1.0, (0.0, 0.0, 0.0), 100).points) == 1
    assert len(occupancy.grid_points(cells, 1.0, (0.0, 0.0, 0.0), 65).points) == 3
    assert len(occupancy.grid_points(np.full((4, 4), -1, np.int8), 1.0, (0.0, 0.0, 0.0),
                                     1).points) == 0


def test_a_huge_grid_is_pooled_and_still_keeps_every_occupied_cell_covered():
    cells = np.zeros((4000, 4000), np.int8)
    cells[1000:1003, 17:3990] = 100            # a wall 3 cells thick
    cells[3999, 3999] = 100                     # one cell at the far corner
    result = occupancy.grid_points(cells, 0.05, (0.0, 0.0, 0.0), 100)
    assert result.pool == 4 and result.resolution == 0.2
    assert len(result.points) < 3000
    # every occupied cell's centre lies within its pooled cell, so within one pooled cell
    # size of a point
    j, i = np.nonzero(cells >= 100)
    centres = np.column_stack([(i + 0.5) * 0.05, (j + 0.5) * 0.05])[::97]
    gaps = StaticObstacles(result.points[:, :2]).distance(centres)
    assert gaps.max() <= result.resolution * math.sqrt(0.5) + 1e-9


def test_noise_over_a_grid_is_pooled_until_its_points_are_bounded():
    rng = np.random.default_rng(0)
    cells = np.where(rng.random((1000, 1000)) < 0.3, 100, 0).astype(np.int8)
    result = occupancy.grid_points(cells, 0.05, (0.0, 0.0, 0.0), 100, max_points=10_000)
    assert len(result.points) <= 10_000 and result.pool >= 2
    sparse = np.where(rng.random((1000, 1000)) < 0.005, 100, 0).astype(np.int8)
    assert occupancy.grid_points(sparse, 0.05, (0.0, 0.0, 0.0), 100, max_points=10_000
                                 ).pool == 1


def test_the_pool_factor_is_the_least_that_bounds_the_cells():
    assert occupancy.pool_factor(1000, 1000, 1_000_000) == 1
    assert occupancy.pool_factor(1001, 1000, 1_000_000) == 2
    assert occupancy.pool_factor(4000, 4000, 1_000_000) == 4
    assert occupancy.pool_factor(1, 10_000_000, 1_000_000) == 10


def test_laser_readings_outside_the_range_nan_and_inf_make_no_point():
    ranges = np.array([1.0, np.nan, np.inf, -np.inf, 0.05, 30.0, 2.0], np.float32)
    points = occupancy.laser_points(ranges, 0.0, math.pi / 2, 0.1, 10.0, (0.0, 0.0, 0.0))
    # beams 0 (1 m at 0 rad) and 6 (2 m at 3 pi: straight back)
    np.testing.assert_allclose(points, [[1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]], atol=1e-12)
    assert occupancy.laser_points(np.full(360, np.inf), -math.pi, math.pi / 180, 0.1, 10.0,
                                  (0.0, 0.0, 0.0)).shape == (0, 3)


def test_laser_points_are_placed_with_the_scanner_pose_in_the_world():
    robot = (2.0, 1.0, math.pi / 2)
    scanner = (0.3, 0.0, math.pi)            # 0.3 m ahead of the centre, looking back
    # as the planner node does: the returns in the robot frame, then placed with its pose
    on_robot = occupancy.laser_points(np.array([1.0]), 0.0, 0.1, 0.0, 5.0, scanner)
    np.testing.assert_allclose(on_robot, [[-0.7, 0.0, 0.0]], atol=1e-12)
    points = occupancy.placed_points(on_robot, robot)
    np.testing.assert_allclose(points, [[2.0, 0.3, 0.0]], atol=1e-12)   # 1 m behind: -y


def test_a_dense_scan_is_thinned_but_a_wall_keeps_returns_closer_than_the_crossing_gap():
    beams = 100_000
    angles = -math.pi + np.arange(beams) * (2 * math.pi / beams)
    wall = StaticObstacles(polygons=(np.array([[2.0, -50.0], [2.0, 50.0]]),))
    ranges = wall.ray_cast(np.zeros(2), angles, 8.0)
    points = occupancy.laser_points(ranges, -math.pi, 2 * math.pi / beams, 0.1, 8.0,
                                    (0.0, 0.0, 0.0))
    assert 0 < len(points) < np.isfinite(ranges).sum() / 10
    along = np.sort(points[:, 1])
    assert np.diff(along).max() < 2 * CROSSING_GAP
    np.testing.assert_allclose(points[:, 0], 2.0, atol=1e-9)


def test_thinning_keeps_points_farther_apart_than_the_spacing_in_their_order():
    points = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(occupancy.thin_points(points, 0.05), points[[0, 2, 3]])


def test_within_any_picks_the_points_near_some_centre():
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 5.0, 0.0]])
    np.testing.assert_array_equal(
        occupancy.within_any(points, np.array([[0.0, 0.5], [5.0, 4.0]]), 1.0),
        [True, False, True])
    assert not occupancy.within_any(points, np.zeros((0, 2)), 1.0).any()
