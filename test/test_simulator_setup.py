"""The simulator node's settings and their checks (nodes/simulator_setup.py), without ROS."""

from legible_nav.nodes.simulator_setup import (episode_scenario, human_models, human_topic_ids,
                                               overridden_agents)
from legible_nav.sim.scenarios import AgentSpec, parse_scenario
import pytest


HEAD_ON = parse_scenario('head-on:0')


def test_without_overrides_the_agents_are_the_scenarios():
    robot, humans = overridden_agents(HEAD_ON, None, None, None, None)
    assert robot == HEAD_ON.robot and humans == HEAD_ON.humans


def test_an_empty_override_the_parameters_default_is_no_override():
    robot, humans = overridden_agents(HEAD_ON, [], [], [], [])
    assert robot == HEAD_ON.robot and humans == HEAD_ON.humans


def test_a_robot_start_alone_keeps_the_scenarios_goal():
    robot, humans = overridden_agents(HEAD_ON, [1.0, 2.0, 0.5, 0.3], None, None, None)
    assert robot.start == (1.0, 2.0, 0.5, 0.3) and robot.goal == HEAD_ON.robot.goal
    assert humans == HEAD_ON.humans


def test_human_starts_and_goals_make_one_human_per_four_numbers():
    robot, humans = overridden_agents(HEAD_ON, None, [9.0, 1.0],
                                      [10.0, 0.0, 3.0, 1.0, 5.0, 2.0, 3.0, 0.0],
                                      [0.0, 0.0, 1.0, 1.0])
    assert robot.goal == (9.0, 1.0, HEAD_ON.robot.start[2])     # heading from the start
    assert humans == (AgentSpec.make([10.0, 0.0, 3.0, 1.0], [0.0, 0.0]),
                      AgentSpec.make([5.0, 2.0, 3.0, 0.0], [1.0, 1.0]))


@pytest.mark.parametrize('overrides, message', [
    ((None, None, [1.0, 2.0], None), 'parameter human_starts takes 4 numbers per human, got 2'),
    ((None, None, [1.0, 2.0, 3.0, 4.0], [1.0]),
     'parameter human_goals takes 2 or 3 numbers for each of the 1 humans, got 1'),
    ((None, None, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], None),
     'parameter human_goals takes 2 or 3 numbers for each of the 2 humans, got 3'),
    (([1.0], None, None, None), 'parameters robot_start / robot_goal: start must be four'),
    ((None, None, [1.0, 2.0, 3.0, float('nan')], None),
     'parameters human_starts / human_goals: start must be four'),
])
def test_a_bad_override_is_refused_naming_the_parameter(overrides, message):
    with pytest.raises(ValueError) as err:
        overridden_agents(HEAD_ON, *overrides)
    assert str(err.value).startswith(message), err.value


def test_a_negative_duration_or_tolerance_keeps_the_scenarios_and_zero_never_ends():
    kept, never_end = episode_scenario(HEAD_ON, HEAD_ON.robot, HEAD_ON.humans, -1.0, -1.0)
    assert kept == HEAD_ON and not never_end
    endless, never_end = episode_scenario(HEAD_ON, HEAD_ON.robot, HEAD_ON.humans, 0.0, 0.0)
    assert never_end and endless.duration == HEAD_ON.duration and endless.goal_tolerance == 0.0
    robot = AgentSpec.make([1.0, 0.0, 0.0, 0.0], [2.0, 0.0])
    changed, never_end = episode_scenario(HEAD_ON, robot, (), 2.5, 0.3)
    assert (changed.robot, changed.humans, changed.duration, changed.goal_tolerance) == \
        (robot, (), 2.5, 0.3) and not never_end


def test_one_human_mode_serves_every_human_and_a_list_gives_one_each():
    assert human_models('ibr', 3) == ('ibr', 'ibr', 'ibr')
    assert human_models('ibr, teleop', 2) == ('ibr', 'teleop')
    assert human_models('teleop', 0) == ()


@pytest.mark.parametrize('mode, n_humans, message', [
    ('dancing', 1, "parameter human_mode = 'dancing': unknown mode 'dancing'; choose teleop or "
                   "one of ['ibr', 'oc', 'less_cooperative', 'unaware', 'constant_velocity']"),
    ('ibr,oc', 1, "parameter human_mode = 'ibr,oc' lists 2 modes for 1 humans"),
])
def test_an_unknown_mode_or_a_list_of_the_wrong_length_is_refused(mode, n_humans, message):
    with pytest.raises(ValueError) as err:
        human_models(mode, n_humans)
    assert str(err.value) == message


def test_human_topic_ids_default_to_human_for_one_and_numbered_for_more():
    assert human_topic_ids(None, 1) == ('human',)
    assert human_topic_ids([], 3) == ('human_0', 'human_1', 'human_2')
    assert human_topic_ids(['alice', 'bob'], 2) == ('alice', 'bob')
    with pytest.raises(ValueError, match=r'^parameter humans lists 2 ids for the 1 humans of '
                                         r'the scenario$'):
        human_topic_ids(['alice', 'bob'], 1)
