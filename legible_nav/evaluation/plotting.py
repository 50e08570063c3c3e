"""Figures of single episodes (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

from legible_nav.evaluation.metrics import min_dist
from legible_nav.sim.world import EpisodeResult
import numpy as np


def plot_episode(result: EpisodeResult, path: str | Path, title: str | None = None) -> Path:
    """Top-down PNG of an episode: both trajectories, goals, collision discs at closest."""
    # Imported here: pyplot is slow to import and only --plot needs it.
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    r = result.robot_states
    ax.plot(r[:, 0], r[:, 1], '-o', ms=2, color='tab:green', label='robot')
    ax.plot(*result.robot_goal[:2], '*', ms=12, color='tab:green')
    d_all = [np.hypot(*(h[:, :2] - r[:, :2]).T) for h in result.human_states]
    for i, h in enumerate(result.human_states):
        ax.plot(h[:, 0], h[:, 1], '-o', ms=2, color='tab:blue',
                label='human' if i == 0 else None)
        ax.plot(*result.human_goals[i][:2], '*', ms=12, color='tab:blue')
    if d_all:
        k = int(np.argmin(np.min(np.array(d_all), axis=0)))
        for pos, color in [(r[k], 'tab:green')] + [(h[k], 'tab:blue')
                                                   for h in result.human_states]:
            ax.add_patch(plt.Circle(pos[:2], 0.5, fill=False, ls='--', color=color))
    for wall in result.scenario.walls:
        p1, p2 = np.array(wall.p1), np.array(wall.p2)
        ax.plot([p1[0], p2[0]], [p1[1], p2[1]], 'k-', lw=3)
    md = min_dist(result.robot_states, result.human_states)
    ax.set_title(title or f'{result.scenario.name}  {result.method} vs '
                 f'{",".join(result.human_models)}  MinDist {md:.3f} m')
    ax.set_aspect('equal')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
