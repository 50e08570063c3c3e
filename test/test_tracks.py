"""The planner node's latest inputs, track ageing and Observation (nodes/tracks.py), no ROS."""

import dataclasses
import functools
import math
from pathlib import Path
import subprocess
import sys

from legible_nav.core import dynamics
from legible_nav.core.datatypes import Wall
from legible_nav.core.params import method_preset, robot_facing
from legible_nav.core.planner import Planner
from legible_nav.core.prediction import INFERRED_GOAL_DISTANCE
from legible_nav.core.selection import PeopleSelection
from legible_nav.nodes.tracks import (DiscoverySettling, GraphPeople, LatestInputs, overlaps,
                                      people_in_graph, PERSON_TOPICS, PlanarVelocity, Scene,
                                      SETTLE_CHECKS_MAX, TrackAgeing)
import numpy as np
import pytest


S = 1_000_000_000            # ns per s
AGEING = TrackAgeing(human_timeout=1.0, human_drop_timeout=3.0, hold_time=10.0,
                     hold_growth=0.2, person_radius=0.5)
ROBOT = np.array([0.0, 0.0, 0.0, 0.5])
GOAL = np.array([10.0, 0.0, 0.0])


def inputs_with(human_ids=('human',), peripheral_ids=(), odom_s=0.0) -> LatestInputs:
    """Make inputs with odometry (received at odom_s) and a goal; no track heard from yet."""
    inputs = LatestInputs(human_ids, peripheral_ids)
    inputs.set_odometry(ROBOT.copy(), 0, int(odom_s * S))
    inputs.goal = GOAL.copy()
    return inputs


def hear(inputs, name, xy_yaw, received_s, speed=None, world_frame=False, stamp=0):
    """One pose (and twist, when speed is given) of an agent, received at received_s."""
    inputs.set_pose(name, xy_yaw, stamp, int(received_s * S))
    if speed is not None:
        yaw = xy_yaw[2]
        velocity = PlanarVelocity(speed * math.cos(yaw), speed * math.sin(yaw), True) \
            if world_frame else PlanarVelocity(speed, 0.0, False)
        inputs.set_velocity(name, velocity, stamp)


# The ROS-free parts of the nodes, tested without ROS here and in test_simulator_setup.py and
# test_viewer_settings.py (viewer_session: test_hitl_trials.py).
@pytest.mark.parametrize('module', ['tracks', 'commands', 'simulator_setup',
                                    'viewer_settings', 'viewer_session'])
def test_the_ros_free_node_modules_load_neither_rclpy_nor_messages_nor_matplotlib(module):
    code = (f'import sys, legible_nav.nodes.{module}; '
            'print([m for m in sys.modules if m.startswith(("rclpy", "matplotlib")) or '
            '"_msgs" in m or "_interfaces" in m])')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == '[]', out.stdout


def test_a_fresh_human_is_modelled_with_its_goal_or_one_straight_ahead():
    inputs = inputs_with(('human', 'other'), odom_s=10.0)
    hear(inputs, 'human', (5.0, 0.5, math.pi), 10.0, speed=0.8)
    hear(inputs, 'other', (3.0, -2.0, math.pi / 2), 10.0)
    inputs.tracks['human'].goal = np.array([-5.0, 0.0, math.pi])
    scene = inputs.observation(10 * S, AGEING)
    obs = scene.observation
    assert scene.modelled == ['human', 'other'] and scene.peripheral == {}
    assert obs.human_states.tolist() == [[5.0, 0.5, math.pi, 0.8], [3.0, -2.0, math.pi / 2, 0.0]]
    assert obs.human_goals[0].tolist() == [-5.0, 0.0, math.pi]
    assert obs.human_goals[1] == pytest.approx([3.0, -2.0 + INFERRED_GOAL_DISTANCE,
                                                math.pi / 2])
    assert obs.robot_state.tolist() == ROBOT.tolist() and obs.robot_goal.tolist() == GOAL.tolist()
    assert obs.peripheral_states.shape == (0, 4)


def test_in_real_time_every_state_is_carried_to_when_the_command_takes_effect():
    inputs = inputs_with(('human',), ('cart',), odom_s=9.9)
    hear(inputs, 'human', (5.0, 0.5, math.pi), 9.95, speed=0.8)
    hear(inputs, 'cart', (2.0, 2.0, 0.0), 8.0, speed=0.5)      # stale: constant velocity
    scene = inputs.observation(10 * S, AGEING, ahead_s=0.05, yaw_rate=0.4)
    obs = scene.observation
    # the robot 0.1 s since its odometry and 0.05 s of planning on, at 0.5 m/s turning 0.4
    assert obs.robot_state == pytest.approx(dynamics.step_scalar(ROBOT, (0.4, 0.0), 0.15))
    assert obs.robot_state[2] == pytest.approx(0.06) and obs.robot_state[0] > 0.07
    # people at constant velocity for their age and the same 0.05 s
    assert obs.human_states[0] == pytest.approx([5.0 - 0.8 * 0.1, 0.5, math.pi, 0.8])
    assert scene.peripheral['cart'] == pytest.approx([2.0 + 0.5 * 2.05, 2.0, 0.0, 0.5])
    # in lockstep the states are the stamp's own
    lockstep = dataclasses.replace(AGEING, lockstep=True)
    still = inputs.observation(10 * S, lockstep, ahead_s=0.05, yaw_rate=0.4).observation
    assert still.robot_state.tolist() == ROBOT.tolist()
    assert still.human_states[0].tolist() == [5.0, 0.5, math.pi, 0.8]


def test_a_stale_human_moves_on_at_constant_velocity_until_the_drop_timeout():
    inputs = inputs_with()
    x, y, yaw, v = 6.0, 0.2, 2.5, 0.8
    hear(inputs, 'human', (x, y, yaw), 10.0, speed=v)
    at_timeout = inputs.observation(11 * S, AGEING)
    assert at_timeout.modelled == ['human']                   # exactly human_timeout: fresh
    stale = inputs.observation(int(12.5 * S), AGEING)
    assert stale.modelled == [] and list(stale.peripheral) == ['human']
    # Bit for bit the node's arithmetic: x + v cos(yaw) age, age in s from the clock in ns.
    age = (int(12.5 * S) - 10 * S) / 1e9
    assert stale.peripheral['human'].tolist() == [x + v * math.cos(yaw) * age,
                                                  y + v * math.sin(yaw) * age, yaw, v]
    assert stale.observation.peripheral_states.tolist() == [stale.peripheral['human'].tolist()]
    assert stale.observation.human_goals is None
    at_drop = inputs.observation(13 * S, AGEING)
    assert list(at_drop.peripheral) == ['human'] and at_drop.held == {}


def test_past_the_drop_timeout_a_track_is_held_where_last_seen_with_a_growing_radius():
    inputs = inputs_with()
    hear(inputs, 'human', (6.0, 0.2, 2.5), 10.0, speed=0.8)
    for now_ns in (13 * S + 1, int(17.5 * S), 23 * S):       # up to drop + hold_time
        scene = inputs.observation(now_ns, AGEING)
        age = (now_ns - 10 * S) / 1e9
        radius = 0.5 + 0.2 * (age - 1.0)                      # grown since human_timeout
        assert scene.modelled == [] and scene.peripheral == {} and scene.careful == []
        assert list(scene.held) == ['human']
        assert scene.held['human'].tolist() == [6.0, 0.2, radius]
        assert scene.observation.obstacles.tolist() == [[6.0, 0.2, radius]]
        assert scene.observation.peripheral_states.shape == (0, 4)
    assert inputs.observation(23 * S, AGEING).held['human'][2] == pytest.approx(2.9)


def test_a_held_track_is_forgotten_then_the_robot_is_careful_for_hold_time_more():
    inputs = inputs_with()
    hear(inputs, 'human', (6.0, 0.2, 2.5), 10.0, speed=0.8)
    for now_ns in (23 * S + 1, 28 * S, 33 * S):                # drop + hold .. drop + 2 hold
        scene = inputs.observation(now_ns, AGEING)
        assert scene.careful == ['human'] and scene.held == {} and scene.peripheral == {}
        assert scene.observation.obstacles.shape == (0, 3) and scene.modelled == []
    over = inputs.observation(33 * S + 1, AGEING)
    assert over.careful == [] and over.held == {} and over.peripheral == {}
    assert over.observation.obstacles.shape == (0, 3)


@pytest.mark.parametrize('quiet_s', [0.5, 2.0, 5.0, 15.0, 100.0])
def test_a_fresh_pose_makes_a_track_live_again_at_once_whatever_its_age(quiet_s):
    inputs = inputs_with()
    hear(inputs, 'human', (6.0, 0.2, 2.5), 0.0, speed=0.8)
    inputs.observation(int(quiet_s * S), AGEING)
    hear(inputs, 'human', (4.0, -0.3, 2.0), quiet_s, speed=0.6)
    scene = inputs.observation(int(quiet_s * S), AGEING)
    assert scene.modelled == ['human'] and scene.held == {} and scene.careful == []
    assert scene.observation.human_states.tolist() == [[4.0, -0.3, 2.0, 0.6]]


def test_without_hold_time_a_track_is_forgotten_at_the_drop_timeout_and_nobody_is_careful():
    ageing = TrackAgeing(1.0, 3.0, hold_time=0.0, hold_growth=0.2, person_radius=0.5)
    inputs = inputs_with()
    hear(inputs, 'human', (6.0, 0.2, 2.5), 0.0, speed=0.8)
    assert list(inputs.observation(3 * S, ageing).peripheral) == ['human']
    gone = inputs.observation(3 * S + 1, ageing)
    assert gone.peripheral == {} and gone.held == {} and gone.careful == []


@pytest.mark.parametrize('age, stage', [
    (0.0, 'modelled'), (1.0, 'modelled'), (1.5, 'constant_velocity'),
    (3.0, 'constant_velocity'), (3.5, 'held'), (13.0, 'held'), (13.5, 'careful'),
    (23.0, 'careful'), (23.5, 'forgotten')])
def test_a_track_s_stage_follows_its_age_and_a_peripheral_agent_is_never_modelled(age, stage):
    assert AGEING.stage(age) == stage
    assert AGEING.stage(age, peripheral=True) == \
        ('constant_velocity' if stage == 'modelled' else stage)


def test_a_held_radius_is_a_person_s_at_the_human_timeout_growing_at_hold_growth():
    ageing = TrackAgeing(1.0, 3.0, hold_time=10.0, hold_growth=0.3, person_radius=0.7)
    assert [ageing.held_radius(age) for age in (0.5, 1.0, 3.0, 11.0)] == \
        pytest.approx([0.7, 0.7, 1.3, 3.7])


def test_peripheral_agents_are_at_constant_velocity_then_held_and_forgotten_as_humans():
    inputs = inputs_with(('human',), ('cart',))
    hear(inputs, 'cart', (1.0, 1.0, 0.0), 0.0, speed=0.5)
    for now_s in (0.0, 2.0, 3.0):
        scene = inputs.observation(int(now_s * S), AGEING)
        assert scene.modelled == [] and scene.peripheral['cart'][0] == 1.0 + 0.5 * now_s
    held = inputs.observation(5 * S, AGEING)
    assert held.peripheral == {} and held.held['cart'].tolist() == [1.0, 1.0, 0.5 + 0.2 * 4]
    assert inputs.observation(20 * S, AGEING).careful == ['cart']
    forgotten = inputs.observation(100 * S, AGEING)
    assert forgotten.peripheral == {} and forgotten.held == {} and forgotten.careful == []


def test_in_lockstep_nothing_ages():
    inputs = inputs_with(('human',), ('cart',))
    hear(inputs, 'human', (6.0, 0.2, math.pi), 0.0, speed=0.8)
    hear(inputs, 'cart', (1.0, 1.0, 0.0), 0.0, speed=0.5)
    lockstep = TrackAgeing(1.0, 3.0, hold_time=10.0, hold_growth=0.2, person_radius=0.5,
                           lockstep=True)
    scene = inputs.observation(3600 * S, lockstep)
    assert scene.modelled == ['human'] and list(scene.peripheral) == ['cart']
    assert scene.held == {} and scene.careful == []
    assert scene.observation.human_states[0].tolist() == [6.0, 0.2, math.pi, 0.8]
    assert scene.peripheral['cart'].tolist() == [1.0, 1.0, 0.0, 0.5]


def test_the_planner_s_labels_of_left_out_agents_map_to_track_ids():
    inputs = inputs_with(('a', 'b', 'c'), ('cart', 'dog'))
    hear(inputs, 'a', (1.0, 0.0, 0.0), 10.0)
    hear(inputs, 'b', (2.0, 0.0, 0.0), 8.0)              # constant velocity
    hear(inputs, 'c', (3.0, 0.0, 0.0), 10.0)
    hear(inputs, 'cart', (4.0, 0.0, 0.0), 5.0)           # held
    hear(inputs, 'dog', (5.0, 0.0, 0.0), 10.0)
    scene = inputs.observation(10 * S, AGEING)
    assert scene.modelled == ['a', 'c'] and list(scene.peripheral) == ['b', 'dog']
    assert list(scene.held) == ['cart']
    assert scene.track_ids(['human_1', 'peripheral_0', 'peripheral_1', 'obstacle_0']) == \
        ['c', 'b', 'dog', 'cart']
    # labels that name no track of the scene stay as they are
    assert scene.track_ids(['human_2', 'obstacle_1', 'wall_0', 'odd']) == \
        ['human_2', 'obstacle_1', 'wall_0', 'odd']
    assert Scene(scene.observation, []).track_ids(['human_0']) == ['human_0']


def test_an_agent_without_a_pose_yet_is_left_out_and_one_without_twist_stands_still():
    inputs = inputs_with(('human', 'silent'))
    hear(inputs, 'human', (6.0, 0.2, math.pi), 0.0)
    scene = inputs.observation(0, AGEING)
    assert scene.modelled == ['human'] and scene.observation.human_states[0, 3] == 0.0


def test_headings_are_unwrapped_against_the_last_one_handed_to_the_planner():
    inputs = inputs_with()
    headings = [math.pi - 0.1, -math.pi + 0.1, -math.pi + 0.3, math.pi - 0.2]
    used = []
    for k, yaw in enumerate(headings):
        hear(inputs, 'human', (0.0, 0.0, yaw), k)
        inputs.set_odometry(np.array([0.0, 0.0, yaw, 0.0]), 0, 0)
        obs = inputs.observation(k * S, AGEING).observation
        assert obs.robot_state[2] == obs.human_states[0, 2]
        used.append(obs.human_states[0, 2])
    # Continuous across +-pi, and the raw heading plus a whole number of turns.
    assert used == pytest.approx([math.pi - 0.1, math.pi + 0.1, math.pi + 0.3, math.pi - 0.2])
    assert all(math.remainder(u - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
               for u, yaw in zip(used, headings))


def test_a_world_frame_twist_is_projected_on_the_unwrapped_heading():
    body = PlanarVelocity(0.7, 0.3, False)
    assert body.forward_speed(1.0) == 0.7
    world = PlanarVelocity(0.6 * math.cos(2.0), 0.6 * math.sin(2.0), True)
    assert world.forward_speed(2.0) == pytest.approx(0.6, abs=1e-15)
    inputs = inputs_with()
    inputs.tracks['human'].yaw_used = 3.0
    hear(inputs, 'human', (0.0, 0.0, -3.0), 0.0)     # -3 unwraps to 2 pi - 3 near 3
    inputs.set_velocity('human', world, 0)
    state = inputs.observation(0, AGEING).observation.human_states[0]
    assert state[2] == 2 * math.pi - 3.0
    assert state[3] == world.vx * math.cos(state[2]) + world.vy * math.sin(state[2])


def test_a_state_set_is_complete_when_odometry_and_every_track_share_its_stamp():
    inputs = LatestInputs(['a'], ['b'])
    assert inputs.complete_state_stamp() is None
    inputs.set_odometry(ROBOT.copy(), 0, 5)
    assert inputs.complete_state_stamp() is None
    hear(inputs, 'a', (1.0, 0.0, 0.0), 0, speed=0.1, stamp=0)
    assert inputs.complete_state_stamp() is None
    hear(inputs, 'b', (2.0, 0.0, 0.0), 0, speed=0.1, stamp=0)
    assert inputs.complete_state_stamp() == 0                # stamp 0: the first state
    inputs.set_odometry(ROBOT.copy(), 100, 6)
    assert inputs.complete_state_stamp() is None
    hear(inputs, 'a', (1.0, 0.0, 0.0), 0, speed=0.1, stamp=100)
    hear(inputs, 'b', (2.0, 0.0, 0.0), 0, speed=0.1, stamp=100)
    assert inputs.complete_state_stamp() == 100


def test_peripheral_predictions_are_the_constant_velocity_paths_bit_for_bit():
    inputs = inputs_with(('human',), ('cart',))
    hear(inputs, 'human', (6.0, 0.2, 2.9), 0.0, speed=0.8)
    hear(inputs, 'cart', (1.0, -1.0, -0.7), 0.5, speed=1.1)
    scene = inputs.observation(int(2.0 * S), AGEING)
    horizon, dt = 25, 0.1
    paths = scene.peripheral_predictions(horizon, dt)
    assert list(paths) == ['human', 'cart']
    for name, state in scene.peripheral.items():
        # The arithmetic the node had before it used core.prediction.
        t = np.arange(horizon + 1) * dt
        expected = np.tile(state, (horizon + 1, 1))
        expected[:, 0] += state[3] * math.cos(state[2]) * t
        expected[:, 1] += state[3] * math.sin(state[2]) * t
        assert np.array_equal(paths[name], expected), name
    assert inputs_with().observation(0, AGEING).peripheral_predictions(horizon, dt) == {}


def test_walls_distance_and_goals_of_the_named_agents():
    inputs = inputs_with(('a', 'b'))
    hear(inputs, 'a', (1.0, 0.0, 0.0), 0.0)
    inputs.tracks['a'].goal = np.array([9.0, 9.0, 0.0])
    wall = Wall((0.0, -2.0), (10.0, -2.0), (0.0, 0.0))
    assert inputs.observation(0, AGEING, (wall,)).observation.walls == (wall,)
    assert inputs.goal_distance() == 10.0
    assert list(inputs.human_goals(['a', 'b'])) == ['a']
    assert inputs.odometry_age(int(1.5 * S)) == 1.5


def crowd_inputs(people) -> LatestInputs:
    """Return inputs with odometry, a goal and people added at run time, heard at 10 s."""
    inputs = inputs_with((), odom_s=10.0)
    for name, (x, y, yaw, speed) in people.items():
        inputs.add_track(name)
        hear(inputs, name, (x, y, yaw), 10.0, speed=speed)
    return inputs


@functools.lru_cache(maxsize=1)
def robot_planner() -> Planner:
    """Return the planner as the node runs it: safety on, an 80 ms deadline."""
    return Planner(dataclasses.replace(robot_facing(method_preset('ours')),
                                       max_planning_ms=80.0))


def test_with_eight_people_and_a_cap_of_three_the_planner_models_the_three_nearest():
    people = {f'people/p{i}': (2.0 + i, 0.6 * (-1) ** i, math.pi, 0.8) for i in range(8)}
    inputs = crowd_inputs(people)
    scene = inputs.observation(10 * S, AGEING, selection=PeopleSelection(3, 20, 25, 0.1))
    assert scene.modelled == ['people/p0', 'people/p1', 'people/p2']
    assert list(scene.peripheral) == [f'people/p{i}' for i in range(3, 8)]
    assert scene.over_cap == list(scene.peripheral) and scene.beyond_caps == []
    planner = robot_planner()
    planner.reset()
    result = planner.plan(scene.observation)
    humans = [agent for agent in result.diagnostics.inconvenience if agent != 'robot']
    assert humans == ['human_0', 'human_1', 'human_2'] and len(result.human_states) == 3
    # without a selection every fresh person is modelled
    assert len(crowd_inputs(people).observation(10 * S, AGEING).modelled) == 8


def _bad_crowds():
    rng = np.random.default_rng(7)
    crowd = {f'people/p{i}': (*rng.uniform(-8.0, 8.0, 2), rng.uniform(-3.0, 3.0),
                              rng.uniform(0.0, 1.5)) for i in range(200)}
    # each crowd and what the node says of it (besides the planner's own diagnostics)
    return {'200 people at once': (crowd, None),
            'two people at the same point': (
                {'people/a': (2.0, 0.0, math.pi, 0.8), 'people/b': (2.0, 0.0, math.pi, 0.8)},
                ['people/a and people/b are at one point (0.00 m apart)']),
            'a person standing on the robot': (
                {'people/a': (0.0, 0.0, math.pi, 0.0)},
                ['people/a is 0.00 m from the robot, within the collision radius 1 m'])}


@pytest.mark.parametrize('case', list(_bad_crowds()))
def test_bad_crowds_give_commands_within_the_limits_and_say_who_takes_part(case):
    people, said = _bad_crowds()[case]
    scene = crowd_inputs(people).observation(10 * S, AGEING,
                                             selection=PeopleSelection(4, 20, 25, 0.1))
    if said is not None:
        assert overlaps(scene, 1.0) == said
    assert len(scene.modelled) == min(4, len(people))
    assert len(scene.peripheral) == min(20, len(people) - len(scene.modelled))
    assert sorted(scene.modelled + list(scene.peripheral) + scene.beyond_caps) == sorted(people)
    planner = robot_planner()
    planner.reset()
    result = planner.plan(scene.observation)
    v, omega = result.unicycle_command()
    limits = planner.params.limits
    assert limits.v_min <= v <= limits.v_max and abs(omega) <= limits.omega_max
    assert np.all(np.isfinite(result.robot_states))


def test_an_id_that_reappears_far_away_is_where_it_is_now_and_its_jump_is_told():
    inputs = crowd_inputs({'people/a': (2.0, 0.0, math.pi, 0.8)})
    assert inputs.set_pose('people/a', (52.0, 0.0, math.pi), 0, 10 * S) == pytest.approx(50.0)
    scene = inputs.observation(10 * S, AGEING, selection=PeopleSelection(4, 20, 25, 0.1))
    assert scene.observation.human_states[0, 0] == 52.0


def test_people_added_at_run_time_are_tracked_and_forgotten_and_not_waited_for_in_lockstep():
    inputs = inputs_with(('human',))
    inputs.add_track('people/a')
    assert inputs.agent_ids == ['human', 'people/a']
    hear(inputs, 'human', (5.0, 0.0, math.pi), 0.0, speed=0.5, stamp=0)
    # lockstep waits for the fixed ids only: nobody says when a found person is complete
    assert inputs.complete_state_stamp() == 0
    inputs.remove_track('people/a')
    inputs.remove_track('human')              # a fixed id is never removed
    assert inputs.agent_ids == ['human'] and list(inputs.tracks) == ['human']


def test_people_in_the_graph_are_pose_topics_of_their_type_and_the_rest_is_said():
    graph = people_in_graph('/people/', {
        '/people/a/pose': [PERSON_TOPICS['pose']], '/people/a/twist': [PERSON_TOPICS['twist']],
        '/people/b/pose': ['std_msgs/msg/String'],
        '/people/c/twist': ['geometry_msgs/msg/Twist'],
        '/people/a/predicted_path': ['nav_msgs/msg/Path'],       # ours: not a person topic
        '/people/gone/pose': [],                                  # only our subscription
        '/people/g/x/pose': [PERSON_TOPICS['pose']],              # not one name token
        '/peoplex/d/pose': [PERSON_TOPICS['pose']], '/odom': ['nav_msgs/msg/Odometry']})
    assert graph.alive == ['a']
    assert graph.problems == [
        '/people/b/pose has a publisher of std_msgs/msg/String, not '
        'geometry_msgs/msg/PoseStamped',
        '/people/c/twist has a publisher of geometry_msgs/msg/Twist, not '
        'geometry_msgs/msg/TwistStamped']
    assert people_in_graph('/people/', {}) == GraphPeople([], [])


def test_people_discovery_settles_at_a_check_finding_no_one_new_after_another_or_at_the_cap():
    # people found over two checks (DDS still discovering), then a quiet one: settled there
    found = DiscoverySettling()
    assert [found.update(n) for n in (12, 8, 0)] == [False, False, True] and found.settled
    assert found.checks == 3 and not found.update(0) and found.checks == 3   # for good
    # no one at all: the second check
    empty = DiscoverySettling()
    assert [empty.update(0), empty.update(0)] == [False, True]
    # a tracker making ids all the time: held for at most SETTLE_CHECKS_MAX checks
    churn = DiscoverySettling()
    assert [churn.update(1) for _ in range(SETTLE_CHECKS_MAX)] == \
        [False] * (SETTLE_CHECKS_MAX - 1) + [True]
