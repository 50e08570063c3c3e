"""
Simulated humans for experiments (docs/algorithm.md §6).

A planning human is the same IBR planner as the robot's, seen from the human's side with its
own parameters (``params.human_preset``) and its own model of the robot; the robot never sees
those. The constant-velocity human keeps its speed and heading. Control noise is added by the
simulation (``world.World``), not here, so every model gets the same noise treatment.
"""

from __future__ import annotations

from typing import Protocol

from legible_nav.core.datatypes import Observation
from legible_nav.core.params import HUMAN_PLANNER_MODELS, human_preset
from legible_nav.core.planner import Planner
import numpy as np


HUMAN_MODELS = HUMAN_PLANNER_MODELS + ('constant_velocity',)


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


def make_human(model: str, name: str = 'human') -> HumanPolicy:
    """Make a simulated human by model name (one of HUMAN_MODELS)."""
    if model == 'constant_velocity':
        return ConstantVelocityHuman()
    if model in HUMAN_PLANNER_MODELS:
        return PlanningHuman(model, name)
    raise ValueError(f'unknown human model {model!r}; choose one of {HUMAN_MODELS}')
