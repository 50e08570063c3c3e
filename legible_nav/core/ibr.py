"""
Iterated best response (IBR) between one ego agent and the agents it models (§4).

One MPC step: straight-line guesses, each agent's ideal plan (which sets its inconvenience
budget and initialises IBR, paper "IBR initialization"), then K rounds in which the ego
agent answers the others' latest plans and each modelled agent answers the ego's and the
other modelled agents' latest plans (Gauss-Seidel order). With ``respond=False`` (the OC
method) the others keep their ideal plans. Peripheral agents are constant-velocity
predictions every agent avoids but nobody models as responding.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import time

from legible_nav.core.conditioning import nearer_far_agents
from legible_nav.core.inconvenience import inconvenience_budget, relative_inconvenience
from legible_nav.core.params import PlannerParams
from legible_nav.core.scp import (AgentOptimizer, SideBySideIdeals, SolveLog,
                                  straight_line_guess, Trajectory)
import numpy as np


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
    skipped_ideals: int = 0              # humans predicted by straight-line guesses (deadline)
    skipped_responses: int = 0           # human follower solves left out (deadline)


class IBRSolver:
    """Holds one warm-started optimiser per agent across MPC steps."""

    def __init__(self, params: PlannerParams, name: str = 'robot') -> None:
        self.params = params
        self.name = name
        self.ego_opt = self._optimizer(name, params.ego)
        self.other_opts: list[AgentOptimizer] = []
        self.ideals = self._side_by_side_ideals()
        self._ego_follower_s = 0.0       # last robot follower solve (s): deadline reserve
        self._other_follower_s: dict[int, float] = {}    # last follower solve per human (s)
        self._ideals_s = 0.0             # last side-by-side ideal solve (s)

    def _optimizer(self, name: str, cost) -> AgentOptimizer:
        p = self.params
        return AgentOptimizer(name, cost, p.limits, p.horizon, p.dt, p.solver,
                              p.wall_slack_weight)

    def _side_by_side_ideals(self) -> SideBySideIdeals | None:
        """Return the solver of all agents' ideal problems at once (None: one at a time)."""
        p = self.params
        if min(p.ego.trust_weight, p.other.trust_weight) <= 0.0:
            # Without a trust region (OC, vIBR) the QPs are badly conditioned for ADMM, and
            # the joint stopping test made OC's outlier runs worse (docs/deviations.md #40).
            return None
        if p.ego.ideal_iterations != p.other.ideal_iterations:
            return None         # one QP per SCP iteration needs one number of iterations
        return SideBySideIdeals([p.ego, p.other], p.limits, p.horizon, p.dt, p.solver,
                                p.wall_slack_weight)

    def reset(self) -> None:
        """Forget warm starts."""
        self.ego_opt.reset()
        self.other_opts = []
        if self.ideals is not None:
            self.ideals.reset()
        self._ego_follower_s = 0.0
        self._other_follower_s = {}
        self._ideals_s = 0.0

    def solve(self, x0: np.ndarray, goal: np.ndarray, other_states: np.ndarray,
              other_goals: np.ndarray, peripheral: np.ndarray, ego_walls: np.ndarray,
              other_walls: np.ndarray, deadline: float | None = None) -> IBRResult:
        """
        Run one IBR step.

        x0 (4,), goal (3,); other_states (H, 4), other_goals (H, 3); peripheral (P, N+1, 2)
        predicted positions; *_walls (W, 3) half-plane rows for the ego and the others;
        deadline: a ``time.perf_counter()`` value. The ego's ideal and its first follower
        solve always run; every other solve starts only when its expected duration (the
        last one of its kind) fits before the deadline, keeping time for the ego's first
        follower solve. All agents' ideal problems are solved side by side (one QP per SCP
        iteration, ``SideBySideIdeals``) when that fits, else the ego's alone first. A human
        whose ideal is skipped keeps its straight-line guess (it walks on toward its goal)
        and does not respond in this step.
        """
        p = self.params
        n_h = len(other_states)
        while len(self.other_opts) < n_h:
            self.other_opts.append(
                self._optimizer(f'{self.name}_model_{len(self.other_opts)}', p.other))
        log = SolveLog()
        n_steps, dt = p.horizon, p.dt
        omega_max = p.limits.omega_max

        def fits(expected: float, reserve: float = 0.0) -> bool:
            return deadline is None or time.perf_counter() + expected + reserve <= deadline

        ego_guess = straight_line_guess(x0, goal, n_steps, dt, omega_max)
        guesses = [straight_line_guess(other_states[i], other_goals[i], n_steps, dt, omega_max)
                   for i in range(n_h)]
        together = None
        if n_h and self.ideals is not None and fits(self._ideals_s, self._ego_follower_s):
            # All ideal problems side by side (one QP per SCP iteration); should one fail,
            # each is solved alone below.
            tic = time.perf_counter()
            together = self.ideals.solve(
                [self.name] + [opt.name for opt in self.other_opts[:n_h]],
                np.concatenate([x0[None], other_states]),
                np.concatenate([goal[None], other_goals]),
                np.stack([ego_walls] + [other_walls] * n_h), [ego_guess] + guesses, log)
            self._ideals_s = time.perf_counter() - tic
        guessed: set[int] = set()
        if together is not None:
            ego_ideal, ideals = together[0], together[1:]
        else:
            tic = time.perf_counter()
            ego_ideal = self.ego_opt.solve_ideal(x0, goal, ego_walls, ego_guess, log)
            ideal_s = time.perf_counter() - tic
            ideals = []
            for i in range(n_h):
                if fits(ideal_s, self._ego_follower_s):
                    ideals.append(self.other_opts[i].solve_ideal(
                        other_states[i], other_goals[i], other_walls, guesses[i], log))
                else:
                    ideals.append(guesses[i])
                    guessed.add(i)
        budgets = [inconvenience_budget(p.ego.budget, ego_ideal.states, goal,
                                        p.ego.inconvenience_weights)]
        budgets += [inconvenience_budget(p.other.budget, ideals[i].states, other_goals[i],
                                         p.other.inconvenience_weights) for i in range(n_h)]

        ego = ego_ideal
        others = list(ideals)
        rounds = 0
        deadline_hit = bool(guessed)
        skipped_responses = 0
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
            fixed = nearer_far_agents(fixed, ego.states[:, :2])     # well-scaled rows
            tic = time.perf_counter()
            ego = self.ego_opt.solve_follower(x0, goal, ego_walls, fixed, ego, budgets[0], log)
            self._ego_follower_s = time.perf_counter() - tic
            if p.respond:
                for i in range(n_h):
                    expected = max(self._ego_follower_s, self._other_follower_s.get(i, 0.0))
                    if i in guessed or not fits(expected):
                        skipped_responses += 1
                        deadline_hit = True
                        continue
                    tic = time.perf_counter()
                    fixed_i = [ego.states[:, :2]] + [others[j].states[:, :2]
                                                     for j in range(n_h) if j != i]
                    fixed_i = nearer_far_agents(np.stack(fixed_i + list(peripheral), 0),
                                                others[i].states[:, :2])
                    others[i] = self.other_opts[i].solve_follower(
                        other_states[i], other_goals[i], other_walls, fixed_i, others[i],
                        budgets[i + 1], log)
                    self._other_follower_s[i] = time.perf_counter() - tic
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
        incon = [relative_inconvenience(plan.states, ideal.states, g, w)
                 for plan, ideal, g, w in zip(plans, ideal_all, goals, weights)]
        return IBRResult(ego=ego, others=others, ego_ideal=ego_ideal, other_ideals=ideals,
                         budgets=budgets, inconvenience=incon, rounds=rounds, log=log,
                         deadline_hit=deadline_hit, skipped_ideals=len(guessed),
                         skipped_responses=skipped_responses)
