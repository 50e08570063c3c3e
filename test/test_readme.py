"""The README's core-API example runs as written, against the public API."""

from pathlib import Path
import re

import numpy as np


README = Path(__file__).resolve().parents[1] / 'README.md'


def test_the_readme_core_api_example_plans_with_the_public_api():
    text = README.read_text()
    blocks = re.findall(r'```python\n(.*?)```', text, flags=re.S)
    example = next(b for b in blocks if 'Planner().plan' in b)
    assert example.startswith('from legible_nav import ')
    namespace: dict = {}
    exec(compile(example, str(README), 'exec'), namespace)
    result = namespace['result']
    assert result.control.shape == (2,) and np.all(np.isfinite(result.control))
    assert result.robot_states.shape == (26, 4)
    assert result.diagnostics.mode == 'planning'
