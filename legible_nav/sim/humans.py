"""
Simulated humans for experiments (docs/algorithm.md §6).

A planning human is the same IBR planner as the robot's, seen from the human's side with its
own parameters (``params.human_preset``) and its own model of the robot; the robot never sees
those. The constant-velocity human keeps its speed and heading. The crowd models are
reactive and cheap, for many people: ``sfm`` the social force model (``baselines.sfm``, with
the static obstacles, a preference for passing others on the right and, for a human in a
group, the pull to its group's centre) and
``orca`` optimal reciprocal collision avoidance (``baselines.orca``). Control noise is added
by the simulation (``world.World``), not here, so every model gets the same noise treatment.
"""

from __future__ import annotations

from typing import Protocol

from legible_nav.baselines.orca import orca_control, ORCAParams
from legible_nav.baselines.sfm import sfm_control, SFMParams
from legible_nav.core.datatypes import Observation
from legible_nav.core.params import HUMAN_PLANNER_MODELS, human_preset
from legible_nav.core.planner import Planner
import numpy as np


CROWD_MODELS = ('sfm', 'orca')
#: rad: simulated SFM people keep right (sfm.SFMParams.passing_turn, deviation #104); the
#: robot baseline keeps the reference's model (0).
CROWD_PASSING_TURN = 0.3
HUMAN_MODELS = HUMAN_PLANNER_MODELS + ('constant_velocity',) + CROWD_MODELS


class HumanPolicy(Protocol):
    """A simulated human: its own control from what it sees."""

    def reset(self) -> None:
        """Forget everything from a previous episode."""

    def control(self, obs: Observation) -> np.ndarray:
        """[omega, a] from the human's own view (its state is obs.robot_state)."""


class PlanningHuman:
    """A human that plans with IBR (or OC) against its own model of the others."""

    def __init__(self, model: str, name: str = 'human') -> None:
        self.model = model
        self.planner = Planner(human_preset(model), name=name)

    def reset(self) -> None:
        """Forget warm starts."""
        self.planner.reset()

    def control(self, obs: Observation) -> np.ndarray:
        """Plan and return the first control."""
        return self.planner.plan(obs).control


class ConstantVelocityHuman:
    """Keeps walking straight at its current speed."""

    model = 'constant_velocity'

    def reset(self) -> None:
        """Nothing to forget."""

    def control(self, obs: Observation) -> np.ndarray:
        """Zero turn rate and acceleration."""
        return np.zeros(2)


class SocialForceHuman:
    """Social forces (with obstacles and its group) to clipped controls."""

    model = 'sfm'

    def __init__(self, group: tuple[int, ...] = (), params: SFMParams | None = None) -> None:
        self.group = tuple(group)
        self.params = params if params is not None else \
            SFMParams(passing_turn=CROWD_PASSING_TURN)

    def reset(self) -> None:
        """Nothing to forget: the model is memoryless."""

    def control(self, obs: Observation) -> np.ndarray:
        """Return the control of the social force (group: the mates among human_states)."""
        return sfm_control(obs, self.params, self.group)


class ORCAHuman:
    """ORCA's velocity, followed by a unicycle."""

    model = 'orca'

    def __init__(self, params: ORCAParams | None = None) -> None:
        self.params = params if params is not None else ORCAParams()

    def reset(self) -> None:
        """Nothing to forget: the model is memoryless."""

    def control(self, obs: Observation) -> np.ndarray:
        """Return the control turning the velocity toward the ORCA velocity."""
        return orca_control(obs, self.params)


def make_human(model: str, name: str = 'human', group: tuple[int, ...] = ()) -> HumanPolicy:
    """
    Make a simulated human by model name (one of HUMAN_MODELS).

    group: the rows of the human's observation (its human_states) that walk with it; only
    the social force model uses them.
    """
    if model == 'constant_velocity':
        return ConstantVelocityHuman()
    if model == 'sfm':
        return SocialForceHuman(group)
    if model == 'orca':
        return ORCAHuman()
    if model in HUMAN_PLANNER_MODELS:
        return PlanningHuman(model, name)
    raise ValueError(f'unknown human model {model!r}; choose one of {HUMAN_MODELS}')
