"""
Iterated best response (IBR) between one ego agent and the agents it models (§4).

One MPC step: straight-line guesses, each agent's ideal plan (which sets its inconvenience
budget and initialises IBR, paper "IBR initialization"), then K rounds in which the ego
agent answers the others' latest plans and each modelled agent answers the ego's and the
other modelled agents' latest plans (Gauss-Seidel order). With ``respond=False`` (the OC
method) the others keep their ideal plans. Peripheral agents are constant-velocity
predictions every agent avoids but nobody models as responding. Under a deadline
(``deadline.Deadline``) solves that would not fit are left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time

from legible_nav.core.conditioning import nearer_far_agents
from legible_nav.core.deadline import Deadline
from legible_nav.core.inconvenience import inconvenience_budget, relative_inconvenience
from legible_nav.core.obstacles import (NO_OBSTACLES, rows_at_many, StaticObstacles,
                                        StaticRows)
from legible_nav.core.params import PlannerParams
from legible_nav.core.scp import (AgentOptimizer, IDEAL_SETTLED, REAL_TIME_SCREEN_DISTANCE,
                                  SCREEN_DISTANCE, shifted_guess, SideBySideIdeals, SolveLog,
                                  straight_line_guess, Trajectory)
import numpy as np


# A budget below this (an ideal plan that costs nearly nothing: standing at the goal) pins
# the agent to its ideal plan. c <= (1 + rho) c_ideal with c_ideal ~ 0 admits only the
# ideal (c >= 0, least there), and the SQP on such a budget stalls: its row's gradient
# vanishes at the ideal, and OSQP runs to its iteration limit on the rows that follow.
PINNED_BUDGET = 1e-6
# A last ideal plan is the guess of a modelled agent's ideal problem (``warm_ideals``) only
# while its next state is this near (m) the agent's measured position: farther, its place
# among the modelled agents now holds somebody else.
IDEAL_GUESS_REACH = 0.5


def screen_distance(params: PlannerParams) -> float:
    """
    Return the collision-row screening distance of the planner's optimisers (m).

    A planner with a deadline screens closer (``REAL_TIME_SCREEN_DISTANCE``): the same
    answers to OSQP's tolerance for a fraction of the rows among many people; without one
    (the paper's presets, offline) the results stay those of ``SCREEN_DISTANCE``.
    """
    return REAL_TIME_SCREEN_DISTANCE if params.max_planning_ms > 0 else SCREEN_DISTANCE


def pinned_to_ideal(budget: float | None) -> bool:
    """Tell whether a budget is so small that only the agent's ideal plan meets it."""
    return budget is not None and budget < PINNED_BUDGET


@dataclass(eq=False)
class IBRProblem:
    """One MPC step's input to IBR: the ego, the agents it models, what everyone avoids."""

    x0: np.ndarray               # (4,) the ego's state
    goal: np.ndarray             # (3,) the ego's goal
    other_states: np.ndarray     # (H, 4) modelled agents
    other_goals: np.ndarray      # (H, 3)
    peripheral: np.ndarray       # (P, N+1, 2) predicted positions of peripheral agents
    # (W, 3) half-plane rows, or with static obstacles StaticRows (rows per step), for the
    # ego and for the modelled agents (each keeps its own clearance)
    ego_walls: np.ndarray | StaticRows
    other_walls: np.ndarray | StaticRows
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # [x, y, radius]
    static: StaticObstacles = NO_OBSTACLES     # the geometry behind the StaticRows
    # each modelled agent's other_walls, with a row cache of its own (StaticRows.own)
    human_walls: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        walls = self.other_walls
        self.human_walls = [walls.own() if isinstance(walls, StaticRows) else walls
                            for _ in range(len(self.other_states))]

    @property
    def walls(self) -> list[np.ndarray | StaticRows]:
        """Return every agent's walls, the ego's first."""
        return [self.ego_walls] + self.human_walls

    def obstacle_positions(self, horizon: int) -> np.ndarray:
        """Return the obstacles as (K, N+1, 2) positions: where they are, at every step."""
        return np.repeat(self.obstacles[:, None, :2], horizon + 1, axis=1)

    def radii(self, collision_radius: float, n_agents: int) -> np.ndarray | None:
        """
        Return the collision radii against n_agents agents, then the obstacles.

        An agent of collision radius r (both agents' radii) keeps r / 2 from an obstacle's
        edge. None without obstacles: the cost's radius for every agent.
        """
        if not len(self.obstacles):
            return None
        return np.concatenate([np.full(n_agents, collision_radius),
                               collision_radius / 2 + self.obstacles[:, 2]])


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
    stopped_solves: int = 0              # follower QPs the deadline stopped mid-solve


class IBRSolver:
    """Holds one warm-started optimiser per agent across MPC steps."""

    def __init__(self, params: PlannerParams, name: str = 'robot') -> None:
        self.params = params
        self.name = name
        self.ego_opt = self._optimizer(name, params.ego)
        self.other_opts: list[AgentOptimizer] = []
        self.ideals = self._side_by_side_ideals()
        self._previous_ego: Trajectory | None = None
        # the modelled agents' last ideal plans (``warm_ideals``: the guesses of the next
        # step's ideal problems); None where a plan failed or was a guess
        self._previous_ideals: list[Trajectory | None] = []

    def _optimizer(self, name: str, cost) -> AgentOptimizer:
        p = self.params
        opt = AgentOptimizer(name, cost, p.limits, p.horizon, p.dt, p.solver,
                             p.wall_slack_weight)
        opt.screen_distance = screen_distance(p)
        return opt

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
        self._previous_ego = None
        self._previous_ideals = []
        if self.ideals is not None:
            self.ideals.reset()

    def solve(self, problem: IBRProblem, deadline: Deadline | None = None) -> IBRResult:
        """
        Run one IBR step.

        deadline: None (no limit) or the step's ``Deadline``, which also keeps the last
        duration of each kind of solve. The ego's ideal and its first follower solve always
        run; every other solve starts only when its expected duration fits before the
        deadline, keeping time for the ego's first follower solve (``_ideals``,
        ``_round``). A human whose ideal is skipped keeps its straight-line guess (it walks
        on toward its goal) and does not respond in this step.
        """
        p = self.params
        if deadline is None:
            deadline = Deadline()     # no limit: no decision reads the clock
        while len(self.other_opts) < len(problem.other_states):
            self.other_opts.append(
                self._optimizer(f'{self.name}_model_{len(self.other_opts)}', p.other))
        log = SolveLog()
        ego_ideal, ideals, guessed = self._ideals(problem, deadline, log)
        budgets = [inconvenience_budget(p.ego.budget, ego_ideal.states, problem.goal,
                                        p.ego.inconvenience_weights)]
        budgets += [inconvenience_budget(p.other.budget, ideal.states, other_goal,
                                         p.other.inconvenience_weights)
                    for ideal, other_goal in zip(ideals, problem.other_goals)]

        ego = ego_ideal
        others = list(ideals)
        rounds = 0
        deadline_hit = bool(guessed)
        skipped_responses = 0
        round_start = time.perf_counter()
        # a follower solve still running at the deadline stops there (OSQP's time limit)
        self._stop_followers_at(deadline.end)
        try:
            for k in range(p.ibr_rounds):
                if k > 0 and not deadline.fits_again(round_start):
                    deadline_hit = True
                    break
                round_start = time.perf_counter()
                previous = [ego.states] + [o.states for o in others]
                # among static obstacles, or under a deadline among peripheral agents, a round
                # before the last only places the next one's linearisations: solved to the
                # early tolerance (docs/deviations.md #53, #95)
                crowd = deadline.limit_ms > 0 and len(problem.peripheral)
                early = (len(problem.static) or crowd) and k < p.ibr_rounds - 1
                self._solve_to(p.solver.early_tolerance if early else None)
                ego, skipped = self._round(problem, ego, others, budgets, guessed, deadline,
                                           log, first=k == 0)
                skipped_responses += skipped
                cut = any(opt.deadline_cuts for opt in [self.ego_opt] + self.other_opts)
                deadline_hit = deadline_hit or skipped > 0 or cut
                rounds = k + 1
                if cut:
                    break
                if p.ibr_tolerance > 0:
                    now = [ego.states] + [o.states for o in others]
                    moved = max(float(np.max(np.abs(a[:, :2] - b[:, :2])))
                                for a, b in zip(now, previous))
                    if moved < p.ibr_tolerance:
                        break
        finally:
            # (also after a Ctrl-C or an error mid-round)
            self._solve_to(None)
            stopped = sum(opt.deadline_cuts for opt in [self.ego_opt] + self.other_opts)
            self._stop_followers_at(None)
        self._previous_ego = ego if ego.ok else None
        return IBRResult(ego=ego, others=others, ego_ideal=ego_ideal, other_ideals=ideals,
                         budgets=budgets,
                         inconvenience=self._inconvenience(problem, ego, others, ego_ideal,
                                                           ideals),
                         rounds=rounds, log=log, deadline_hit=deadline_hit,
                         skipped_ideals=len(guessed), skipped_responses=skipped_responses,
                         stopped_solves=stopped)

    def _stop_followers_at(self, end: float | None) -> None:
        """Let the optimisers' follower solves stop at end (perf_counter; None: never)."""
        for opt in [self.ego_opt] + self.other_opts:
            opt.stop_at = end
            opt.deadline_cuts = 0

    def _solve_to(self, tolerance: float | None) -> None:
        """Let the optimisers' next solves take this OSQP tolerance (None: the settings')."""
        for opt in [self.ego_opt] + self.other_opts:
            opt.tolerance = tolerance

    def _ideals(self, problem: IBRProblem, deadline: Deadline, log: SolveLog
                ) -> tuple[Trajectory, list[Trajectory], set[int]]:
        """
        Return the ego's ideal plan, the modelled agents' and which of theirs are guesses.

        All ideal problems are solved side by side (one QP per SCP iteration,
        ``SideBySideIdeals``) when that fits before the deadline; otherwise, or should that
        solve fail, the ego's alone first and then each modelled agent's while one more
        solve as long as the ego's fits; the others keep their straight-line guesses.
        """
        p = self.params
        n_h = len(problem.other_states)
        n_steps, dt = p.horizon, p.dt
        omega_max = p.limits.omega_max
        ego_guess = straight_line_guess(problem.x0, problem.goal, n_steps, dt, omega_max)
        if len(problem.static) and self._previous_ego is not None:
            # Among static obstacles the straight line often runs through one (a wall
            # between the robot and a goal round a corner): the last plan, one step on,
            # is a guess on the right side of it (docs/deviations.md).
            ego_guess = shifted_guess(self._previous_ego, problem.x0, dt)
        guesses = [straight_line_guess(problem.other_states[i], problem.other_goals[i],
                                       n_steps, dt, omega_max) for i in range(n_h)]
        if p.warm_ideals:
            # each modelled agent's ideal problem from where its last answer, one step on,
            # left it; the SCP then ends once settled. The ego's keeps its guess: carried on
            # from step to step its ideal converges, and the budget it sets tightens until
            # among a crowd the robot could afford no detour and waited (docs/deviations.md
            # #99).
            guesses = [self._ideal_guess(i, problem.other_states[i], guesses[i])
                       for i in range(n_h)]
        if n_h and self.ideals is not None and \
                deadline.fits_before_ego_follower(deadline.ideals_s):
            tic = time.perf_counter()
            together = self.ideals.solve(
                [self.name] + [opt.name for opt in self.other_opts[:n_h]],
                np.concatenate([problem.x0[None], problem.other_states]),
                np.concatenate([problem.goal[None], problem.other_goals]),
                problem.walls, [ego_guess] + guesses, log,
                settled=IDEAL_SETTLED if p.warm_ideals else None)
            deadline.ideals_s = time.perf_counter() - tic
            if together is not None:
                self._previous_ideals = list(together[1:])
                return together[0], together[1:], set()
        tic = time.perf_counter()
        ego_ideal = self.ego_opt.solve_ideal(problem.x0, problem.goal, problem.ego_walls,
                                             ego_guess, log)
        ideal_s = time.perf_counter() - tic
        ideals = []
        guessed: set[int] = set()
        for i in range(n_h):
            if deadline.fits_before_ego_follower(ideal_s):
                ideals.append(self.other_opts[i].solve_ideal(
                    problem.other_states[i], problem.other_goals[i], problem.human_walls[i],
                    guesses[i], log))
            else:
                ideals.append(guesses[i])
                guessed.add(i)
        self._previous_ideals = [plan if plan.ok and i not in guessed else None
                                 for i, plan in enumerate(ideals)]
        return ego_ideal, ideals, guessed

    def _ideal_guess(self, i: int, x0: np.ndarray, fallback: Trajectory) -> Trajectory:
        """
        Return the guess of modelled agent i's ideal problem: its last ideal, one step on.

        The fallback (the straight-line guess) where there is none or it starts farther
        than ``IDEAL_GUESS_REACH`` from x0.
        """
        last = self._previous_ideals[i] if i < len(self._previous_ideals) else None
        if last is None or math.dist(last.states[1, :2], x0[:2]) > IDEAL_GUESS_REACH:
            return fallback
        return shifted_guess(last, x0, self.params.dt)

    def _round(self, problem: IBRProblem, ego: Trajectory, others: list[Trajectory],
               budgets: list[float | None], guessed: set[int], deadline: Deadline,
               log: SolveLog, first: bool) -> tuple[Trajectory, int]:
        """
        Run one IBR round: the ego's follower solve, then each modelled agent's response.

        Under a deadline each follower QP stops at it (OSQP's time limit), but for the
        ego's first QP of the step, which runs to its end. A solve the deadline stops keeps
        its last SCP iterate, or its start where that answers the others: the ego's in a
        round after the first, a modelled agent's always (its ideal or last answer, as a
        skipped response does).

        Each modelled agent answers the ego's new plan and the others' latest (Gauss-Seidel):
        ``others`` is updated in place. Return the ego's new plan and how many responses
        were skipped (guessed ideals, or a deadline they would not fit before).
        """
        p = self.params
        n_h = len(others)
        # everyone avoids the peripheral agents and the obstacles
        avoided = list(problem.peripheral) + list(problem.obstacle_positions(p.horizon))
        fixed = np.stack([o.states[:, :2] for o in others] + avoided, 0) \
            if (n_h or avoided) else np.zeros((0, p.horizon + 1, 2))
        fixed = nearer_far_agents(fixed, ego.states[:, :2])     # well-scaled rows
        n_agents = n_h + len(problem.peripheral)
        if len(problem.static):
            # every agent's rows at its latest plan, where its follower solve linearises,
            # in one call: each solve then finds them kept (StaticRows.at)
            rows_at_many(problem.walls, np.stack([ego.states] + [o.states for o in others]))
        tic = time.perf_counter()
        if not pinned_to_ideal(budgets[0]):
            # the step's plan answers the others as linearised at least once
            self.ego_opt.finish_next_qp = first
            ego = self.ego_opt.solve_follower(
                problem.x0, problem.goal, problem.ego_walls, fixed, ego, budgets[0], log,
                radii=problem.radii(p.ego.collision_radius, n_agents),
                start_is_plan=not first)
        deadline.ego_follower_s = time.perf_counter() - tic
        skipped = 0
        if not p.respond:
            return ego, skipped
        for i in range(n_h):
            if pinned_to_ideal(budgets[i + 1]):
                continue          # it keeps its ideal plan (it cannot answer)
            if i in guessed or not deadline.response_fits(i):
                skipped += 1
                continue
            tic = time.perf_counter()
            fixed_i = [ego.states[:, :2]] + [others[j].states[:, :2]
                                             for j in range(n_h) if j != i]
            fixed_i = nearer_far_agents(np.stack(fixed_i + avoided, 0),
                                        others[i].states[:, :2])
            others[i] = self.other_opts[i].solve_follower(
                problem.other_states[i], problem.other_goals[i], problem.human_walls[i],
                fixed_i, others[i], budgets[i + 1], log,
                radii=problem.radii(p.other.collision_radius, n_agents), start_is_plan=True)
            deadline.other_follower_s[i] = time.perf_counter() - tic
        return ego, skipped

    def _inconvenience(self, problem: IBRProblem, ego: Trajectory, others: list[Trajectory],
                       ego_ideal: Trajectory, ideals: list[Trajectory]) -> list[float]:
        """Return each agent's relative inconvenience of its plan (ego first)."""
        p = self.params
        n_h = len(others)
        goals = [problem.goal] + [problem.other_goals[i] for i in range(n_h)]
        plans = [ego] + others
        ideal_all = [ego_ideal] + ideals
        weights = [p.ego.inconvenience_weights] + [p.other.inconvenience_weights] * n_h
        return [relative_inconvenience(plan.states, ideal.states, g, w)
                for plan, ideal, g, w in zip(plans, ideal_all, goals, weights)]
