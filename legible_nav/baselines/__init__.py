"""
The non-QP baselines of the paper (section V-A): social forces (SFM) and an HJ filter.

Both are ``RobotPolicy`` objects (``reset()``, ``plan(obs) -> PlanResult``). ``hj`` imports
JAX only when a value table has to be solved; loading a cached table needs numpy alone.
"""

from legible_nav.baselines.hj import build_value_table, HJGridSpec, HJParams, HJPolicy
from legible_nav.baselines.sfm import SFMParams, SocialForcePolicy


__all__ = ['HJGridSpec', 'HJParams', 'HJPolicy', 'SFMParams', 'SocialForcePolicy',
           'build_value_table']
