"""
The safety layer beyond the paper (legible_nav/core/safety.py).

Off by default; re-solves the robot's plan when it comes too close to a constant-velocity
human; keeps >= 0.9 m from the unaware human (who never avoids) on the hardest head-on runs;
leaves the episodes against the cooperative human untouched.
"""

import math

from legible_nav.core import dynamics
from legible_nav.core.conditioning import nearer_far_agents
from legible_nav.core.datatypes import Observation
from legible_nav.core.params import method_preset, SafetyParams, with_overrides
from legible_nav.core.planner import Planner
from legible_nav.core.prediction import constant_velocity_positions
from legible_nav.core.safety import braking_controls, clearance, SafetyLayer
from legible_nav.core.scp import Trajectory
from legible_nav.evaluation.metrics import episode_metrics
from legible_nav.sim.policies import make_robot_policy
from legible_nav.sim.scenarios import head_on
from legible_nav.sim.world import run_episode
import numpy as np
import pytest


N, DT = 25, 0.1
# The head-on runs that come closest to the unaware human without the layer (MinDist
# 0.895-0.898, rotations |k| = 94..99; docs/reliability.md), and run 0 (k = 0).
HARD_RUNS = [100, 99, 98, 94, 101, 0]


def with_safety(method='ours', **safety):
    overrides = {'safety.enabled': True}
    overrides.update({f'safety.{k}': v for k, v in safety.items()})
    return with_overrides(method_preset(method), overrides)


def test_safety_is_off_in_every_preset_and_says_nothing():
    for method in ('ours', 'oc', 'vibr'):
        assert method_preset(method).safety.enabled is False
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 0.8], robot_goal=[10.0, 0.0],
                      human_states=[[2.0, 0.0, math.pi, 0.8]], human_goals=[[-6.0, 0.0]])
    result = Planner(method_preset('ours')).plan(obs)
    assert result.diagnostics.safety == ''
    assert 'safety' not in result.diagnostics.message


@pytest.mark.parametrize('field,value', [('trigger_radius', 0.0), ('radius', -1.0),
                                         ('check_time', 0.0), ('slack_weight', 0.0),
                                         ('iterations', 0), ('brake_radius', 2.0),
                                         ('enabled', 'yes')])
def test_bad_safety_parameters_are_refused_with_their_name(field, value):
    with pytest.raises(ValueError, match=field):
        SafetyParams(**{field: value})
    with pytest.raises(ValueError, match=field):
        with_overrides(method_preset('ours'), {f'safety.{field}': value})


def straight(x0, controls=None):
    controls = np.zeros((N, 2)) if controls is None else controls
    return Trajectory(dynamics.rollout(np.asarray(x0, float), controls, DT), controls)


def test_a_plan_clear_of_the_predictions_is_returned_untouched():
    params = with_safety()
    layer = SafetyLayer(params)
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    plan = straight(x0)
    humans = np.array([[5.0, 3.0, math.pi, 1.0]])        # passes 3 m to the side
    out, report = layer.apply(x0, np.array([10.0, 0.0, 0.0]), plan, humans,
                              [straight(humans[0]).states], np.zeros((0, N + 1, 2)),
                              np.zeros((0, 3)))
    assert out is plan
    assert report.action == 'clear' and report.clearance_before > 2.9


@pytest.mark.parametrize('method', ['ours', 'oc', 'vibr'])
def test_a_plan_through_a_constant_velocity_human_is_resolved_to_clear_it(method):
    params = with_safety(method)
    layer = SafetyLayer(params)
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    plan = straight(x0)
    humans = np.array([[2.2, 0.1, math.pi, 1.0]])         # walks straight at the robot
    # The model believed the human would step aside: its plan passes 1.5 m to the left.
    believed = straight(humans[0]).states.copy()
    believed[:, 1] += 1.5
    out, report = layer.apply(x0, np.array([10.0, 0.0, 0.0]), plan, humans, [believed],
                              np.zeros((0, N + 1, 2)), np.zeros((0, 3)))
    assert report.action in ('replanned', 'brake')
    assert report.clearance_before < 0.3
    assert report.clearance_after > report.clearance_before + 0.4
    cv = constant_velocity_positions(humans, N, DT)
    steps = int(round(params.safety.check_time / DT))
    assert clearance(out.states[:, :2], cv, steps) == pytest.approx(report.clearance_after)
    assert np.all(np.abs(out.controls) <= [1.0, 1.5 + 1e-5])


def test_braking_profile_comes_to_rest_and_never_reverses():
    params = method_preset('ours')
    for v0 in (1.5, 0.73, 0.05, 0.0, -0.4):
        controls = braking_controls(np.array([0.0, 0.0, 0.0, v0]), params, np.full(N, 3.0))
        speeds = v0 + np.cumsum(controls[:, 1]) * DT
        assert np.all(np.abs(controls[:, 1]) <= 1.5) and np.all(controls[:, 0] == 1.0)
        assert speeds[-1] == pytest.approx(0.0, abs=1e-12)
        assert np.all(speeds * np.sign(v0 or 1.0) >= -1e-12)


def test_far_agents_move_nearer_along_the_same_line_only_when_far():
    own = np.zeros((N + 1, 2))
    others = np.stack([np.tile([3.0, 4.0], (N + 1, 1)), np.tile([600.0, -800.0], (N + 1, 1))])
    out = nearer_far_agents(others, own, 50.0)
    assert np.allclose(out[0], others[0])
    assert np.allclose(out[1], [30.0, -40.0])
    near_only = others[:1]
    assert nearer_far_agents(near_only, own, 50.0) is near_only


def episode_with_actions(run, human, safety):
    """run_episode, also recording what the safety layer did each step."""
    planner = make_robot_policy('ours', {'safety.enabled': safety})
    actions = []

    class Recording:
        def reset(self):
            planner.reset()

        def plan(self, obs):
            result = planner.plan(obs)
            actions.append(result.diagnostics.safety)
            return result
    result = run_episode(head_on(run), Recording(), human, seed=run, method='ours')
    return episode_metrics(result), actions


@pytest.mark.slow
def test_safety_keeps_09m_from_the_unaware_human_on_the_hardest_head_on_runs():
    without = {run: episode_with_actions(run, 'unaware', False)[0]['min_dist']
               for run in HARD_RUNS[:2]}
    assert min(without.values()) < 0.92      # the paper's budget alone: 0.895, 0.896
    for run in HARD_RUNS:
        metrics, actions = episode_with_actions(run, 'unaware', True)
        assert metrics['min_dist'] >= 0.9, (run, metrics['min_dist'])
        if run in without:
            assert metrics['min_dist'] >= without[run] + 0.03
        assert 'replanned' in actions
        assert metrics['fallback_steps'] == 0
        assert metrics['robot']['d2g'] <= 4.0           # still makes progress


@pytest.mark.slow
def test_safety_never_acts_against_the_cooperative_human():
    """Every step clear: the executed plans are IBR's, so the episode is the paper's own."""
    for run in (99, 150):
        metrics, actions = episode_with_actions(run, 'ibr', True)
        assert set(actions) == {'clear'}, run
        assert metrics['min_dist'] >= 0.95
