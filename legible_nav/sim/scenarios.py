"""
Scenarios: the paper's 199-run head-on set and user scenario files (YAML).

A scenario file::

    duration: 5.0                      # seconds
    robot: {start: [x, y, theta, v], goal: [x, y]}
    humans:                            # one or more
      - {start: [x, y, theta, v], goal: [x, y]}
      - {start: [x, y, theta, v], goal: [x, y], model: orca, group: a}
    walls:                             # optional straight walls: the line through p1, p2;
      - {p1: [x, y], p2: [x, y], free_side: [x, y]}   # agents stay on free_side's side
    peripheral:                        # optional agents that keep their velocity
      - {start: [x, y, theta, v]}
    goal_tolerance: 0.0                # optional: end when every agent is this close (0: never)
    obstacles:                         # optional static obstacles every agent avoids
      - {polygon: [[x, y], [x, y], [x, y], ...]}      # two vertices: a thin wall
      - {circle: {center: [x, y], radius: r}}
    route: [[x, y], [x, y], ...]       # optional route for the robot; last point = its goal

A goal may carry a third entry, the heading wanted at the goal; without it the agent's start
heading is used, as in the reference (the budget's goal term g = [gx, gy, theta_start, 0]).

A human's optional ``model:`` is its simulated model, one of ``humans.HUMAN_MODELS`` (e.g.
``ibr``, the package's planner; ``sfm``, social forces; ``orca``), so one scenario can mix
them; the humans without one take the model the episode is run with (``--human``). A list
of models given per human (the simulator node's ``human_mode``) is used as given. A human's
optional ``group:`` names the group it walks with: the humans with the same name keep
together (the social force model's group attraction; other models ignore it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any

from legible_nav.core.datatypes import Wall
from legible_nav.sim.humans import HUMAN_MODELS
import numpy as np
import yaml


HEAD_ON_RUNS = 199
HUMAN_KEYS = ('start', 'goal', 'model', 'group')


@dataclass(frozen=True)
class AgentSpec:
    """Start state [x, y, theta, v] and goal [x, y, heading] of one agent (a human's model)."""

    start: tuple[float, float, float, float]
    goal: tuple[float, float, float]
    model: str | None = None            # a human's own model; None: the episode's
    group: str | None = None            # the group a human walks with; None: alone

    @staticmethod
    def make(start, goal=None, model: str | None = None,
             group: str | None = None) -> 'AgentSpec':
        """Validate and complete: a goal without heading takes the start heading."""
        if model is not None and model not in HUMAN_MODELS:
            raise ValueError(f'model must be one of {list(HUMAN_MODELS)}, got {model!r}')
        if group is not None and not isinstance(group, (str, int)):
            raise ValueError(f'group must be a name, got {group!r}')
        s = [float(v) for v in start]
        if len(s) != 4 or not all(math.isfinite(v) for v in s):
            raise ValueError(f'start must be four finite numbers [x, y, theta, v], got {start}')
        if goal is None:
            g = [s[0], s[1], s[2]]
        else:
            g = [float(v) for v in goal]
            if len(g) == 2:
                g.append(s[2])
            if len(g) != 3 or not all(math.isfinite(v) for v in g):
                raise ValueError(f'goal must be [x, y] or [x, y, heading], got {goal}')
        return AgentSpec(tuple(s), tuple(g), model,
                         None if group is None else str(group))


@dataclass(frozen=True)
class Scenario:
    """One interaction to simulate."""

    name: str
    robot: AgentSpec
    humans: tuple[AgentSpec, ...]
    walls: tuple[Wall, ...] = ()
    peripheral: tuple[AgentSpec, ...] = ()
    duration: float = 5.0
    goal_tolerance: float = 0.0
    extra: dict = field(default_factory=dict, compare=False)
    polygons: tuple[tuple[tuple[float, float], ...], ...] = ()
    circles: tuple[tuple[float, float, float], ...] = ()      # (x, y, radius)
    route: tuple[tuple[float, float], ...] = ()

    def human_models(self, default: str) -> list[str]:
        """Return each human's model: its own, else default."""
        return [h.model or default for h in self.humans]

    def group_mates(self) -> list[tuple[int, ...]]:
        """Return, for each human, the indices of the other humans in its group."""
        return [tuple(j for j, other in enumerate(self.humans)
                      if j != i and h.group is not None and other.group == h.group)
                for i, h in enumerate(self.humans)]

    def obstacle_points(self) -> np.ndarray:
        """Return the circles as (K, 3) obstacle points [x, y, radius] (Observation)."""
        return np.array(self.circles, float).reshape(-1, 3)

    def obstacle_polygons(self) -> tuple[np.ndarray, ...]:
        """Return the polygons as (V, 2) arrays (Observation)."""
        return tuple(np.array(p, float) for p in self.polygons)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f'duration must be > 0 s, got {self.duration}')
        if not (math.isfinite(self.goal_tolerance) and self.goal_tolerance >= 0):
            raise ValueError(f'goal_tolerance must be >= 0 m, got {self.goal_tolerance}')

    def to_dict(self) -> dict[str, Any]:
        """Return the scenario in the YAML file's form."""
        return {
            'name': self.name, 'duration': self.duration, 'goal_tolerance': self.goal_tolerance,
            'robot': {'start': list(self.robot.start), 'goal': list(self.robot.goal)},
            'humans': [{'start': list(h.start), 'goal': list(h.goal),
                        **({'model': h.model} if h.model else {}),
                        **({'group': h.group} if h.group is not None else {})}
                       for h in self.humans],
            'walls': [{'p1': list(w.p1), 'p2': list(w.p2), 'free_side': list(w.free_side)}
                      for w in self.walls],
            'peripheral': [{'start': list(p.start)} for p in self.peripheral],
            'obstacles': [{'polygon': [list(v) for v in p]} for p in self.polygons]
            + [{'circle': {'center': [x, y], 'radius': r}} for x, y, r in self.circles],
            'route': [list(p) for p in self.route],
        }


def head_on_angle(index: int) -> float:
    """
    Rotation of the robot's start-goal segment for head-on run ``index`` (0..198).

    The order is that of the reference CSV: index 0..99 is k = 0..99, index 100..198 is
    k = -99..-1, with theta_k = k pi / 400.
    """
    if not 0 <= index < HEAD_ON_RUNS:
        raise ValueError(f'head-on index must be in [0, {HEAD_ON_RUNS - 1}], got {index}')
    k = index if index <= 99 else index - HEAD_ON_RUNS
    return k * math.pi / 400


def head_on(index: int) -> Scenario:
    """Return the paper's head-on run: human [10, 0, pi, 0] to [0, 0], robot rotated."""
    th = head_on_angle(index)
    robot = AgentSpec.make([5 - 5 * math.cos(th), -5 * math.sin(th), th, 0.0],
                           [5 + 5 * math.cos(th), 5 * math.sin(th)])
    human = AgentSpec.make([10.0, 0.0, math.pi, 0.0], [0.0, 0.0])
    return Scenario(name=f'head-on:{index}', robot=robot, humans=(human,), duration=5.0)


def _pair(value: Any, what: str) -> tuple[float, float]:
    try:
        v = [float(x) for x in value]
    except (TypeError, ValueError):
        raise ValueError(f'{what} must be [x, y], got {value!r}') from None
    if len(v) != 2 or not all(math.isfinite(x) for x in v):
        raise ValueError(f'{what} must be [x, y], got {value}')
    return (v[0], v[1])


def scenario_from_dict(data: dict[str, Any], name: str = 'scenario') -> Scenario:
    """Build and validate a Scenario from the YAML form (errors name the bad key)."""
    if not isinstance(data, dict):
        raise ValueError('a scenario must be a mapping with keys robot and humans')
    known = {'name', 'duration', 'robot', 'humans', 'walls', 'peripheral', 'goal_tolerance',
             'description', 'obstacles', 'route'}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f'unknown scenario keys: {sorted(unknown)} (known: {sorted(known)})')
    try:
        robot = AgentSpec.make(data['robot']['start'], data['robot']['goal'])
    except (KeyError, TypeError) as err:
        raise ValueError(f'robot needs start and goal: {err}') from None
    humans_raw = data.get('humans') or []
    if not humans_raw:
        raise ValueError('a scenario needs at least one human under "humans"')
    humans = []
    for i, h in enumerate(humans_raw):
        try:
            extra_keys = set(h) - set(HUMAN_KEYS)
            if extra_keys:
                raise ValueError(f'unknown keys {sorted(extra_keys)} (known: {list(HUMAN_KEYS)})')
            humans.append(AgentSpec.make(h['start'], h['goal'], h.get('model'), h.get('group')))
        except (KeyError, TypeError) as err:
            raise ValueError(f'humans[{i}] needs start and goal: {err}') from None
        except ValueError as err:
            raise ValueError(f'humans[{i}]: {err}') from None
    walls = []
    for i, w in enumerate(data.get('walls') or []):
        try:
            wall = Wall(_pair(w['p1'], f'walls[{i}].p1'), _pair(w['p2'], f'walls[{i}].p2'),
                        _pair(w['free_side'], f'walls[{i}].free_side'))
        except (KeyError, TypeError) as err:
            raise ValueError(f'walls[{i}] needs p1, p2 and free_side: {err}') from None
        wall.halfplane()     # validates geometry
        walls.append(wall)
    peripheral = []
    for i, p in enumerate(data.get('peripheral') or []):
        try:
            peripheral.append(AgentSpec.make(p['start'], p.get('goal')))
        except (KeyError, TypeError) as err:
            raise ValueError(f'peripheral[{i}] needs start: {err}') from None
    polygons, circles = _obstacles(data.get('obstacles') or [])
    route_raw = data.get('route') or []
    if not isinstance(route_raw, list):
        raise ValueError(f'route must be a list of [x, y], got {route_raw!r}')
    route = tuple(_pair(p, f'route[{i}]') for i, p in enumerate(route_raw))
    if route and math.hypot(route[-1][0] - robot.goal[0], route[-1][1] - robot.goal[1]) > 1e-6:
        raise ValueError(f'the last point of route, {list(route[-1])}, must be the robot goal '
                         f'{list(robot.goal[:2])}')
    return Scenario(name=str(data.get('name', name)), robot=robot, humans=tuple(humans),
                    walls=tuple(walls), peripheral=tuple(peripheral),
                    duration=float(data.get('duration', 5.0)),
                    goal_tolerance=float(data.get('goal_tolerance', 0.0)),
                    extra={'description': data.get('description', '')},
                    polygons=polygons, circles=circles, route=route)


def _obstacles(entries: Any) -> tuple[tuple, tuple]:
    """Return (polygons, circles) from the scenario's ``obstacles`` list (errors name it)."""
    if not isinstance(entries, list):
        raise ValueError('obstacles must be a list of {polygon: ...} or {circle: ...}')
    polygons, circles = [], []
    for i, entry in enumerate(entries):
        what = f'obstacles[{i}]'
        if not isinstance(entry, dict) or len(entry) != 1 or \
                next(iter(entry)) not in ('polygon', 'circle'):
            raise ValueError(f'{what} must be {{polygon: [[x, y], ...]}} or '
                             f'{{circle: {{center: [x, y], radius: r}}}}, got {entry}')
        if 'polygon' in entry:
            vertices = entry['polygon']
            if not isinstance(vertices, list) or len(vertices) < 2:
                raise ValueError(f'{what}.polygon needs at least two [x, y] vertices')
            polygons.append(tuple(_pair(v, f'{what}.polygon[{k}]')
                                  for k, v in enumerate(vertices)))
            continue
        circle = entry['circle']
        try:
            center = _pair(circle['center'], f'{what}.circle.center')
            radius = float(circle['radius'])
        except (KeyError, TypeError) as err:
            raise ValueError(f'{what}.circle needs center and radius: {err}') from None
        except ValueError as err:       # a radius that is not a number (or a bad center)
            raise ValueError(f'{what}.circle: {err}') from None
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f'{what}.circle.radius must be > 0 m, got {circle["radius"]}')
        circles.append((center[0], center[1], radius))
    return tuple(polygons), tuple(circles)


def load_scenario_file(path: str | Path) -> Scenario:
    """Read a scenario YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ValueError(f'scenario file not found: {path}') from None
    except yaml.YAMLError as err:
        raise ValueError(f'scenario file {path} is not valid YAML: {err}') from None
    return scenario_from_dict(data, name=path.stem)


def parse_scenario(spec: str) -> Scenario:
    """'head-on:K' (K in 0..198) or a path to a scenario file."""
    if spec.startswith('head-on:'):
        try:
            index = int(spec.split(':', 1)[1])
        except ValueError:
            raise ValueError(f'bad scenario {spec!r}: use head-on:K with K in 0..198') from None
        return head_on(index)
    return load_scenario_file(spec)
