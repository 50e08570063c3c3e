"""Static obstacles as an occupancy grid (sim/occupancy_map.py), without ROS."""

from legible_nav.core.obstacles import StaticObstacles
from legible_nav.sim.occupancy_map import FREE, occupancy_map, OCCUPIED
import numpy as np
import pytest


BOX = np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 2.0], [1.0, 2.0]])
PILLAR = [5.0, -1.0, 0.5]
WALL = np.array([[0.0, -3.0], [6.0, -3.0]])


def cell_at(grid, x, y):
    """Return the value of the cell holding (x, y)."""
    col = int((x - grid.origin[0]) // grid.resolution)
    row = int((y - grid.origin[1]) // grid.resolution)
    return grid.cells[row, col]


@pytest.fixture(scope='module')
def grid():
    return occupancy_map(StaticObstacles([PILLAR], (BOX, WALL)), resolution=0.1, margin=1.0)


def test_the_grid_covers_the_obstacles_plus_the_margin_on_multiples_of_the_resolution(grid):
    # x from 0 to 6 (the wall), y from -3 (the wall) to 2 (the box), 1 m around.
    assert grid.origin == pytest.approx((-1.0, -4.0))
    assert (grid.width, grid.height) == (80, 70)
    assert grid.cells.dtype == np.int8
    assert set(np.unique(grid.cells)) == {FREE, OCCUPIED}


def test_cells_inside_a_polygon_or_circle_are_occupied_and_cells_outside_free(grid):
    assert cell_at(grid, 2.0, 1.5) == OCCUPIED          # the box's middle
    assert cell_at(grid, 5.0, -1.0) == OCCUPIED         # the pillar's centre
    assert cell_at(grid, 5.0, -0.58) == OCCUPIED        # just inside its edge
    assert cell_at(grid, 5.0, -0.35) == FREE            # just outside
    assert cell_at(grid, 2.0, 0.75) == FREE
    assert cell_at(grid, 0.0, 0.0) == FREE
    # Every occupied cell's centre is within half a cell of an obstacle, and only those: the
    # wall at y = -3, on the edge between two rows, marks both.
    obstacles = StaticObstacles([PILLAR], (BOX, WALL))
    distance = obstacles.distance(grid.cell_centers().reshape(-1, 2)).reshape(grid.cells.shape)
    assert np.array_equal(grid.cells == OCCUPIED, distance <= 0.05 + 1e-9)


def test_a_thin_wall_makes_an_unbroken_line_of_occupied_cells(grid):
    row = round((-3.0 - grid.origin[1]) / grid.resolution)     # the edge below row `row`
    cols = [int((x - grid.origin[0]) // grid.resolution) for x in (0.05, 5.95)]
    assert np.all(grid.cells[row - 1:row + 1, cols[0]:cols[1] + 1] == OCCUPIED)
    assert cell_at(grid, 3.0, -2.8) == FREE and cell_at(grid, 3.0, -3.2) == FREE


def test_the_occupied_points_are_the_cell_centres_with_half_a_cell_radius(grid):
    points = grid.occupied_points()
    assert len(points) == np.count_nonzero(grid.cells == OCCUPIED)
    assert np.all(points[:, 2] == 0.05)
    box = (points[:, 0] > 1.0) & (points[:, 0] < 3.0) & (points[:, 1] > 1.0) & \
        (points[:, 1] < 2.0)
    assert np.count_nonzero(box) == 20 * 10


def test_without_obstacles_there_is_no_map_and_a_bad_resolution_is_refused():
    assert occupancy_map(StaticObstacles(), 0.05, 1.0) is None
    with pytest.raises(ValueError, match='resolution must be > 0'):
        occupancy_map(StaticObstacles([PILLAR]), 0.0, 1.0)
    with pytest.raises(ValueError, match='margin must be >= 0'):
        occupancy_map(StaticObstacles([PILLAR]), 0.05, -1.0)
