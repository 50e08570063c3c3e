"""Iterated best response (IBR) between one ego agent and the agents it models (§4).

One MPC step: straight-line guesses, each agent's ideal plan (which sets its inconvenience
budget and initialises IBR, paper "IBR initialization"), then K rounds in which the ego
agent answers the others' latest plans and each modelled agent answers the ego's and the
other modelled agents' latest plans (Gauss-Seidel order). With ``respond=False`` (the OC
method) the others keep their ideal plans. Peripheral agents are constant-velocity
predictions every agent avoids but nobody models as responding.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from legible_nav.params import PlannerParams
from legible_nav.qp import convenience
from legible_nav.trajopt import AgentOptimizer, SolveLog, Trajectory, straight_line_guess


@dataclass
class IBRResult:
    """Plans after IBR, with what it took."""

    ego: Trajectory
    others: list[Trajectory]
    ego_ideal: Trajectory
    other_ideals: list[Trajectory]
    budgets: list[float | None]          # ego first
    inconvenience: list[float]           # ego first: (c(plan) - c_ideal) / c_ideal
    rounds: int
    log: SolveLog = field(default_factory=SolveLog)
    deadline_hit: bool = False


def constant_velocity_positions(states: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """(P, N+1, 2) positions p + v [cos, sin] t dt of agents (P, 4) that keep their velocity."""
    states = np.asarray(states, float).reshape(-1, 4)
    t = np.arange(horizon + 1) * dt
    vel = states[:, 3:4] * np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], -1)
    return states[:, None, :2] + vel[:, None, :] * t[None, :, None]


class IBRSolver:
    """Holds one warm-started optimiser per agent across MPC steps."""

    def __init__(self, params: PlannerParams, name: str = 'robot') -> None:
        self.params = params
        self.name = name
        self.ego_opt = self._optimizer(name, params.ego)
        self.other_opts: list[AgentOptimizer] = []

    def _optimizer(self, name: str, cost) -> AgentOptimizer:
        p = self.params
        return AgentOptimizer(name, cost, p.limits, p.horizon, p.dt, p.solver,
                              p.wall_slack_weight)

    def reset(self) -> None:
        """Forget warm starts."""
        self.ego_opt.reset()
        self.other_opts = []

    def solve(self, x0: np.ndarray, goal: np.ndarray, other_states: np.ndarray,
              other_goals: np.ndarray, peripheral: np.ndarray, ego_walls: np.ndarray,
              other_walls: np.ndarray, deadline: float | None = None) -> IBRResult:
        """Run one IBR step.

        x0 (4,), goal (3,); other_states (H, 4), other_goals (H, 3); peripheral (P, N+1, 2)
        predicted positions; *_walls (W, 3) half-plane rows for the ego and the others;
        deadline: a ``time.perf_counter()`` value after which no new round starts.
        """
        p = self.params
        n_h = len(other_states)
        while len(self.other_opts) < n_h:
            self.other_opts.append(
                self._optimizer(f'{self.name}_model_{len(self.other_opts)}', p.other))
        log = SolveLog()
        n_steps, dt = p.horizon, p.dt

        ego_ideal = self.ego_opt.solve_ideal(
            x0, goal, ego_walls, straight_line_guess(x0, goal, n_steps, dt), log)
        ideals = [self.other_opts[i].solve_ideal(
            other_states[i], other_goals[i], other_walls,
            straight_line_guess(other_states[i], other_goals[i], n_steps, dt), log)
            for i in range(n_h)]
        budgets = [_budget(p.ego.budget, ego_ideal, goal, p.ego.inconvenience_weights)]
        budgets += [_budget(p.other.budget, ideals[i], other_goals[i],
                            p.other.inconvenience_weights) for i in range(n_h)]

        ego = ego_ideal
        others = list(ideals)
        rounds = 0
        deadline_hit = False
        round_start = time.perf_counter()
        for k in range(p.ibr_rounds):
            if deadline is not None and k > 0:
                last_round = time.perf_counter() - round_start
                if time.perf_counter() + last_round > deadline:
                    deadline_hit = True
                    break
            round_start = time.perf_counter()
            previous = [ego.states] + [o.states for o in others]
            fixed = np.stack([o.states[:, :2] for o in others] + list(peripheral), 0) \
                if (n_h or len(peripheral)) else np.zeros((0, n_steps + 1, 2))
            ego = self.ego_opt.solve_follower(x0, goal, ego_walls, fixed, ego, budgets[0], log)
            if p.respond:
                for i in range(n_h):
                    fixed_i = [ego.states[:, :2]] + [others[j].states[:, :2]
                                                     for j in range(n_h) if j != i]
                    fixed_i = np.stack(fixed_i + list(peripheral), 0)
                    others[i] = self.other_opts[i].solve_follower(
                        other_states[i], other_goals[i], other_walls, fixed_i, others[i],
                        budgets[i + 1], log)
            rounds = k + 1
            if p.ibr_tolerance > 0:
                now = [ego.states] + [o.states for o in others]
                moved = max(float(np.max(np.abs(a[:, :2] - b[:, :2])))
                            for a, b in zip(now, previous))
                if moved < p.ibr_tolerance:
                    break

        goals = [goal] + [other_goals[i] for i in range(n_h)]
        plans = [ego] + others
        ideal_all = [ego_ideal] + ideals
        weights = [p.ego.inconvenience_weights] + [p.other.inconvenience_weights] * n_h
        incon = []
        for plan, ideal, g, w in zip(plans, ideal_all, goals, weights):
            g4 = np.array([g[0], g[1], g[2], 0.0])
            c_ideal = convenience(ideal.states, g4, w)
            incon.append((convenience(plan.states, g4, w) - c_ideal) / max(c_ideal, 1e-9))
        return IBRResult(ego=ego, others=others, ego_ideal=ego_ideal, other_ideals=ideals,
                         budgets=budgets, inconvenience=incon, rounds=rounds, log=log,
                         deadline_hit=deadline_hit)


def _budget(rho: float | None, ideal: Trajectory, goal: np.ndarray,
            weights: tuple[float, float, float]) -> float | None:
    """(1 + rho) c(ideal), or None when the budget is off."""
    if rho is None:
        return None
    g4 = np.array([goal[0], goal[1], goal[2], 0.0])
    return (1.0 + rho) * convenience(ideal.states, g4, weights)
