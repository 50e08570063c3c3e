"""
Scenarios: the head-on set matches the reference code's states; scenario files are validated.

``data/headon_robot_states.csv``: the robot's start and goal of each of the 199 head-on runs
as the paper's reference code generates them (run, sx, sy, stheta, sv, gx, gy, gtheta, gv).
"""

import math
from pathlib import Path

from legible_nav.sim.scenarios import (head_on, HEAD_ON_RUNS, load_scenario_file, parse_scenario,
                                       scenario_from_dict)
import numpy as np
import pytest


REFERENCE_CSV = Path(__file__).resolve().parent / 'data' / 'headon_robot_states.csv'
SCENARIO_DIR = Path(__file__).resolve().parents[1] / 'config' / 'scenarios'


def test_head_on_set_matches_the_reference_csv():
    ref = np.loadtxt(REFERENCE_CSV, delimiter=',', skiprows=1)[:, 1:]
    assert len(ref) == HEAD_ON_RUNS
    for i, scenario in enumerate(head_on(k) for k in range(HEAD_ON_RUNS)):
        start, goal = np.array(scenario.robot.start), np.array(scenario.robot.goal)
        assert np.allclose(start, ref[i, :4], atol=1e-12)
        assert np.allclose(goal[:2], ref[i, 4:6], atol=1e-12)
        assert goal[2] == pytest.approx(ref[i, 6])       # goal heading = start heading
        human = scenario.humans[0]
        assert human.start == (10.0, 0.0, math.pi, 0.0)
        assert human.goal[:2] == (0.0, 0.0)


def test_head_on_index_out_of_range_is_refused():
    with pytest.raises(ValueError, match='0, 198'):
        head_on(199)
    with pytest.raises(ValueError, match='head-on:K'):
        parse_scenario('head-on:x')


def test_scenario_file_round_trip(tmp_path):
    text = """
duration: 4.0
robot: {start: [0, 0, 0, 0], goal: [8, 0]}
humans:
  - {start: [8, 0.2, 3.14159, 0.5], goal: [0, 0]}
  - {start: [4, -4, 1.5708, 0.0], goal: [4, 4, 1.5708]}
walls:
  - {p1: [-1, 2], p2: [9, 2], free_side: [0, 0]}
peripheral:
  - {start: [6, -3, 1.0, 0.4]}
"""
    path = tmp_path / 'two.yaml'
    path.write_text(text)
    scenario = load_scenario_file(path)
    assert scenario.name == 'two' and scenario.duration == 4.0
    assert len(scenario.humans) == 2 and len(scenario.walls) == 1
    assert scenario.humans[0].goal == (0.0, 0.0, 3.14159)
    assert scenario.humans[1].goal == (4.0, 4.0, 1.5708)
    again = scenario_from_dict(scenario.to_dict())
    assert again.robot == scenario.robot and again.humans == scenario.humans
    assert parse_scenario(str(path)).walls == scenario.walls


@pytest.mark.parametrize('data,message', [
    ({'robot': {'start': [0, 0, 0, 0], 'goal': [1, 0]}}, 'at least one human'),
    ({'robot': {'start': [0, 0, 0], 'goal': [1, 0]}, 'humans': [{'start': [1, 1, 0, 0],
                                                                 'goal': [0, 0]}]}, 'start'),
    ({'robot': {'start': [0, 0, 0, 0], 'goal': [1, 0]}, 'humans': [{'start': [1, 1, 0, 0]}]},
     'humans\\[0\\]'),
    ({'robot': {'start': [0, 0, 0, 0], 'goal': [1, 0]},
      'humans': [{'start': [1, 1, 0, 0], 'goal': [0, 0]}],
      'walls': [{'p1': [0, 1], 'p2': [5, 1], 'free_side': [2, 1]}]}, 'free_side'),
    ({'robot': {'start': [0, 0, 0, 0], 'goal': [1, 0]},
      'humans': [{'start': [1, 1, 0, 0], 'goal': [0, 0]}], 'speed': 3}, 'unknown'),
    ({'robot': {'start': [0, 0, 0, 'nan'], 'goal': [1, 0]},
      'humans': [{'start': [1, 1, 0, 0], 'goal': [0, 0]}]}, 'finite'),
])
def test_bad_scenarios_are_refused_with_the_reason(data, message):
    with pytest.raises(ValueError, match=message):
        scenario_from_dict(data)


def test_obstacles_route_and_goal_tolerance_round_trip(tmp_path):
    text = """
duration: 9.0
goal_tolerance: 0.3
robot: {start: [0, 0, 0, 0], goal: [8, 2]}
humans:
  - {start: [8, 0, 3.14159, 0], goal: [0, 0]}
obstacles:
  - {polygon: [[3, -1], [5, -1], [5, 1], [3, 1]]}
  - {circle: {center: [6, 3], radius: 0.4}}
  - {polygon: [[1, 2], [1, 5]]}
route: [[0, 0], [2, -2], [6, -2], [8, 2]]
"""
    path = tmp_path / 'block.yaml'
    path.write_text(text)
    scenario = load_scenario_file(path)
    assert scenario.goal_tolerance == 0.3
    assert scenario.polygons == (((3.0, -1.0), (5.0, -1.0), (5.0, 1.0), (3.0, 1.0)),
                                 ((1.0, 2.0), (1.0, 5.0)))
    assert scenario.circles == ((6.0, 3.0, 0.4),)
    assert scenario.route == ((0.0, 0.0), (2.0, -2.0), (6.0, -2.0), (8.0, 2.0))
    assert np.array_equal(scenario.obstacle_points(), [[6.0, 3.0, 0.4]])
    assert [p.shape for p in scenario.obstacle_polygons()] == [(4, 2), (2, 2)]
    again = scenario_from_dict(scenario.to_dict())
    assert (again.polygons, again.circles, again.route, again.goal_tolerance) == \
        (scenario.polygons, scenario.circles, scenario.route, scenario.goal_tolerance)


def test_shipped_scenario_files_load():
    for path in sorted(SCENARIO_DIR.glob('*.yaml')):
        scenario = load_scenario_file(path)
        assert scenario.name == path.stem


@pytest.mark.parametrize('n', [6, 12, 20])
def test_circle_crossing_files_put_the_people_on_the_5m_circle_facing_its_far_side(n):
    scenario = load_scenario_file(SCENARIO_DIR / f'circle_crossing_{n}.yaml')
    starts = np.array([h.start for h in scenario.humans])
    goals = np.array([h.goal for h in scenario.humans])
    assert len(starts) == n
    assert np.allclose(np.hypot(*starts[:, :2].T), 5.0, atol=1e-3)
    assert np.allclose(goals[:, :2], -starts[:, :2], atol=1e-3)
    angles = np.sort(np.arctan2(starts[:, 1], starts[:, 0]) % (2 * math.pi))
    assert np.allclose(np.diff(angles), 2 * math.pi / n, atol=1e-3)       # evenly spaced
    assert scenario.robot.start[:2] == (-6.0, 0.0) and scenario.robot.goal[:2] == (6.0, 0.0)


def test_humans_take_their_own_model_and_group_from_the_file(tmp_path):
    data = {'robot': {'start': [0, 0, 0, 0], 'goal': [4, 0]},
            'humans': [{'start': [4, 1, 0, 0], 'goal': [0, 1], 'model': 'orca'},
                       {'start': [4, 2, 0, 0], 'goal': [0, 2], 'group': 'g'},
                       {'start': [4, 3, 0, 0], 'goal': [0, 3], 'model': 'sfm', 'group': 'g'}]}
    scenario = scenario_from_dict(data)
    assert scenario.human_models('ibr') == ['orca', 'ibr', 'sfm']
    assert scenario.group_mates() == [(), (2,), (1,)]
    again = scenario_from_dict(scenario.to_dict())
    assert again.humans == scenario.humans
    groups = load_scenario_file(SCENARIO_DIR / 'group_of_three.yaml').group_mates()
    assert groups == [(1, 2), (0, 2), (0, 1)]
    mixed = load_scenario_file(SCENARIO_DIR / 'crossing_streams.yaml').human_models('ibr')
    assert {'ibr', 'sfm', 'orca'} <= set(mixed)
    for bad, message in (({'model': 'robot'}, 'humans\\[0\\]: model must be one of'),
                         ({'speed': 2}, 'humans\\[0\\]: unknown keys')):
        with pytest.raises(ValueError, match=message):
            scenario_from_dict({**data, 'humans': [{**data['humans'][0], **bad}]})


BASE = {'robot': {'start': [0, 0, 0, 0], 'goal': [4, 0]},
        'humans': [{'start': [4, 1, 0, 0], 'goal': [0, 1]}]}


@pytest.mark.parametrize('extra,message', [
    ({'obstacles': {'polygon': [[0, 0], [1, 0]]}}, 'obstacles must be a list'),
    ({'obstacles': [{'box': [[0, 0], [1, 0]]}]}, 'obstacles\\[0\\] must be'),
    ({'obstacles': [{'polygon': [[0, 0]]}]}, 'obstacles\\[0\\].polygon needs at least two'),
    ({'obstacles': [{'polygon': [[0, 0], [1, 0]]}, {'polygon': [[0, 0], [1, 'x']]}]},
     'obstacles\\[1\\].polygon\\[1\\] must be \\[x, y\\]'),
    ({'obstacles': [{'polygon': [[0, 0], 5]}]}, 'obstacles\\[0\\].polygon\\[1\\] must be'),
    ({'obstacles': [{'circle': {'center': [1, 1], 'radius': 'big'}}]},
     'obstacles\\[0\\].circle: could not convert'),
    ({'obstacles': [{'polygon': [[0, 0], [1, 0, 2]]}]},
     'obstacles\\[0\\].polygon\\[1\\] must be \\[x, y\\]'),
    ({'obstacles': [{'circle': {'center': [1, 1]}}]},
     'obstacles\\[0\\].circle needs center and radius'),
    ({'obstacles': [{'circle': {'center': [1, 1], 'radius': 0}}]},
     'obstacles\\[0\\].circle.radius must be > 0'),
    ({'obstacles': [{'circle': {'center': [1, 'nan'], 'radius': 1}}]},
     'obstacles\\[0\\].circle.center'),
    ({'route': [[0, 0], [2, 1, 5], [4, 0]]}, 'route\\[1\\] must be \\[x, y\\]'),
    ({'route': [[0, 0], [2, 1]]}, 'last point of route'),
    ({'route': 5}, 'route must be a list'),
    ({'route': [1, 2]}, 'route\\[0\\] must be \\[x, y\\]'),
    ({'goal_tolerance': -0.1}, 'goal_tolerance must be >= 0'),
])
def test_bad_obstacles_and_routes_are_refused_naming_the_key(extra, message):
    with pytest.raises(ValueError, match=message):
        scenario_from_dict({**BASE, **extra})


def test_missing_or_invalid_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match='not found'):
        load_scenario_file(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('robot: [unclosed')
    with pytest.raises(ValueError, match='not valid YAML'):
        load_scenario_file(bad)
