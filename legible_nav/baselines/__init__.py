"""
The non-QP baselines of the paper (section V-A): social forces (SFM) and an HJ filter.

Both are ``RobotPolicy`` objects (``reset()``, ``plan(obs) -> PlanResult``). The HJ filter
(``hj``) reads its value function from ``hj_table``, which imports JAX only when a table has
to be solved; loading a cached table needs numpy alone.
"""

from legible_nav.baselines.hj import HJParams, HJPolicy
from legible_nav.baselines.hj_table import build_value_table, HJGridSpec
from legible_nav.baselines.sfm import SFMParams, SocialForcePolicy


__all__ = ['HJGridSpec', 'HJParams', 'HJPolicy', 'SFMParams', 'SocialForcePolicy',
           'build_value_table']
