"""
The benchmark's problems: recorded closed-loop observations and the scaling cases.

Each episode of ``problem_set`` is run once closed loop (robot: this package) and its robot
observations kept (``record_episode``), so every planner later replays exactly the closed
loop's sequence of problems. The scaling cases (``scaling_cases``) are closed-loop episodes
of this package alone among more humans, more peripheral agents and longer horizons.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
from typing import Callable, Iterator, Sequence

from legible_nav.core.datatypes import Observation, PlanResult
from legible_nav.core.params import (method_preset, node_core_defaults, PlannerParams,
                                     robot_facing, with_overrides)
from legible_nav.core.planner import Planner
from legible_nav.sim.data_files import config_path
from legible_nav.sim.scenarios import AgentSpec, head_on, load_scenario_file, Scenario
from legible_nav.sim.world import run_episode
import numpy as np


# Seeded problem set. Head-on runs: both rotation signs, small and large angles.
HEAD_ON_RUNS = (0, 25, 60, 100, 140, 175)
QUICK_HEAD_ON_RUNS = (25, 140)
QUICK_STEPS = 12                   # steps per episode with --quick
SCALING_HUMANS = (1, 2, 4)
SCALING_PERIPHERAL = (0, 4, 16)
SCALING_HORIZONS = (25, 50)
SCALING_STEPS = 30                 # closed-loop steps per scaling case
QUICK_SCALING_STEPS = 3
# Crowd cases (``bench --crowd``): a circle crossing of this many modelled people, among
# this many peripheral agents, at the first horizon; the quick set keeps the first two.
CROWD_HUMANS = (1, 2, 4, 8, 12, 16)
QUICK_CROWD_HUMANS = (1, 8)
CROWD_PERIPHERAL = (0, 20)
# The crowd targets' own cases: 20 people of whom 6 modelled (also among the paper's
# settings), and the cases timed as the planner node plans (safety on, its deadline), whose
# rows also say in how many steps the deadline cut IBR short.
CROWD_MIXED = ((6, 14),)
CROWD_NODE_CASES = ((6, 14), (12, 0))
QUICK_CROWD_NODE_CASES = ((6, 14),)
CROWD_RADIUS = 6.0                 # m: the people's circle round the middle of the robot's way


@dataclass
class Episode:
    """The recorded observations of one closed-loop episode."""

    name: str
    observations: list[Observation] = field(default_factory=list)


class _ObservationRecorder:
    """A robot policy that plans with ``inner`` and keeps a copy of every observation."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.observations: list[Observation] = []

    def reset(self) -> None:
        self.inner.reset()
        self.observations = []

    def plan(self, obs: Observation) -> PlanResult:
        self.observations.append(dataclasses.replace(
            obs, robot_state=obs.robot_state.copy(), robot_goal=obs.robot_goal.copy(),
            human_states=obs.human_states.copy(),
            human_goals=None if obs.human_goals is None else obs.human_goals.copy(),
            peripheral_states=obs.peripheral_states.copy()))
        return self.inner.plan(obs)


def record_episode(scenario: Scenario, human_model: str, seed: int,
                   steps: int | None = None, params: PlannerParams | None = None) -> Episode:
    """Run a closed-loop episode (robot: this package) and keep the robot's observations."""
    if steps is not None:
        scenario = dataclasses.replace(scenario, duration=steps * 0.1)
    recorder = _ObservationRecorder(Planner(params or method_preset('ours')))
    run_episode(scenario, recorder, human_model, seed=seed, method='ours')
    return Episode(scenario.name, recorder.observations)


# Scenario files with more humans are crowds, not replayed by the problem set.
MOST_HUMANS = 3


def problem_set(quick: bool, seed: int) -> list[tuple[Scenario, str, int, int | None]]:
    """(scenario, human model, seed, steps) of every episode to record."""
    runs = QUICK_HEAD_ON_RUNS if quick else HEAD_ON_RUNS
    steps = QUICK_STEPS if quick else None
    cases = [(head_on(i), 'ibr', seed + i, steps) for i in runs]
    # the scenario files bring new problem shapes, which the reference compiles anew
    # (docs/performance.md): left out of the quick set
    files = [] if quick else sorted(config_path('scenarios').glob('*.yaml'))
    for k, path in enumerate(files):
        scenario = load_scenario_file(path)
        if scenario.polygons or scenario.circles:
            continue     # the reference takes straight walls only: timed in obstacle cases
        if len(scenario.humans) > MOST_HUMANS:
            continue     # a crowd: every human an IBR agent of the reference is out of reach
        cases.append((scenario, 'ibr', seed + 1000 + k, None))
    return cases


def crowd_scenario(humans: int, peripheral: int, seed: int) -> Scenario:
    """
    Build a crowd case: a circle crossing of ``humans`` people across the robot's way.

    The people stand evenly on a CROWD_RADIUS circle round (5, 0), half a spacing off the
    robot's line, each walking at 1 m/s through the centre to the opposite point; the robot
    goes from (0, 0) to (10, 0) through the middle; ``peripheral`` agents as in the scaling
    cases.
    """
    centre = np.array([5.0, 0.0])
    people = []
    for k in range(humans):
        angle = 2.0 * math.pi * (k + 0.5) / humans
        start = centre + CROWD_RADIUS * np.array([math.cos(angle), math.sin(angle)])
        people.append(AgentSpec.make([start[0], start[1], angle + math.pi, 1.0],
                                     list(2.0 * centre - start)))
    base = scaling_scenario(0, peripheral, seed)
    return dataclasses.replace(base, name=f'crowd h{humans} p{peripheral}',
                               humans=tuple(people))


def scaling_scenario(humans: int, peripheral: int, seed: int) -> Scenario:
    """
    Build a scaling case: the robot among walking humans and peripheral agents.

    Robot from (0, 0) to (10, 0) among ``humans`` walking across its path and ``peripheral``
    agents at seeded places and headings, all already moving.
    """
    rng = np.random.default_rng(seed)
    layouts = [((10.0, 0.2, math.pi, 1.0), (0.0, 0.2)),          # head-on
               ((6.0, -5.0, math.pi / 2, 1.0), (6.0, 5.0)),      # crossing from the right
               ((4.0, 5.0, -math.pi / 2, 1.0), (4.0, -5.0)),     # crossing from the left
               ((9.0, 3.0, -2.6, 1.0), (1.0, -2.0))]             # diagonal
    specs = tuple(AgentSpec.make(s, g) for s, g in layouts[:humans])
    periph = []
    while len(periph) < peripheral:
        p = rng.uniform([-2.0, -7.0], [12.0, 7.0])
        if np.hypot(*p) < 2.5:
            continue        # not on top of the robot's start
        periph.append(AgentSpec.make([p[0], p[1], rng.uniform(-math.pi, math.pi),
                                      rng.uniform(0.3, 1.2)]))
    return Scenario(name=f'scaling h{humans} p{peripheral}',
                    robot=AgentSpec.make([0.0, 0.0, 0.0, 0.5], [10.0, 0.0]),
                    humans=specs, peripheral=tuple(periph), duration=5.0)


def scaling_cases(quick: bool, seed: int
                  ) -> Iterator[tuple[int, int, int, PlannerParams, Scenario]]:
    """
    Yield (humans, peripheral, horizon, params, scenario) of every scaling case.

    Each scenario lasts one step more than the steps measured: the first step sets up every
    QP (a one-off per episode), not a typical step.
    """
    steps = QUICK_SCALING_STEPS if quick else SCALING_STEPS
    for horizon in SCALING_HORIZONS:
        params = with_overrides(method_preset('ours'), {'horizon': horizon})
        for n_h in SCALING_HUMANS:
            for n_p in SCALING_PERIPHERAL:
                scenario = dataclasses.replace(scaling_scenario(n_h, n_p, seed),
                                               duration=(steps + 1) * params.dt)
                yield n_h, n_p, horizon, params, scenario


CaseIterator = Iterator[tuple[int, int, int, PlannerParams, Scenario]]


def horizon_cases(horizons: Sequence[int], max_planning_ms: float = 0.0
                  ) -> Callable[[bool, int], CaseIterator]:
    """
    Return the cases of the planning time against the horizon, as the planner node plans.

    The node's core defaults (ours with the safety behaviour on) with its deadline
    ``max_planning_ms`` (0: none), the horizon each of ``horizons``, one human head-on.
    """
    def cases(quick: bool, seed: int
              ) -> Iterator[tuple[int, int, int, PlannerParams, Scenario]]:
        steps = QUICK_SCALING_STEPS if quick else SCALING_STEPS
        for horizon in horizons:
            params = with_overrides(robot_facing(method_preset('ours')),
                                    {'horizon': horizon, 'max_planning_ms': max_planning_ms})
            scenario = dataclasses.replace(scaling_scenario(1, 0, seed),
                                           duration=(steps + 1) * params.dt)
            yield 1, 0, horizon, params, scenario
    return cases


def crowd_cases(quick: bool, seed: int
                ) -> Iterator[tuple[int, int, int, PlannerParams, Scenario]]:
    """
    Yield (humans, peripheral, horizon, params, scenario) of every crowd case.

    ``ours`` (the paper's settings, no deadline) for every count of modelled and peripheral
    people, then the node's cases with the planner node's core defaults
    (``node_core_defaults``: ``robot_facing`` and its deadline).
    """
    steps = QUICK_SCALING_STEPS if quick else SCALING_STEPS
    paper = method_preset('ours')
    node = node_core_defaults('ours')
    counts = [(n_h, n_p) for n_h in (QUICK_CROWD_HUMANS if quick else CROWD_HUMANS)
              for n_p in CROWD_PERIPHERAL]
    cases = [(paper, n_h, n_p) for n_h, n_p in counts + ([] if quick else list(CROWD_MIXED))]
    cases += [(node, n_h, n_p)
              for n_h, n_p in (QUICK_CROWD_NODE_CASES if quick else CROWD_NODE_CASES)]
    for params, n_h, n_p in cases:
        scenario = dataclasses.replace(crowd_scenario(n_h, n_p, seed),
                                       duration=(steps + 1) * params.dt)
        yield n_h, n_p, params.horizon, params, scenario
