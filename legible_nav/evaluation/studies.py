"""
What a batch experiment consists of: its studies, each a list of episodes (``RunSpec``).

Seeds and scenarios: run i (0-based) of a batch started with seed S uses noise seed S + i
for every method and human model; without a scenario file it is head-on scenario i
(``scenarios.head_on``, the reference CSV's order), so a batch has at most 199 runs. With a
scenario file every run simulates that file's scenario with its own seed.

Main study: every method against every human model. Markup study (Fig. 5a left): ``ours``
with ``ego.markup`` = 0.9, 1.0, 1.1 and ``ego.control_weights`` = (20, 20) (the robot's model
of the human keeps the preset), on the first runs of the main batch (same scenarios and
seeds), against one human model.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
from typing import Any, Iterable

from legible_nav.core.params import METHODS
from legible_nav.sim.scenarios import head_on, Scenario, scenario_from_dict


MAIN = 'main'
MARKUP = 'markup'
MARKUP_VALUES = (0.9, 1.0, 1.1)
MARKUP_CONTROL_WEIGHTS = (20.0, 20.0)
# The markup study's default: the batch's first 50 runs (same scenarios and seeds). The mean
# |dtheta/dt| curve is already smooth at 10 runs; 50 keeps the study at 150 episodes, a
# fraction of the main batch's 1990.
DEFAULT_MARKUP_RUNS = 50


@dataclass(frozen=True)
class RunSpec:
    """One episode of a batch: which policy, against which human, which run and seed."""

    study: str
    method: str
    variant: str          # canonical text of the planner overrides, '' for none
    overrides: tuple      # ((key, value), ...) the variant stands for
    human: str
    run: int
    seed: int

    @property
    def key(self) -> tuple[str, ...]:
        """Return what identifies the row in runs.csv."""
        return (self.study, self.method, self.variant, self.human, str(self.run),
                str(self.seed))


def variant_text(overrides: dict[str, Any]) -> str:
    """Canonical, readable text of planner overrides: 'k=v;k=v' with sorted keys."""
    return ';'.join(f'{k}={json.dumps(v)}' for k, v in sorted(overrides.items()))


def build_scenario(settings: dict[str, Any], run: int) -> Scenario:
    """Return the scenario of run ``run``: head-on scenario ``run`` or the file's."""
    if settings['scenario'] is None:
        scenario = head_on(run)
    else:
        scenario = scenario_from_dict(dict(settings['scenario']),
                                      name=settings['scenario'].get('name', 'file'))
    if settings.get('duration'):
        scenario = dataclasses.replace(scenario, duration=float(settings['duration']))
    return scenario


def robot_overrides(method: str, settings: dict[str, Any],
                    extra: Iterable[tuple[str, Any]] = ()) -> dict[str, Any]:
    """Return the overrides of ``method``: --set (IBR-planner methods only) and ``extra``."""
    out: dict[str, Any] = {}
    if method in METHODS:
        out.update(settings.get('robot_overrides') or {})
    out.update(dict(extra))
    return out


def plan_runs(methods: list[str], humans: list[str], runs: int, seed: int,
              settings: dict[str, Any], markup_runs: int = 0,
              markup_human: str | None = None) -> list[RunSpec]:
    """Every episode of the batch, main study first, in run order."""
    specs = []
    for i in range(runs):
        for method in methods:
            overrides = robot_overrides(method, settings)
            for human in humans:
                specs.append(RunSpec(MAIN, method, variant_text(overrides),
                                     tuple(sorted(overrides.items())), human, i, seed + i))
    for i in range(markup_runs):
        for mu in MARKUP_VALUES:
            overrides = robot_overrides('ours', settings, (
                ('ego.markup', mu), ('ego.control_weights', list(MARKUP_CONTROL_WEIGHTS))))
            specs.append(RunSpec(MARKUP, 'ours', variant_text(overrides),
                                 tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                                              for k, v in overrides.items())),
                                 markup_human or humans[0], i, seed + i))
    return specs
