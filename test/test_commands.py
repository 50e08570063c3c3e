"""The planner node's last check of a command (nodes/commands.py), without ROS."""

import dataclasses
import math

from hypothesis import given, settings
from hypothesis import strategies as st
from legible_nav.core.params import Limits, method_preset
from legible_nav.nodes.commands import braking_command, command_within_limits
import numpy as np
import pytest


PARAMS = method_preset('ours')         # limits: v in [0, 1.5], |omega| <= 1, accel 1.5
MOVING = np.array([3.0, -2.0, 0.4, 1.0])
NAN = float('nan')
INF = float('inf')


def with_limits(**limits) -> object:
    return dataclasses.replace(PARAMS, limits=Limits(**limits))


def test_a_command_within_the_limits_is_published_as_it_is():
    command = command_within_limits(1.2, -0.7, MOVING, PARAMS)
    assert (command.v, command.omega) == (1.2, -0.7)
    assert command.limited == '' and not command.capped and not command.changed


@pytest.mark.parametrize('v, omega, expected, why', [
    (1.7, 0.2, (1.5, 0.2), 'v 1.7 m/s outside [0, 1.5]'),
    (-0.3, 0.2, (0.0, 0.2), 'v -0.3 m/s outside [0, 1.5]'),
    (1.0, 1.2, (1.0, 1.0), 'omega 1.2 rad/s outside +-1'),
    (1.0, -3.0, (1.0, -1.0), 'omega -3 rad/s outside +-1'),
    (59.85, 0.0, (1.5, 0.0), 'v 59.85 m/s outside [0, 1.5]'),
])
def test_a_command_outside_the_limits_is_brought_within_them_saying_why(
        v, omega, expected, why):
    command = command_within_limits(v, omega, MOVING, PARAMS)
    assert (command.v, command.omega) == expected
    assert command.limited == why and command.changed and not command.capped


@pytest.mark.parametrize('v, omega', [(NAN, 0.3), (0.5, NAN), (INF, 0.0), (0.5, -INF),
                                      (NAN, NAN)])
def test_a_command_that_is_not_finite_becomes_braking_within_the_limits(v, omega):
    command = command_within_limits(v, omega, MOVING, PARAMS)
    # from 1.0 m/s at accel_max 1.5 for dt 0.1: 0.85 m/s, straight on
    assert (command.v, command.omega) == braking_command(MOVING, PARAMS) == (0.85, 0.0)
    assert command.limited.startswith('not finite') and command.limited.endswith('braking')


def test_braking_from_a_speed_beyond_the_limits_is_brought_within_them_too():
    too_fast = np.array([0.0, 0.0, 0.0, 60.0])
    command = command_within_limits(NAN, 0.0, too_fast, PARAMS)
    assert (command.v, command.omega) == (1.5, 0.0)
    assert command.limited == 'not finite (v nan, omega 0.0): braking; v 59.85 m/s outside ' \
        '[0, 1.5]'
    reversing = np.array([0.0, 0.0, 0.0, -60.0])
    assert command_within_limits(NAN, 0.0, reversing, PARAMS).v == 0.0


def test_without_a_speed_to_brake_from_a_command_that_is_not_finite_is_rest():
    unknown = np.array([0.0, 0.0, 0.0, NAN])
    assert command_within_limits(NAN, 0.0, unknown, PARAMS).v == 0.0
    assert command_within_limits(NAN, 0.0, unknown, with_limits(v_min=0.2)).v == 0.2


def test_a_careful_period_caps_the_speed_both_ways_and_says_so():
    capped = command_within_limits(1.2, 0.4, MOVING, PARAMS, careful_speed=0.5)
    assert (capped.v, capped.omega) == (0.5, 0.4) and capped.capped and capped.limited == ''
    slow = command_within_limits(0.3, 0.4, MOVING, PARAMS, careful_speed=0.5)
    assert slow.v == 0.3 and not slow.changed
    reverse = command_within_limits(-1.0, 0.0, MOVING, with_limits(v_min=-1.5),
                                    careful_speed=0.5)
    assert reverse.v == -0.5 and reverse.capped


def test_the_limits_come_before_the_careful_cap():
    fast_only = with_limits(v_min=0.8)
    command = command_within_limits(1.2, 0.0, MOVING, fast_only, careful_speed=0.5)
    assert command.v == 0.8 and command.capped
    over = command_within_limits(2.0, 0.0, MOVING, PARAMS, careful_speed=0.5)
    assert over.v == 0.5 and over.capped and over.limited == 'v 2 m/s outside [0, 1.5]'


any_float = st.floats(allow_nan=True, allow_infinity=True)
speeds = st.floats(-60.0, 60.0, allow_nan=False)


@settings(max_examples=300, derandomize=True, deadline=None, database=None)
@given(v=any_float, omega=any_float, robot_speed=speeds,
       v_min=st.floats(-5.0, 5.0), v_span=st.floats(0.01, 5.0), omega_max=st.floats(0.01, 10.0),
       careful_speed=st.one_of(st.none(), st.floats(0.0, 10.0)))
def test_every_command_is_finite_and_within_the_limits_and_the_careful_cap(
        v, omega, robot_speed, v_min, v_span, omega_max, careful_speed):
    params = with_limits(v_min=v_min, v_max=v_min + v_span, omega_max=omega_max)
    lim = params.limits
    command = command_within_limits(v, omega, np.array([0.0, 0.0, 0.0, robot_speed]), params,
                                    careful_speed)
    assert math.isfinite(command.v) and math.isfinite(command.omega)
    assert lim.v_min <= command.v <= lim.v_max and abs(command.omega) <= lim.omega_max
    if careful_speed is not None:
        assert abs(command.v) <= careful_speed or command.v in (lim.v_min, lim.v_max)
    unchanged = (command.v, command.omega) == (v, omega)
    assert command.changed != unchanged
