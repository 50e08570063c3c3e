"""
The simulator node's settings and their checks, without ROS.

The node (``nodes/simulator.py``) declares its parameters and hands their values here: the
scenario's start and goal overrides, the episode's end, each human's model and topic id are
checked without a node or DDS. Every error is a ValueError naming the parameter, the message
the node ends with at start-up.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Sequence

from legible_nav.core.params import Limits
from legible_nav.sim.humans import HUMAN_MODELS
from legible_nav.sim.scenarios import AgentSpec, Scenario
from legible_nav.sim.world import TELEOP
import numpy as np


MODES = ('lockstep', 'realtime')


@dataclass(frozen=True)
class SimulatorSettings:
    """Every parameter of the simulator node, checked (built by ``declare_settings``)."""

    mode: str                      # one of MODES
    scenario: Scenario             # with the overrides, duration and goal tolerance applied
    never_end: bool                # parameter duration = 0: the episode never ends
    dt: float
    models: tuple[str, ...]        # each human's model, or TELEOP
    seed: int
    noise: float
    limits: Limits
    human_ids: tuple[str, ...]     # each human's topic prefix
    cmd_vel_stamped: bool
    frame_id: str
    robot_frame: str
    cmd_timeout: float
    lockstep_timeout: float
    wait_for_subscribers: int
    wait_for_topics: tuple[str, ...]     # resolved names
    start_delay: float
    exit_when_done: bool
    metrics_file: str
    method_label: str
    diagnostics_timeout: float
    publish_clock: bool = False    # realtime: publish /clock (lockstep always does)

    @property
    def peripheral_ids(self) -> list[str]:
        """Return the topic prefix of each of the scenario's peripheral agents."""
        return [f'peripheral_{i}' for i in range(len(self.scenario.peripheral))]


def overridden_agents(scenario: Scenario, robot_start: Sequence[float] | None,
                      robot_goal: Sequence[float] | None,
                      human_starts: Sequence[float] | None,
                      human_goals: Sequence[float] | None,
                      ) -> tuple[AgentSpec, tuple[AgentSpec, ...]]:
    """
    Return the scenario's robot and humans with the starts and goals given instead.

    A human start takes 4 numbers [x, y, theta, v], a goal 2 or 3 (with heading), the
    humans' one after the other; what is not given (None or empty, the parameters'
    default) stays the scenario's.
    """
    robot_start, robot_goal, human_starts, human_goals = (
        None if values is None or len(values) == 0 else values
        for values in (robot_start, robot_goal, human_starts, human_goals))
    robot = scenario.robot
    if robot_start is not None or robot_goal is not None:
        start = list(robot_start) if robot_start is not None else list(robot.start)
        goal = list(robot_goal) if robot_goal is not None else list(robot.goal)
        try:
            robot = AgentSpec.make(start, goal)
        except ValueError as err:
            raise ValueError(f'parameters robot_start / robot_goal: {err}') from None
    humans = scenario.humans
    if human_starts is not None or human_goals is not None:
        starts = np.asarray(human_starts if human_starts is not None
                            else [v for h in humans for v in h.start], float)
        if starts.size == 0 or starts.size % 4:
            raise ValueError(f'parameter human_starts takes 4 numbers per human, got '
                             f'{starts.size}')
        n_h = starts.size // 4
        goals = np.asarray(human_goals if human_goals is not None
                           else [v for h in humans for v in h.goal], float)
        if goals.size not in (2 * n_h, 3 * n_h):
            raise ValueError(f'parameter human_goals takes 2 or 3 numbers for each of the '
                             f'{n_h} humans, got {goals.size}')
        goals = goals.reshape(n_h, -1)
        try:
            humans = tuple(AgentSpec.make(s, g) for s, g in zip(starts.reshape(n_h, 4), goals))
        except ValueError as err:
            raise ValueError(f'parameters human_starts / human_goals: {err}') from None
    return robot, humans


def episode_scenario(scenario: Scenario, robot: AgentSpec, humans: tuple[AgentSpec, ...],
                     duration: float, goal_tolerance: float) -> tuple[Scenario, bool]:
    """
    Return the scenario to run and whether it never ends (duration 0).

    A positive duration and a non-negative goal tolerance replace the scenario's; a negative
    one keeps it.
    """
    changes: dict[str, Any] = {'robot': robot, 'humans': humans}
    if duration > 0:
        changes['duration'] = duration
    if goal_tolerance >= 0:
        changes['goal_tolerance'] = goal_tolerance
    return dataclasses.replace(scenario, **changes), duration == 0


def human_models(human_mode: str, n_humans: int) -> tuple[str, ...]:
    """Return each human's model of parameter human_mode: one for all, or a list of them."""
    models = [m.strip() for m in human_mode.split(',')]
    if len(models) == 1:
        models = models * n_humans
    for m in models:
        if m != TELEOP and m not in HUMAN_MODELS:
            raise ValueError(f'parameter human_mode = {human_mode!r}: unknown mode {m!r}; '
                             f'choose {TELEOP} or one of {list(HUMAN_MODELS)}')
    if len(models) != n_humans:
        raise ValueError(f'parameter human_mode = {human_mode!r} lists {len(models)} '
                         f'modes for {n_humans} humans')
    return tuple(models)


def human_topic_ids(ids: Sequence[str] | None, n_humans: int) -> tuple[str, ...]:
    """Return the humans' topic prefixes: ids, else 'human' for one, human_0, ... for more."""
    human_ids = list(ids) if ids else (['human'] if n_humans == 1 else
                                       [f'human_{i}' for i in range(n_humans)])
    if len(human_ids) != n_humans:
        raise ValueError(f'parameter humans lists {len(human_ids)} ids for the '
                         f'{n_humans} humans of the scenario')
    return tuple(human_ids)
