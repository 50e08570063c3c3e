"""
Every node's parameters as a ROS 2 user reads them over DDS, and the shipped params files.

Each node runs as its own process; the test's rclpy node calls its ``list_parameters``,
``get_parameters`` and ``describe_parameters`` services (rcl_interfaces), as ``ros2 param
list/get/describe/dump`` do. There is no ``ros2`` CLI here: ``dump`` below is a stand-in for
Jazzy's ``ros2 param dump`` (ros2param/verb/dump.py): the names listed, sorted, their values
in one get-parameters request, dotted names nested, YAML under the node's full name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re
from typing import Any

import pytest
from ros_harness import flatten
import yaml


pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
# rclpy's own parameters: no description of ours to check.
RCLPY_OWN = {'use_sim_time', 'start_type_description_service'}
# Words that mark a description nobody wrote.
PLACEHOLDER = re.compile(r'\b(todo|fixme|tbd|xxx|placeholder|description)\b', re.IGNORECASE)


class ParameterClient:
    """The parameter services of one node, called from the test's rclpy node."""

    def __init__(self, ros: Any, node_name: str, process: Any) -> None:
        from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters

        self.ros = ros
        self.node_name = node_name
        self.process = process
        self.clients = {
            kind: ros.node.create_client(srv, f'{node_name}/{kind}')
            for kind, srv in (('list_parameters', ListParameters),
                              ('get_parameters', GetParameters),
                              ('describe_parameters', DescribeParameters))}

    def call(self, kind: str, **fields: Any) -> Any:
        """Call one service of the node; return its response."""
        client = self.clients[kind]
        self.ros.wait_for(lambda: client.service_is_ready() or not self.process.running, 30,
                          f'{self.node_name}/{kind}:\n{self.process.output()}')
        assert self.process.running, self.process.output()
        request = client.srv_type.Request(**fields)
        return self.ros.call(client, request, 10, f'the answer of {self.node_name}/{kind}')

    def names(self) -> list[str]:
        """Return every parameter the node lists, sorted (as ros2 param dump asks for them)."""
        return sorted(self.call('list_parameters').result.names)

    def values(self, names: list[str]) -> list[Any]:
        """Return the rcl_interfaces ParameterValues of names, in one request."""
        return list(self.call('get_parameters', names=names).values)

    def python_values(self) -> dict[str, Any]:
        """Return {name: value} of every parameter, in one request (arrays as lists)."""
        from rclpy.parameter import parameter_value_to_python
        names = self.names()
        return {n: _plain(parameter_value_to_python(v))
                for n, v in zip(names, self.values(names))}

    def dump(self) -> dict[str, Any]:
        """Return what ``ros2 param dump <node>`` prints, as a mapping."""
        params: dict[str, Any] = {}
        for name, value in self.python_values().items():
            *sections, key = name.split('.')
            holder = params
            for section in sections:
                holder = holder.setdefault(section, {})
            holder[key] = value
        return {self.node_name: {'ros__parameters': params}}


def _plain(value: Any) -> Any:
    """Return a parameter value with arrays as lists (rclpy gives array.array for numbers)."""
    return list(value) if not isinstance(value, (str, bytes)) and hasattr(value, '__len__') \
        else value


def start_plain(start_node: Any, name: str, tmp_path: Path, *args: str) -> Any:
    """Start a node as a user would first try it: no params file, nothing to show."""
    extra = {'viewer': ['-p', 'headless:=true'],
             'recorder': ['-p', f"output:={tmp_path / 'bag'}"]}.get(name, [])
    return start_node(name, *extra, *args)


@dataclass
class PlainNode:
    """What one node started without a params file answers over its parameter services."""

    names: list[str]              # every listed parameter, sorted
    values: list[Any]             # their rcl_interfaces ParameterValues, in one request
    descriptors: list[Any]        # their ParameterDescriptors, in one request
    running: bool                 # still running after it answered
    output: str


@pytest.fixture(scope='module')
def plain_node(module_start_node, module_ros_node, tmp_path_factory):
    """
    Return name -> PlainNode: each node started once without a params file and asked once.

    The tests below read the same answers, so each node starts once for all of them.
    """
    answers: dict[str, PlainNode] = {}
    tmp_path = tmp_path_factory.mktemp('plain')

    def ask(name: str) -> PlainNode:
        if name not in answers:
            node = start_plain(module_start_node, name, tmp_path)
            client = ParameterClient(module_ros_node, f'/{name}', node)
            names = client.names()
            values = client.values(names)
            descriptors = client.call('describe_parameters', names=names).descriptors
            answers[name] = PlainNode(names, values, list(descriptors), node.running,
                                      node.output())
            node.stop()
        return answers[name]
    return ask


@pytest.mark.parametrize('name', ['planner', 'simulator', 'recorder', 'viewer'])
def test_get_parameters_answers_every_listed_parameter_with_a_value_of_its_type(
        plain_node, name):
    from rcl_interfaces.msg import ParameterType

    node = plain_node(name)
    names, values = node.names, node.values
    assert len(names) > 5, names
    # One NOT_SET parameter makes rclpy answer the whole request with no values at all.
    assert len(values) == len(names), f'{len(values)} values for {len(names)} names'
    for param, value, descriptor in zip(names, values, node.descriptors):
        assert value.type != ParameterType.PARAMETER_NOT_SET, param
        assert value.type == descriptor.type, (param, value.type, descriptor.type)
    assert node.running, node.output
    if name == 'planner':      # the empty arrays are typed arrays with a value: []
        got = dict(zip(names, values))
        assert got['peripheral'].type == ParameterType.PARAMETER_STRING_ARRAY
        assert list(got['peripheral'].string_array_value) == []


# Arrays of coordinates: any finite numbers, checked by the node (a start, a goal, an area).
COORDINATES = {'robot_start', 'robot_goal', 'human_starts', 'human_goals', 'view'}


@pytest.mark.parametrize('name', ['planner', 'simulator', 'recorder', 'viewer'])
def test_every_parameter_has_a_real_description_and_each_numeric_one_its_range(
        plain_node, name):
    from rcl_interfaces.msg import ParameterType as T

    node = plain_node(name)
    described = [(n, d) for n, d in zip(node.names, node.descriptors) if n not in RCLPY_OWN]
    assert described, node.names
    for param, d in described:
        text = d.description
        assert len(text) >= 10 and len(text.split()) >= 2 and text != param, (param, text)
        assert not PLACEHOLDER.search(text), (param, text)
        ranges = list(d.floating_point_range) + list(d.integer_range)
        if d.type in (T.PARAMETER_DOUBLE, T.PARAMETER_INTEGER):
            kind = d.floating_point_range if d.type == T.PARAMETER_DOUBLE else d.integer_range
            assert len(kind) == len(ranges) == 1, (param, d)
            assert d.additional_constraints.startswith('allowed range '), (param, d)
        elif d.type in (T.PARAMETER_DOUBLE_ARRAY, T.PARAMETER_INTEGER_ARRAY) and \
                param not in COORDINATES:
            assert re.match(r'allowed range \S+, \S+ for each element$',
                            d.additional_constraints), (param, d)
        else:
            assert not ranges, (param, d)


def test_a_simulator_started_without_a_params_file_runs_the_shipped_file_values(plain_node):
    from rclpy.parameter import parameter_value_to_python

    sim = plain_node('simulator')
    values = {n: _plain(parameter_value_to_python(v)) for n, v in zip(sim.names, sim.values)}
    shipped = flat_params(CONFIG / 'simulator.yaml')
    assert {k: values[k] for k in shipped} == shipped
    assert values['mode'] == 'lockstep' and values['cmd_vel_stamped'] is True
    assert sim.running, sim.output     # its parameters were all accepted


def test_a_dumped_planner_parameter_file_starts_a_planner_with_the_same_values(
        start_node, ros_node, tmp_path):
    first = start_plain(start_node, 'planner', tmp_path, '-p', 'peripheral:=[cart]')
    dumped = ParameterClient(ros_node, '/planner', first).dump()
    params = dumped['/planner']['ros__parameters']
    assert params['peripheral'] == ['cart'] and params['max_planning_ms'] == 80.0
    # An empty array is dumped as [] and loaded back as one; rate_hz shows the file applied.
    params['peripheral'] = []
    params['rate_hz'] = 7.0
    dump_file = tmp_path / 'planner_dump.yaml'
    dump_file.write_text(yaml.dump({'/second/planner': dumped['/planner']},
                                   default_flow_style=False))
    second = start_node('planner', '-r', '__ns:=/second', '--params-file', str(dump_file))
    again = ParameterClient(ros_node, '/second/planner', second).python_values()
    for key, value in flatten(params).items():
        assert again[key] == value, (key, again[key], value)
    assert second.running, second.output()


def flat_params(path: Path) -> dict[str, Any]:
    """Return {dotted name: value} a params file sets, under its one top-level key."""
    (section,) = yaml.safe_load(path.read_text()).values()
    return flatten(section['ros__parameters'])


@pytest.mark.parametrize('path', ['planner.yaml', 'simulator.yaml'])
def test_the_shipped_params_files_apply_to_any_node_name_and_namespace(path):
    # The file is read by the top-level key: '/**' matches every node.
    assert list(yaml.safe_load((CONFIG / path).read_text())) == ['/**']


# A value each copy of a shipped file changes, so that the test sees the file was applied
# (the rest equal the node's defaults).
MARKED = {'planner': ('    rate_hz: 10.0 ', '    rate_hz: 7.0 ', 'rate_hz', 7.0),
          'simulator': ('    seed: 0 ', '    seed: 7 ', 'seed', 7)}


@pytest.mark.parametrize('remap, full_name', [(('-r', '__ns:=/robot1'), '/robot1/NAME'),
                                              (('-r', '__node:=other'), '/other')])
@pytest.mark.parametrize('name', ['planner', 'simulator'])
def test_a_remapped_node_takes_the_values_of_the_shipped_params_file(
        start_node, ros_node, tmp_path, name, remap, full_name):
    old, new, key, value = MARKED[name]
    text = (CONFIG / f'{name}.yaml').read_text()
    assert text.count(old) == 1
    marked = tmp_path / f'{name}.yaml'
    marked.write_text(text.replace(old, new))
    node = start_node(name, *remap, '--params-file', str(marked))
    values = ParameterClient(ros_node, full_name.replace('NAME', name), node).python_values()
    assert values[key] == value, node.output()
    shipped = flat_params(marked)
    assert {k: values[k] for k in shipped} == shipped
    if name == 'planner':
        assert values['max_planning_ms'] == 80.0 and values['cmd_vel_stamped'] is True
    assert node.running, node.output()
