"""The planner node's parameter machinery (nodes/ros_params.py) without a node or DDS."""

import re

from legible_nav.core.deadline import ROBOT_MAX_PLANNING_MS
from legible_nav.core.params import method_preset
import pytest


ros_params = pytest.importorskip('legible_nav.nodes.ros_params', reason='rclpy needed')
Parameter = pytest.importorskip('rclpy.parameter').Parameter
OURS = method_preset('ours')


def test_a_change_applies_top_level_and_dotted_names_as_the_fields_want_them():
    new = ros_params.updated(OURS, {'horizon': 10, 'ego.markup': 1.1, 'ego.budget': -1.0,
                                    'other.control_weights': [2.0, 0.5],
                                    'limits.v_max': 1.2})
    assert (new.horizon, new.ego.markup, new.ego.budget, new.other.control_weights,
            new.limits.v_max) == (10, 1.1, None, (2.0, 0.5), 1.2)
    assert new.other.markup == OURS.other.markup and OURS.horizon == 25


@pytest.mark.parametrize('name', ['nope', 'ego', 'ego.typo', 'dt.x', 'ego.markup.x'])
def test_a_name_that_is_not_a_tunable_is_refused_by_name(name):
    with pytest.raises(ValueError, match=rf'^parameter {name} is not a planner tunable$'):
        ros_params.updated(OURS, {name: 1.0})


@pytest.mark.parametrize('changes, message', [
    ({'dt': 0.0}, 'parameter dt = 0.0 is outside the allowed range (0.0, 1.0]'),
    ({'limits.v_max': -1.0},
     'parameter limits.v_max = -1.0 is outside the allowed range (0.0, 10.0]'),
    ({'safety.stop_radius': 2.0},
     'parameter safety.stop_radius = 2.0 is outside the allowed range [0.0, 1.05]'),
    ({'ego.slack_discount': 0.0},
     'parameter ego.slack_discount = 0.0 is outside the allowed range (0.0, 1.0]'),
    # a cross-field check names the other field of the section, with its section
    ({'limits.v_min': 2.0},
     'parameter limits.v_max = 1.5 is outside the allowed range (2.0, 10.0]'),
    ({'safety.radius': 0.5},
     'parameter safety.stop_radius = 0.8 is outside the allowed range [0.0, 0.5]'),
    # an element of an array, by its index
    ({'ego.goal_weights': [1.0, -1.0]},
     'parameter ego.goal_weights[1] = -1.0 is outside the allowed range [0.0, 1000000.0]'),
])
def test_the_dataclasses_refuse_a_change_naming_the_ros_parameter(changes, message):
    with pytest.raises(ValueError) as err:
        ros_params.updated(OURS, changes)
    assert str(err.value) == message


def test_a_value_of_the_wrong_kind_is_refused_with_the_names():
    with pytest.raises(ValueError, match=r"^parameters \['ego.markup'\]: "):
        ros_params.updated(OURS, {'ego.markup': 'high'})


def test_node_parameters_split_from_core_tunables_and_restart_ones_are_refused():
    settings = ros_params.PlannerNodeParams()
    core, node = ros_params.split_changes(settings, [
        Parameter('use_sim_time', value=True), Parameter('horizon', value=10),
        Parameter('goal_tolerance', value=1.0)])
    assert core == {'horizon': 10} and node == {'goal_tolerance': 1.0}
    for name, value in (('rate_hz', 20.0), ('humans', ['a']), ('peripheral', ['b'])):
        with pytest.raises(ValueError, match=rf'parameter {name} cannot change while the '
                                             r'node runs; restart'):
            ros_params.split_changes(settings, [Parameter(name, value=value)])
    assert ros_params.updated(settings, node).goal_tolerance == 1.0
    # the hold may change while the node runs
    core, node = ros_params.split_changes(settings, [
        Parameter('hold_time', value=4.0), Parameter('hold_growth', value=0.5)])
    changed = ros_params.updated(settings, node)
    assert core == {} and (changed.hold_time, changed.hold_growth) == (4.0, 0.5)


def test_the_operators_limits_change_at_run_time_only_when_the_node_was_started_to_allow_it():
    locked = [Parameter('limits.v_max', value=3.0), Parameter('limits.omega_max', value=2.0),
              Parameter('limits.accel_max', value=3.0), Parameter('limits.v_min', value=-1.0),
              Parameter('safety.enabled', value=False),
              Parameter('safety.stop_radius', value=0.1),
              Parameter('careful_speed', value=0.3)]
    for param in locked:
        with pytest.raises(ValueError, match=rf'parameter {re.escape(param.name)} is one of '
                                             r"the robot's limits .*fixed at start-up: "
                                             r'restart .*allow_runtime_limit_changes: true'):
            ros_params.split_changes(ros_params.PlannerNodeParams(), [param])
    allowing = ros_params.PlannerNodeParams(allow_runtime_limit_changes=True)
    core, node = ros_params.split_changes(allowing, locked)
    assert node == {'careful_speed': 0.3} and core['limits.v_max'] == 3.0
    assert ros_params.updated(OURS, {'limits.v_max': 3.0}).limits.v_max == 3.0


@pytest.mark.parametrize('values, message', [
    ({'human_timeout': 2.0, 'human_drop_timeout': 1.0},
     'parameter human_drop_timeout = 1.0 must be >= human_timeout = 2.0'),
    ({'humans': ('/human',)}, "parameter humans / peripheral: bad id '/human'"),
    ({'humans': ('a', 'b'), 'peripheral': ('a',)},
     'parameters humans and peripheral: ids must be unique'),
    ({'lockstep': True, 'cmd_vel_stamped': False},
     'parameter lockstep = true needs cmd_vel_stamped = true'),
    ({'rate_hz': 0.0}, r'parameter rate_hz = 0.0 is outside the allowed range [0.1, 100.0]'),
    ({'careful_speed': -0.1},
     'parameter careful_speed = -0.1 is outside the allowed range [0.0, 10.0]'),
])
def test_node_parameters_are_checked_together(values, message):
    with pytest.raises(ValueError) as err:
        ros_params.PlannerNodeParams(**values)
    assert str(err.value).startswith(message)


def test_a_section_built_at_start_up_names_its_cross_field_errors_with_the_section():
    from legible_nav.core.params import Limits
    with pytest.raises(ValueError, match=r'^parameter limits\.v_max = 1\.5 is outside'):
        ros_params.build(Limits, {'v_min': 2.0, 'v_max': 1.5}, 'limits.')


def test_the_node_defaults_are_a_robot_s_the_presets_stay_the_paper_s():
    for method in ('ours', 'oc', 'vibr', 'sfm', 'hj'):
        defaults = ros_params.node_core_defaults(method)
        assert defaults.max_planning_ms == ROBOT_MAX_PLANNING_MS == 80.0
        assert defaults.safety.enabled
    assert ros_params.node_core_defaults('oc').ego == method_preset('oc').ego
    assert OURS.max_planning_ms == 0.0 and not OURS.safety.enabled
    node = ros_params.PlannerNodeParams()
    assert node.cmd_vel_stamped and ros_params.PlannerNodeParams(lockstep=True).lockstep
