"""
config/planner.yaml and the planner node's parameters agree with the one parameter schema.

Every key of the YAML, set or commented out, is a schema parameter with the node's default
(the dataclass default; for the core, the method preset as a robot runs it,
``ros_params.node_core_defaults``), so a node started without the file runs with the values
the file sets; every parameter a running node declares has the schema's description and,
where numeric, the schema's range.
"""

import dataclasses
from pathlib import Path
import re

from legible_nav.core.params import field_spec, method_preset, PlannerParams, with_overrides
import pytest
from ros_harness import flatten, in_process_planner
import yaml


ros_params = pytest.importorskip('legible_nav.nodes.ros_params', reason='rclpy needed')

REPO = Path(__file__).resolve().parents[1]
PLANNER_YAML = REPO / 'config' / 'planner.yaml'
# A commented-out parameter line inside ros__parameters: '    # key: value', '    #   key:
# value' below a commented-out section, '      # key: value' in a section that is set.
COMMENTED_KEY = re.compile(r'^(\s*)# ( *[a-z_]+:.*)$')
# The core parameters a node declares without a params file.
NODE_CORE_DEFAULTS = ros_params.node_core_defaults('ours')


def schema_fields(params, prefix=''):
    """{ROS name: (field, default)} of every field of a params dataclass, nested dotted."""
    out = {}
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if dataclasses.is_dataclass(value):
            out.update(schema_fields(value, f'{prefix}{f.name}.'))
        else:
            out[f'{prefix}{f.name}'] = (f, value)
    return out


def schema_defaults() -> dict:
    """Every planner parameter the YAML may set: method, core tunables, node parameters."""
    params = {'method': (None, 'ours')}
    params.update(schema_fields(NODE_CORE_DEFAULTS))
    params.update(schema_fields(ros_params.PlannerNodeParams()))
    return params


def set_values() -> dict:
    """{dotted key: value} of every key planner.yaml sets."""
    return flatten(yaml.safe_load(PLANNER_YAML.read_text())['/**']['ros__parameters'])


def as_ros(f, value):
    """Return a schema default as the YAML writes it (None negative, tuples as lists)."""
    if f is not None and value is None and field_spec(f).optional:
        return ros_params.ROS_NONE
    return list(value) if isinstance(value, tuple) else value


def test_every_set_key_of_planner_yaml_is_the_node_default():
    values = set_values()
    schema = schema_defaults()
    assert set(values) <= set(schema), sorted(set(values) - set(schema))
    differing = {key: (value, as_ros(*schema[key])) for key, value in values.items()
                 if value != as_ros(*schema[key])}
    assert not differing, f'values that are not the node defaults (value, default): {differing}'
    # the robot-facing defaults, said explicitly
    assert values['safety.enabled'] is True and values['max_planning_ms'] == 80.0
    assert values['cmd_vel_stamped'] is True
    # The values are valid, too: the dataclasses accept them.
    core = {k: v for k, v in values.items() if k in schema_fields(PlannerParams())}
    with_overrides(PlannerParams(), core)
    node = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()
            if k in schema_fields(ros_params.PlannerNodeParams())}
    ros_params.PlannerNodeParams(**node)


def test_every_commented_out_key_of_planner_yaml_is_a_schema_tunable_with_its_default():
    lines = PLANNER_YAML.read_text().splitlines()
    start = lines.index('  ros__parameters:') + 1
    # Every commented-out key uncommented where it stands.
    uncommented = lines[:start] + [COMMENTED_KEY.sub(r'\1\2', line) for line in lines[start:]]
    everything = flatten(yaml.safe_load('\n'.join(uncommented))['/**']['ros__parameters'])
    set_keys = set_values()
    assert {k: everything[k] for k in set_keys} == set_keys, 'a set key is commented out again'
    values = {k: v for k, v in everything.items() if k not in set_keys}
    schema = schema_defaults()
    assert len(values) > 30 and set(values) <= set(schema), sorted(set(values) - set(schema))
    assert {'safety.slack_penalty', 'safety.stop_radius', 'peripheral'} <= set(values)
    wrong = {key: (value, as_ros(*schema[key])) for key, value in values.items()
             if value != as_ros(*schema[key])}
    assert not wrong, f'commented values that are not the defaults (value, default): {wrong}'


def node_descriptors(ros_env, *ros_args):
    """{name: ParameterDescriptor} of every parameter a PlannerNode declares (in process)."""
    with in_process_planner(ros_env, *ros_args) as node:
        names = node.list_parameters([], 0).names
        return dict(zip(names, node.describe_parameters(names)))


@pytest.mark.ros
def test_every_planner_node_parameter_has_the_schema_description_and_range(ros_env):
    descriptors = node_descriptors(ros_env)
    schema = schema_defaults()
    rclpy_own = {'use_sim_time', 'start_type_description_service'}
    assert set(descriptors) - rclpy_own == set(schema)
    for name, (f, default) in schema.items():
        descriptor = descriptors[name]
        if f is None:                     # method: a choice, not a field
            assert descriptor.description.startswith('robot method preset (one of: ours')
            continue
        spec = field_spec(f)
        assert descriptor.description == spec.doc, name
        assert descriptor.read_only == (f.metadata.get(ros_params.CHANGE) ==
                                        ros_params.READ_ONLY), name
        float_range = list(descriptor.floating_point_range)
        int_range = list(descriptor.integer_range)
        numeric = (isinstance(default, (int, float)) and not isinstance(default, bool)) or \
            spec.optional
        if not spec.has_range:
            assert not float_range and not int_range and not descriptor.additional_constraints
            continue
        low = ros_params.ROS_NONE if spec.optional else spec.low
        if not numeric:                   # an array: its range holds for each element
            assert not float_range and not int_range, name
            assert descriptor.additional_constraints.endswith('for each element'), name
            continue
        (advertised,) = int_range if isinstance(default, int) else float_range
        assert (advertised.from_value, advertised.to_value) == (low, spec.high), name
        # ROS ranges are closed: an open end is stated, and refused by the dataclass.
        opening = '(' if spec.low_open else '['
        assert descriptor.additional_constraints.startswith(f'allowed range {opening}'), name


@pytest.mark.ros
def test_a_node_started_without_planner_yaml_runs_the_values_it_sets(ros_env):
    with in_process_planner(ros_env) as node:
        values = set_values()
        declared = {k: node.get_parameter(k).value for k in values}
        assert {k: list(v) if isinstance(v, (tuple, list)) else v
                for k, v in declared.items()} == values
        assert node.core_params.safety.enabled and node.settings.hold_time == 10.0
        assert node.core_params.max_planning_ms == 80.0 and node.settings.cmd_vel_stamped
        # and what the file leaves unset or commented out is the schema default too
        for name, (f, default) in schema_defaults().items():
            value = node.get_parameter(name).value
            value = value if isinstance(value, (str, bool, int, float)) else list(value)
            assert value == as_ros(f, default), name


@pytest.mark.ros
def test_node_parameters_follow_the_method_preset_and_overrides(ros_env):
    with in_process_planner(ros_env, '-p', 'method:=oc', '-p', 'other.budget:=0.3',
                            '-p', 'limits.v_max:=1.2', '-p', 'peripheral:=[cart]') as node:
        oc = method_preset('oc')
        assert node.core_params.ego == oc.ego and node.core_params.ego.budget is None
        assert node.core_params.other.budget == 0.3
        assert node.core_params.limits.v_max == 1.2
        assert node.settings.peripheral == ('cart',) and node.settings.humans == ('human',)
        assert node.get_parameter('ego.budget').value == ros_params.ROS_NONE
