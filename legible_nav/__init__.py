"""
legible_nav: legible and proactive robot planning among people (ROS-free core).

Geldenbott & Leung, "Legible and Proactive Robot Planning for Prosocial Human-Robot
Interactions", ICRA 2024. Nothing in this package outside ``legible_nav.nodes`` imports rclpy.

The public API is the planner facade and its data: ``Planner(params).plan(Observation(...))``
returns a ``PlanResult``; parameters come from ``method_preset`` (the robot's methods) or
``human_preset`` (planning simulated humans), changed by ``with_overrides``. The names load
the core (numpy, scipy, osqp) on first use; importing the package itself loads nothing.
"""

import importlib
from typing import Any

__version__ = '0.1.0'

# Each public name and the core module that defines it. They load on first use, so that
# importing a submodule (a node, the bag tools) does not pay for the planner's imports.
_EXPORTS = {
    'InvalidObservation': 'legible_nav.core.conditioning',
    'Observation': 'legible_nav.core.datatypes',
    'PlanDiagnostics': 'legible_nav.core.datatypes',
    'Planner': 'legible_nav.core.planner',
    'PlannerParams': 'legible_nav.core.params',
    'PlanResult': 'legible_nav.core.datatypes',
    'Wall': 'legible_nav.core.datatypes',
    'human_preset': 'legible_nav.core.params',
    'method_preset': 'legible_nav.core.params',
    'with_overrides': 'legible_nav.core.params',
}

__all__ = sorted(_EXPORTS, key=str.lower) + ['__version__']


def __getattr__(name: str) -> Any:
    """Return a public name, importing its core module the first time."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """List the public API next to the module's own names."""
    return sorted(set(globals()) | set(_EXPORTS))
