"""Parameters: presets as in the paper; the one schema, whose checks name parameter and range."""

import dataclasses
import math

from legible_nav.core.params import (AgentCost, check_range, field_spec, human_preset, Limits,
                                     method_preset, none_for_negative, PlannerParams,
                                     SafetyParams, SolverSettings, with_overrides)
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


PARAMS_CLASSES = (PlannerParams, AgentCost, Limits, SolverSettings, SafetyParams)
# Fields whose bound depends on another field: the companion values that let each static
# bound of the schema be reached.
COMPANIONS = {'v_min': {'v_max': 10.0}, 'stop_radius': {'radius': 10.0}}


def bounded_fields():
    """(class, field, spec) of every field with a numeric range."""
    return [(cls, f, field_spec(f)) for cls in PARAMS_CLASSES for f in dataclasses.fields(cls)
            if field_spec(f).has_range]


def value_like(default, x):
    """Return x as the field takes it: for each element of a tuple, an int for an int."""
    if isinstance(default, tuple):
        return tuple(float(x) for _ in default)
    return int(x) if isinstance(default, int) else float(x)


@pytest.mark.parametrize('cls', PARAMS_CLASSES)
def test_every_field_has_a_spec_with_a_description_and_its_default_in_range(cls):
    for f in dataclasses.fields(cls):
        spec = field_spec(f)
        assert spec.doc.strip(), f.name
        default = getattr(cls(), f.name)
        if dataclasses.is_dataclass(default) or isinstance(default, bool):
            assert not spec.has_range, f.name
        else:
            assert spec.has_range, f.name
            spec.check(f.name, default)


@pytest.mark.parametrize('cls, f, spec', bounded_fields(),
                         ids=lambda x: getattr(x, 'name', getattr(x, '__name__', '')))
def test_each_bound_is_refused_exactly_when_the_schema_says_it_is_open(cls, f, spec):
    default = getattr(cls(), f.name)

    def make(x):
        return cls(**{f.name: value_like(default, x), **COMPANIONS.get(f.name, {})})

    for bound, is_open in ((spec.low, spec.low_open), (spec.high, spec.high_open)):
        if is_open:
            with pytest.raises(ValueError, match=rf'parameter {f.name}\b.*allowed range'):
                make(bound)
        else:
            make(bound)
    step = 1 if isinstance(default, int) and not isinstance(default, bool) else 1e-9
    for outside in (spec.low - max(step, abs(spec.low) * 1e-6),
                    spec.high + max(step, abs(spec.high) * 1e-6)):
        with pytest.raises(ValueError, match=rf'parameter {f.name}\b.*allowed range'):
            make(outside)


def test_range_messages_name_the_parameter_with_open_and_closed_ends():
    with pytest.raises(ValueError) as err:
        Limits(omega_max=0.0)
    assert str(err.value) == \
        'parameter omega_max = 0.0 is outside the allowed range (0.0, 10.0]'
    with pytest.raises(ValueError) as err:
        SolverSettings(max_iter=5)
    assert str(err.value) == 'parameter max_iter = 5 is outside the allowed range [10, 1000000]'
    with pytest.raises(ValueError) as err:
        AgentCost(goal_weights=(1.0, -1.0))
    assert str(err.value) == \
        'parameter goal_weights[1] = -1.0 is outside the allowed range [0.0, 1000000.0]'
    with pytest.raises(ValueError) as err:
        check_range('rate', 0.0, 0.0, 100.0, low_open=True, high_open=True, number_format='g')
    assert str(err.value) == 'parameter rate = 0.0 is outside the allowed range (0, 100)'
    check_range('x', math.inf, 0.0, math.inf)          # an unbounded range takes infinity
    with pytest.raises(ValueError):
        check_range('x', math.nan, 0.0, math.inf)


def test_dependent_bounds_are_checked_after_the_ranges():
    with pytest.raises(ValueError, match=r'parameter v_max = 1.0 .* \(2.0, 10.0\]'):
        Limits(v_min=2.0, v_max=1.0)
    with pytest.raises(ValueError, match=r'parameter stop_radius = 0.6 .* \[0.0, 0.5\]'):
        SafetyParams(radius=0.5, stop_radius=0.6)


def test_budget_is_optional_and_a_negative_number_stands_for_none():
    assert AgentCost(budget=None).budget is None
    assert none_for_negative(AgentCost, {'budget': -0.5, 'markup': -1.0}) == \
        {'budget': None, 'markup': -1.0}
    assert none_for_negative(AgentCost, {'budget': 0.0}) == {'budget': 0.0}


def test_a_bound_that_is_another_fields_value_is_named_with_that_value():
    with pytest.raises(ValueError, match=r'v_max = 11.0 is outside the allowed range '
                                         r'\(0.0, 10.0\]'):
        Limits(v_max=11.0)
    with pytest.raises(ValueError, match=r'v_max = 0.5 is outside the allowed range '
                                         r'\(1.0, 10.0\]'):
        Limits(v_min=1.0, v_max=0.5)
    with pytest.raises(ValueError, match=r'stop_radius = -1.0 is outside the allowed range '
                                         r'\[0.0, 1.05\]'):
        SafetyParams(stop_radius=-1.0)
