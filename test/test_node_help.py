"""
``--help`` / ``-h`` on every node's executable: its parameters, and no node on the graph.

``ros2 run legible_nav planner --help`` runs the ``planner`` entry point with ``--help``;
``python -m legible_nav.nodes.planner --help`` runs the same ``main``. It must list the
parameters with their descriptions, defaults and ranges and exit 0 without starting ROS:
while it runs, a test node on the same domain must never see a node of that name.
"""

from __future__ import annotations

import dataclasses
import time

from legible_nav.core.params import field_spec, PlannerParams
import pytest
from ros_harness import NodeProcess


pytestmark = pytest.mark.ros

#: node -> (help flag, parameter lines the listing must hold)
EXPECTED = {
    'planner': ('--help', [
        'max_planning_ms (double, default 80, allowed range',
        "method (string, default 'ours', read only)",
        'rate_hz (double, default 10, allowed range [0.1, 100])']),
    'simulator': ('-h', [
        'publish_clock (bool, default false, read only)',
        'seed (integer, default 0, allowed range [0, 2.14748e+09], read only)']),
    'recorder': ('--help', [
        'flush_period (double, default 1, allowed range (0, 600])', 'topics (string array']),
    'viewer': ('-h', [
        'save_rate (double, default 1, allowed range (0, 60], read only)',
        'max_frames (integer, default 3600, allowed range [0, 1e+07], read only)']),
}


def _planner_doc(name: str) -> str:
    """Return the description of a core tunable from the core's schema."""
    return field_spec(next(f for f in dataclasses.fields(PlannerParams) if f.name == name)).doc


@pytest.mark.parametrize('node_name', sorted(EXPECTED))
def test_help_lists_the_parameters_and_starts_no_node(node_name, ros_env, ros_node,
                                                      tmp_path):
    flag, lines = EXPECTED[node_name]
    process = NodeProcess(f'legible_nav.nodes.{node_name}', env=ros_env,
                          log_path=tmp_path / 'help.log', cwd=tmp_path)
    process.command.append(flag)             # before any --ros-args, as `ros2 run` passes it
    seen: set[str] = set()
    try:
        process.start()
        deadline = time.monotonic() + 20
        while process.running and time.monotonic() < deadline:
            seen.update(name for name, _ in ros_node.node.get_node_names_and_namespaces())
            time.sleep(0.01)
        assert process.wait(1.0) == 0, process.output()
    finally:
        process.stop()
    assert node_name not in seen, seen
    text = process.output()
    assert text.startswith(f'usage: {node_name} [--help]'), text
    for line in [*lines, 'use_sim_time (bool, default false)']:
        assert line in text, (line, text)
    if node_name == 'planner':
        assert _planner_doc('max_planning_ms') in ' '.join(text.split()), text
