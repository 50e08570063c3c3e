"""
People who do not make room, in process: the scenario files config/scenarios/person_*.yaml.

With the robot-facing planner (``ours_safe``) against a person who never avoids (the
``unaware`` model, or ``constant_velocity``): the closest approach, the commands within the
limits, the command guard's promise step by step, and progress where there is room. The
paper's ``ours`` is run on the first case to show what the safety behaviour changes.
"""

import functools
from pathlib import Path

from legible_nav.core.params import method_preset
from legible_nav.sim.policies import make_robot_policy
from legible_nav.sim.scenarios import load_scenario_file
from legible_nav.sim.world import run_episode
import numpy as np
import pytest


SCENARIOS = Path(__file__).resolve().parents[1] / 'config' / 'scenarios'
LIMITS = method_preset('ours_safe').limits
STOP_RADIUS = method_preset('ours_safe').safety.stop_radius
DT = 0.1

# scenario, human model, closest approach wanted (m), time to the goal wanted (s; None: no
# way to it)
CASES = [
    ('person_standing', 'unaware', 0.9, 15.0),
    ('person_standing', 'constant_velocity', 0.9, 15.0),
    ('person_backing_away', 'unaware', 0.9, 15.0),
    ('person_pursuing', 'unaware', 0.9, 15.0),
    ('person_at_0.6m', 'unaware', 0.6, 15.0),
    ('person_at_0.1m', 'unaware', 0.1, 15.0),
    ('person_on_goal', 'unaware', 0.9, None),
]


@functools.lru_cache(maxsize=None)
def episode(name, human, method='ours_safe'):
    """Return a scenario file's closed-loop result; cached, both tests of a case read it."""
    scenario = load_scenario_file(SCENARIOS / f'{name}.yaml')
    return run_episode(scenario, make_robot_policy(method), human, seed=0, method=method)


def distances(result):
    """(T+1,) distance from the robot to the person at every state."""
    gap = result.robot_states[:, :2] - result.human_states[0, :, :2]
    return np.hypot(gap[:, 0], gap[:, 1])


def time_to_goal(result, within=0.3):
    gap = result.robot_states[:, :2] - result.robot_goal[:2]
    reached = np.flatnonzero(np.hypot(gap[:, 0], gap[:, 1]) <= within)
    return reached[0] * DT if len(reached) else None


@pytest.mark.parametrize('name,human,closest,arrival', CASES)
def test_the_robot_keeps_its_distance_from_a_person_who_does_not_make_room(
        name, human, closest, arrival):
    result = episode(name, human)
    dist = distances(result)
    assert dist.min() >= closest - 1e-6, (dist.min(), dist.argmin() * DT)
    # every command within the limits (the speeds are the commanded ones, step by step)
    assert np.all(result.robot_states[:, 3] >= LIMITS.v_min - 1e-9)
    assert np.all(result.robot_states[:, 3] <= LIMITS.v_max + 1e-9)
    assert np.all(np.abs(result.robot_controls) <= [LIMITS.omega_max,
                                                    LIMITS.accel_max + 1e-9])
    reached = time_to_goal(result)
    if arrival is None:
        gap = result.robot_states[-1, :2] - result.robot_goal[:2]
        assert 0.9 <= np.hypot(*gap) <= 1.5          # it waits in front of the person
    else:
        assert reached is not None and reached <= arrival, reached


@pytest.mark.parametrize('name,human,closest,arrival', CASES)
def test_within_the_stop_radius_the_robot_only_closes_in_while_braking_at_the_limit(
        name, human, closest, arrival):
    """The guard's promise: no step toward a person within stop_radius but a braking one."""
    result = episode(name, human)
    robot, person = result.robot_states, result.human_states[0]
    for t in range(len(result.robot_controls)):
        # the robot's own part: its next position against where the person is now
        distance = np.hypot(*(person[t, :2] - robot[t, :2]))
        after = np.hypot(*(person[t, :2] - robot[t + 1, :2]))
        if distance < STOP_RADIUS and after < distance - 1e-6:     # (the guard's round-off)
            braking = result.robot_controls[t, 1] <= -LIMITS.accel_max + 1e-9 or \
                robot[t + 1, 3] <= 1e-9
            assert braking, (t, robot[t], person[t], result.robot_controls[t])


def test_the_papers_ours_drives_into_a_person_standing_in_its_path():
    """The case the safety behaviour is for: without it the robot passes through."""
    result = episode('person_standing', 'unaware', method='ours')
    assert distances(result).min() < 0.2
