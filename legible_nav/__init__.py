"""
legible_nav: legible and proactive robot planning among people (ROS-free core).

Geldenbott & Leung, "Legible and Proactive Robot Planning for Prosocial Human-Robot
Interactions", ICRA 2024. Nothing in this package outside ``legible_nav.nodes`` imports rclpy.

The public API is the planner facade and its data: ``Planner(params).plan(Observation(...))``
returns a ``PlanResult``; parameters come from ``method_preset`` (the robot's methods) or
``human_preset`` (planning simulated humans), changed by ``with_overrides``. Importing the
package loads only the core (numpy, scipy, osqp).
"""

from legible_nav.core.conditioning import InvalidObservation
from legible_nav.core.datatypes import Observation, PlanDiagnostics, PlanResult, Wall
from legible_nav.core.params import human_preset, method_preset, PlannerParams, with_overrides
from legible_nav.core.planner import Planner

__version__ = '0.1.0'

__all__ = [
    'InvalidObservation',
    'Observation',
    'PlanDiagnostics',
    'Planner',
    'PlannerParams',
    'PlanResult',
    'Wall',
    '__version__',
    'human_preset',
    'method_preset',
    'with_overrides',
]
