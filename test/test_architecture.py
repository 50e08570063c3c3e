"""
The package's architecture: who may import whom, and what ``import legible_nav`` gives.

Every module under legible_nav/ is read with ``ast`` and all its imports are collected: at
module level and inside functions, relative ones resolved, ``from package import module``
taken as an import of that module. The layers follow the data flow: core (ROS-free planner)
<- baselines <- sim <- evaluation, with recording on core, sim and evaluation; nodes/ (the
only ROS code) and cli may import anything; nothing imports cli but ``__main__``; and no
module imports itself through others. Each check is also run on a small synthetic package
with known violations, so that it is seen to fail.
"""

import ast
from dataclasses import dataclass
import os
from pathlib import Path
import subprocess
import sys

import legible_nav
from legible_nav.core import conditioning, datatypes, params, planner
import pytest


ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'legible_nav'

# What each layer (the subpackage under legible_nav/, 'root' for legible_nav/__init__.py) may
# import of the package. Importing the root means importing the core: it re-exports the core.
EVERY_LAYER = frozenset({'root', 'core', 'baselines', 'sim', 'evaluation', 'recording',
                         'nodes'})
ALLOWED_LAYERS = {
    'root': {'core'},
    'core': {'core'},
    'baselines': {'core', 'baselines'},
    'sim': {'core', 'baselines', 'sim'},
    'evaluation': {'core', 'baselines', 'sim', 'evaluation'},
    'recording': {'core', 'sim', 'evaluation', 'recording'},
    'nodes': EVERY_LAYER,
    'cli': EVERY_LAYER,
    '__main__': EVERY_LAYER | {'cli'},
}
# Third-party libraries the core may use besides the standard library.
CORE_LIBRARIES = {'numpy', 'scipy', 'osqp'}
# ROS client libraries and interface packages (only nodes/ may import them). ``rosbags`` and
# ``mcap_ros2`` are plain PyPI libraries that read and write bags without ROS;
# ``ament_index_python`` only reads the install layout (sim/data_files.py finds config there).
ROS_PACKAGES = {'rclpy', 'builtin_interfaces', 'rcl_interfaces', 'rosgraph_msgs',
                'rosidl_runtime_py', 'rosbag2_py', 'launch', 'launch_ros', 'tf2_ros'}
ROS_SUFFIXES = ('_msgs', '_srvs', '_interfaces')
CLI = f'{PACKAGE}.cli'
MAIN = f'{PACKAGE}.__main__'
# Modules that ``import legible_nav`` must not load (ROS, plotting, optional solvers).
NOT_ON_IMPORT = ('rclpy', 'matplotlib', 'cvxpy', 'jax')


@dataclass(frozen=True)
class Import:
    """One import statement's target, resolved to a full module name, and where it is."""

    importer: str     # the importing module, e.g. legible_nav.core.ibr
    target: str       # the imported module, e.g. legible_nav.core.scp or numpy.linalg
    path: str         # the importing file, relative to the tree's root
    line: int

    def __str__(self) -> str:
        return f'{self.path}:{self.line}: {self.importer} imports {self.target}'


def module_names(root: Path) -> dict[str, Path]:
    """Return every module of the package under ``root`` by its dotted name."""
    names = {}
    for path in sorted((root / PACKAGE).rglob('*.py')):
        parts = list(path.relative_to(root).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts.pop()
        names['.'.join(parts)] = path
    return names


def _imported(node: ast.AST, module: str, is_package: bool,
              modules: dict[str, Path]) -> list[str]:
    """Return the modules one import statement imports (empty for any other node)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level:
        base = module.split('.') if is_package else module.split('.')[:-1]
        base = base[:len(base) - (node.level - 1)]
        source = '.'.join(base + ([node.module] if node.module else []))
    else:
        source = node.module
    # ``from package import name``: the submodule when there is one, else the package
    return [f'{source}.{alias.name}' if f'{source}.{alias.name}' in modules else source
            for alias in node.names]


def collect_imports(root: Path) -> dict[str, list[Import]]:
    """Return every import (module level and function-local) of every module under root."""
    modules = module_names(root)
    graph = {}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        rel = str(path.relative_to(root))
        is_package = path.name == '__init__.py'
        found = [Import(module, target, rel, node.lineno) for node in ast.walk(tree)
                 for target in _imported(node, module, is_package, modules)]
        graph[module] = sorted(found, key=lambda imp: imp.line)
    return graph


def layer(module: str) -> str | None:
    """Return the layer of a module of the package ('root' for the package), else None."""
    parts = module.split('.')
    if parts[0] != PACKAGE:
        return None
    return parts[1] if len(parts) > 1 else 'root'


def is_ros(module: str) -> bool:
    """Say whether a module belongs to ROS (a client library or an interface package)."""
    top = module.split('.')[0]
    return top in ROS_PACKAGES or top.endswith(ROS_SUFFIXES)


def core_violations(graph: dict[str, list[Import]]) -> list[Import]:
    """Return the imports of core/ (and of the root, which re-exports it) from outside it."""
    allowed = set(sys.stdlib_module_names) | CORE_LIBRARIES
    return [imp for imports in graph.values() for imp in imports
            if layer(imp.importer) in ('core', 'root')
            and layer(imp.target) != 'core' and imp.target.split('.')[0] not in allowed]


def direction_violations(graph: dict[str, list[Import]]) -> list[Import]:
    """Return the imports of the package against the allowed directions between layers."""
    out = []
    for imports in graph.values():
        for imp in imports:
            target = layer(imp.target)
            if target is None:
                continue
            target = 'core' if target == 'root' else target
            if target not in ALLOWED_LAYERS.get(layer(imp.importer), ()) and target != 'cli':
                out.append(imp)      # (cli has its own check)
    return out


def ros_violations(graph: dict[str, list[Import]]) -> list[Import]:
    """Return the imports of ROS outside nodes/."""
    return [imp for imports in graph.values() for imp in imports
            if is_ros(imp.target) and layer(imp.importer) != 'nodes']


def cli_violations(graph: dict[str, list[Import]]) -> list[Import]:
    """Return the imports of the command line by anything but ``__main__``."""
    return [imp for imports in graph.values() for imp in imports
            if imp.target == CLI and imp.importer != MAIN]


def import_cycles(graph: dict[str, list[Import]]) -> list[list[Import]]:
    """Return one cycle of imports through each strongly connected set of modules."""
    edges = {m: {} for m in graph}
    for module, imports in graph.items():
        for imp in imports:
            if imp.target in graph:
                edges[module].setdefault(imp.target, imp)
    cycles = []
    for component in _strongly_connected(edges):
        start = min(component)
        if len(component) > 1 or start in edges[start]:
            cycles.append(_cycle_through(start, component, edges))
    return sorted(cycles, key=lambda cycle: cycle[0].importer)


def _strongly_connected(edges: dict[str, dict[str, Import]]) -> list[set[str]]:
    """Tarjan's strongly connected components of the module graph."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in edges[node]:
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == node:
                    break
            components.append(component)

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return components


def _cycle_through(start: str, component: set[str],
                   edges: dict[str, dict[str, Import]]) -> list[Import]:
    """Return the shortest chain of imports from ``start`` back to itself within component."""
    paths = {start: []}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for nxt, imp in sorted(edges[node].items()):
                if nxt == start:
                    return paths[node] + [imp]
                if nxt in component and nxt not in paths:
                    paths[nxt] = paths[node] + [imp]
                    following.append(nxt)
        frontier = following
    raise AssertionError(f'no cycle through {start}')     # a component always has one


def listed(imports: list[Import]) -> str:
    """Return one line per offending import: file, line, importer and what it imports."""
    return '\n'.join(str(imp) for imp in imports)


@pytest.fixture(scope='module')
def graph() -> dict[str, list[Import]]:
    return collect_imports(ROOT)


def test_core_imports_only_the_core_the_standard_library_numpy_scipy_and_osqp(graph):
    bad = core_violations(graph)
    assert not bad, 'imports from outside the core:\n' + listed(bad)


def test_layers_import_only_in_the_allowed_directions(graph):
    bad = direction_violations(graph)
    assert not bad, 'imports against the layer directions:\n' + listed(bad)


def test_only_nodes_import_ros(graph):
    bad = ros_violations(graph)
    assert not bad, 'ROS imports outside legible_nav/nodes/:\n' + listed(bad)


def test_nothing_but_main_imports_the_command_line(graph):
    bad = cli_violations(graph)
    assert not bad, f'imports of {CLI}:\n' + listed(bad)


def test_no_import_cycles(graph):
    cycles = import_cycles(graph)
    assert not cycles, 'import cycles:\n' + '\n\n'.join(listed(c) for c in cycles)


def test_every_module_is_in_a_layer_with_allowed_directions(graph):
    unknown = sorted(m for m in graph if layer(m) not in ALLOWED_LAYERS)
    assert not unknown, f'modules in no layer of ALLOWED_LAYERS: {unknown}'


SYNTHETIC = {
    '__init__.py': "import yaml\n__version__ = '0'\n",
    '__main__.py': 'from legible_nav.cli import main\n',
    'cli.py': 'import rclpy\nfrom legible_nav.nodes import node\n',
    'core/__init__.py': '',
    'core/a.py': ('import math\n\nimport numpy as np\n\n\n'
                  'def f():\n    import rclpy\n    from ..sim import world\n'
                  '    from . import b\n'),
    'core/b.py': 'from legible_nav.core.a import f\nimport matplotlib.pyplot as plt\n',
    'sim/__init__.py': '',
    'sim/world.py': 'from legible_nav.evaluation import metrics\nfrom legible_nav import cli\n',
    'evaluation/__init__.py': '',
    'evaluation/metrics.py': 'from legible_nav import __version__\nfrom .plots import x\n',
    'evaluation/plots.py': 'from legible_nav.evaluation.metrics import y\n',
    'recording/__init__.py': '',
    'recording/bag.py': ('import rosbags\nfrom legible_nav.baselines import sfm\n'
                         'from std_msgs.msg import String\n'),
    'baselines/__init__.py': '',
    'baselines/sfm.py': '',
    'nodes/__init__.py': '',
    'nodes/node.py': 'import rclpy\nfrom geometry_msgs.msg import Twist\nimport legible_nav.cli\n',
}


@pytest.fixture
def synthetic(tmp_path) -> dict[str, list[Import]]:
    for name, text in SYNTHETIC.items():
        path = tmp_path / PACKAGE / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return collect_imports(tmp_path)


def pairs(imports: list[Import]) -> set[tuple[str, str]]:
    return {(imp.importer.removeprefix('legible_nav.'), imp.target) for imp in imports}


def test_collected_imports_include_function_local_and_resolve_relative_ones(synthetic):
    assert [(imp.target, imp.line) for imp in synthetic['legible_nav.core.a']] == [
        ('math', 1), ('numpy', 3), ('rclpy', 7), ('legible_nav.sim.world', 8),
        ('legible_nav.core.b', 9)]
    assert [imp.target for imp in synthetic['legible_nav.evaluation.metrics']] == [
        'legible_nav', 'legible_nav.evaluation.plots']
    assert str(synthetic['legible_nav.core.a'][2]) == \
        'legible_nav/core/a.py:7: legible_nav.core.a imports rclpy'


def test_each_check_finds_the_violations_planted_in_a_synthetic_package(synthetic):
    assert pairs(core_violations(synthetic)) == {
        ('legible_nav', 'yaml'), ('core.a', 'rclpy'), ('core.a', 'legible_nav.sim.world'),
        ('core.b', 'matplotlib.pyplot')}
    assert pairs(direction_violations(synthetic)) == {
        ('core.a', 'legible_nav.sim.world'), ('sim.world', 'legible_nav.evaluation.metrics'),
        ('recording.bag', 'legible_nav.baselines.sfm')}
    assert pairs(ros_violations(synthetic)) == {
        ('core.a', 'rclpy'), ('cli', 'rclpy'), ('recording.bag', 'std_msgs.msg')}
    assert pairs(cli_violations(synthetic)) == {
        ('sim.world', 'legible_nav.cli'), ('nodes.node', 'legible_nav.cli')}
    cycles = [[(imp.importer, imp.target) for imp in cycle]
              for cycle in import_cycles(synthetic)]
    assert cycles == [
        [('legible_nav.cli', 'legible_nav.nodes.node'),
         ('legible_nav.nodes.node', 'legible_nav.cli')],
        [('legible_nav.core.a', 'legible_nav.core.b'),
         ('legible_nav.core.b', 'legible_nav.core.a')],
        [('legible_nav.evaluation.metrics', 'legible_nav.evaluation.plots'),
         ('legible_nav.evaluation.plots', 'legible_nav.evaluation.metrics')]]


def test_the_package_exports_the_planner_facade_and_its_data():
    exported = {
        'Planner': planner.Planner, 'Observation': datatypes.Observation,
        'PlanResult': datatypes.PlanResult, 'PlanDiagnostics': datatypes.PlanDiagnostics,
        'Wall': datatypes.Wall, 'PlannerParams': params.PlannerParams,
        'method_preset': params.method_preset, 'human_preset': params.human_preset,
        'with_overrides': params.with_overrides,
        'InvalidObservation': conditioning.InvalidObservation}
    assert set(legible_nav.__all__) == set(exported) | {'__version__'}
    for name, value in exported.items():
        assert getattr(legible_nav, name) is value, name
    assert isinstance(legible_nav.__version__, str)


def test_importing_the_package_loads_neither_ros_nor_plotting_nor_optional_solvers():
    code = ('import sys\nimport legible_nav\n'
            'print(legible_nav.__file__)\n'
            f'print(sorted({{m.split(".")[0] for m in sys.modules}} & {set(NOT_ON_IMPORT)}))\n')
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get('PYTHONPATH')) if p)
    done = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                          text=True, check=True, env=dict(os.environ, PYTHONPATH=path))
    location, loaded = done.stdout.splitlines()
    assert Path(location).resolve() == ROOT / PACKAGE / '__init__.py'
    assert loaded == '[]', f'import legible_nav loads {loaded}'


def test_importing_a_light_submodule_does_not_load_the_planner():
    # the public names load on first use, so a node or bag tool that needs only the planar
    # helpers does not start with scipy and osqp
    code = ('import sys\nimport legible_nav.core.planar\n'
            'print(sorted({m.split(".")[0] for m in sys.modules} & {"scipy", "osqp"}))\n')
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get('PYTHONPATH')) if p)
    done = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                          text=True, check=True, env=dict(os.environ, PYTHONPATH=path))
    assert done.stdout.strip() == '[]', f'import legible_nav.core.planar loads {done.stdout}'
