"""Parameters: presets as in the paper, validation names the parameter and its range."""

from legible_nav.core.params import (AgentCost, human_preset, Limits, method_preset, PlannerParams,
                                     with_overrides)
import pytest


def test_method_presets_follow_the_paper():
    ours, oc, vibr = (method_preset(m) for m in ('ours', 'oc', 'vibr'))
    assert (ours.ibr_rounds, ours.ego.markup, ours.ego.budget, ours.ego.slack_weight,
            ours.ego.trust_weight) == (3, 1.05, 0.2, 150.0, 5.0)
    assert (oc.ibr_rounds, oc.ego.follower_iterations, oc.ego.markup, oc.ego.budget,
            oc.ego.slack_weight, oc.respond) == (1, 5, 1.0, None, 1000.0, False)
    assert (vibr.ibr_rounds, vibr.ego.markup, vibr.ego.budget, vibr.ego.slack_weight) == \
        (3, 1.0, None, 1000.0)
    assert ours.other == ours.ego          # the robot models humans with its own parameters


def test_human_presets_follow_the_paper():
    ibr = human_preset('ibr')
    assert ibr.ego.control_weights == (1.0, 0.3) and ibr.other.control_weights == (1.0, 0.0)
    lc = human_preset('less_cooperative')
    assert (lc.ego.control_weights, lc.ego.markup, lc.ego.slack_weight, lc.ego.budget,
            lc.ego.collision_radius) == ((7.0, 0.3), 0.9, 50.0, 0.1, 0.75)
    assert human_preset('unaware').ego.slack_weight == 0.0


@pytest.mark.parametrize('make,name', [
    (lambda: AgentCost(markup=3.0), 'markup'),
    (lambda: AgentCost(slack_discount=0.0), 'slack_discount'),
    (lambda: AgentCost(budget=-1.0), 'budget'),
    (lambda: AgentCost(control_weights=(1.0, float('nan'))), 'control_weights'),
    (lambda: Limits(v_max=-1.0), 'v_max'),
    (lambda: PlannerParams(dt=0.0), 'dt'),
    (lambda: PlannerParams(horizon=1), 'horizon'),
    (lambda: PlannerParams(ibr_rounds=0), 'ibr_rounds'),
])
def test_invalid_values_name_the_parameter_and_range(make, name):
    with pytest.raises(ValueError, match=f'parameter {name}.*allowed range'):
        make()


def test_overrides_by_dotted_key():
    p = with_overrides(method_preset('ours'), {'ego.markup': 1.1, 'ibr_rounds': 2,
                                               'ego.budget': -1, 'solver.eps_abs': 1e-4})
    assert p.ego.markup == 1.1 and p.ibr_rounds == 2 and p.ego.budget is None
    assert p.solver.eps_abs == 1e-4
    with pytest.raises(ValueError, match='unknown method'):
        method_preset('fast')


@pytest.mark.parametrize('key', ['nope', 'ego.typo', 'typo.markup', 'solver.eps.abs'])
def test_unknown_override_is_named_by_its_whole_quoted_dotted_key(key):
    with pytest.raises(ValueError) as err:
        with_overrides(method_preset('ours'), {key: 1})
    assert str(err.value) == f"unknown planner parameter '{key}'"
