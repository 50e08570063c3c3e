"""Closed-loop head-on episodes in process: the paper's qualitative claims hold."""

from legible_nav import dynamics
from legible_nav.metrics import episode_metrics, intent_reveal_time
from legible_nav.policies import make_robot_policy
from legible_nav.scenarios import head_on
from legible_nav.simulation import run_episode
import numpy as np
import pytest


RUNS = [0, 3, 10, 25, 60, 99, 100, 140, 175, 198]     # both rotation signs, small and large


@pytest.fixture(scope='module')
def ours_vs_ibr():
    policy = make_robot_policy('ours')
    return [episode_metrics(run_episode(head_on(i), policy, 'ibr', seed=i, method='ours'))
            for i in RUNS]


def test_ours_never_comes_closer_than_095m(ours_vs_ibr):
    assert min(m['min_dist'] for m in ours_vs_ibr) >= 0.95


def test_both_agents_make_progress_within_5s(ours_vs_ibr):
    for m in ours_vs_ibr:
        assert m['robot']['d2g'] <= 4.0
        assert m['human']['d2g'] <= 4.0


def test_avoidance_is_shared_robot_and_human_pi_within_factor_15(ours_vs_ibr):
    for m in ours_vs_ibr:
        pr, ph = m['robot']['pi'], m['human']['pi']
        assert max(pr, ph) <= 1.5 * min(pr, ph), (m['scenario'], pr, ph)


def test_every_step_planned_without_fallback(ours_vs_ibr):
    assert all(m['fallback_steps'] == 0 for m in ours_vs_ibr)


def heading_profile(markup: float) -> tuple[float, float]:
    """(intent-reveal time, time of peak |dtheta/dt|) in the paper's markup study set-up."""
    policy = make_robot_policy('ours', {'ego.markup': markup,
                                        'ego.control_weights': [20.0, 20.0]})
    result = run_episode(head_on(0), policy, 'ibr', seed=4, method='ours')
    states = result.robot_states[1:]        # relative to the heading at 0.1 s (Fig. 5a)
    reveal = intent_reveal_time(states, result.dt)
    assert reveal is not None
    rate = np.abs(np.diff(result.robot_states[:, 2])) / result.dt
    return reveal, float(np.argmax(rate) * result.dt)


def test_higher_markup_turns_earlier():
    reveal_hi, peak_hi = heading_profile(1.1)
    reveal_lo, peak_lo = heading_profile(0.9)
    assert reveal_hi < reveal_lo
    assert peak_hi < peak_lo


def test_same_seed_same_episode():
    policy = make_robot_policy('ours')
    a = run_episode(head_on(5), policy, 'ibr', seed=7)
    b = run_episode(head_on(5), policy, 'ibr', seed=7)
    assert np.array_equal(a.robot_states, b.robot_states)
    assert np.array_equal(a.human_states, b.human_states)
    c = run_episode(head_on(5), policy, 'ibr', seed=8)
    assert not np.array_equal(a.human_states, c.human_states)


def test_episode_states_follow_the_exact_dynamics():
    result = run_episode(head_on(2), make_robot_policy('ours'), 'ibr', seed=1)
    again = dynamics.step(result.robot_states[:-1], result.robot_controls, result.dt)
    assert np.max(np.abs(again - result.robot_states[1:])) < 1e-12
