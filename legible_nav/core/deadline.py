"""
A planning step's time limit (``PlannerParams.max_planning_ms``) and what still fits in it.

The planner knows a solve's duration only after it ran, so each solve is expected to take as
long as the last one of its kind took (the ideals side by side, the ego's follower solve, each
modelled agent's follower solve, the planner's work after IBR). ``Deadline`` keeps those
durations across steps and decides whether a solve may start: it fits when the clock plus its
expected duration, plus the time kept in reserve for a later solve, is at most the deadline.
The work after IBR (the safety re-solve, the command guard) is kept out of IBR's time at the
longest of the last ``AFTER_IBR_MEMORY`` steps: the re-solve runs only in the steps whose plan
comes close to someone, and those are the steps the last duration alone would under-reserve.
A solve still running when its time is up stops there (OSQP's time limit, ``stop_at``): IBR's
follower solves at ``end``, the safety re-solve at ``safety_end``, which keeps the work after
it (the command guard) out in the same way. Without a limit no decision reads the clock.
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np

#: The planning deadline (ms) of a robot, the planner node's default: a command every 100 ms
#: at 10 Hz with time to spare. The paper's presets have none (0), as the offline
#: experiments run them.
ROBOT_MAX_PLANNING_MS = 80.0
#: Steps over which the longest work after IBR is kept in reserve (10 s at 10 Hz): in a crowd
#: the safety re-solve runs in about every other step and the guard's evasion in a few, so
#: one step's duration says little, and a calm of 2 s left the next long one unreserved.
AFTER_IBR_MEMORY = 100
#: Time (s) kept beyond the reserves: a solve stopped at its time limit returns a few tenths
#: of a millisecond later, and the work after it varies by as much around its reserve.
STOP_MARGIN_S = 0.001


class Deadline:
    """The end of the current planning step (or none), and the last duration of each solve."""

    def __init__(self, limit_ms: float = 0.0) -> None:
        """``limit_ms``: the time one planning step may take (ms); 0: no limit."""
        self.limit_ms = limit_ms
        self.end: float | None = None    # a time.perf_counter() value; None: no limit
        self.ideals_s = 0.0              # last side-by-side ideal solve (s)
        self.ego_follower_s = 0.0        # last ego follower solve (s): every solve's reserve
        self.other_follower_s: dict[int, float] = {}    # last follower solve per modelled agent
        # the longest work after IBR (s) of the last AFTER_IBR_MEMORY steps, kept out of IBR's
        # time
        self.after_ibr_s = 0.0
        self._after_ibr: collections.deque[float] = collections.deque(maxlen=AFTER_IBR_MEMORY)
        # the same for the work after the safety re-solve, and when the re-solve must stop
        self.after_safety_s = 0.0
        self._after_safety: collections.deque[float] = \
            collections.deque(maxlen=AFTER_IBR_MEMORY)
        self.safety_end: float | None = None

    def reset(self) -> None:
        """
        Forget the solve durations (new episode: the solvers lost their warm starts).

        The planner's work after IBR does not depend on warm starts: its duration is kept.
        """
        self.ideals_s = 0.0
        self.ego_follower_s = 0.0
        self.other_follower_s = {}

    def record_after_ibr(self, seconds: float, after_safety: float = 0.0) -> None:
        """
        Keep how long this step's work after IBR took; reserve the longest of the last.

        after_safety: the part of it after the safety re-solve, kept the same way.
        """
        self._after_ibr.append(seconds)
        self.after_ibr_s = max(self._after_ibr)
        self._after_safety.append(after_safety)
        self.after_safety_s = max(self._after_safety)

    def start(self, start: float) -> None:
        """Set the ends of a step begun at ``start`` (perf_counter), less the work after."""
        if self.limit_ms <= 0:
            self.end = self.safety_end = None
            return
        limit = start + self.limit_ms / 1e3 - STOP_MARGIN_S
        self.end = limit - self.after_ibr_s
        self.safety_end = limit - self.after_safety_s

    def fits(self, expected: float, reserve: float = 0.0) -> bool:
        """Say whether ``expected`` seconds, then ``reserve`` more, end by the deadline."""
        return self.end is None or time.perf_counter() + expected + reserve <= self.end

    def fits_before_ego_follower(self, expected: float) -> bool:
        """Say whether ``expected`` seconds fit and leave the ego's follower solve its time."""
        return self.fits(expected, self.ego_follower_s)

    def response_fits(self, agent: int) -> bool:
        """Say whether modelled agent ``agent``'s follower solve fits (as long as the ego's)."""
        return self.fits(max(self.ego_follower_s, self.other_follower_s.get(agent, 0.0)))

    def fits_again(self, since: float) -> bool:
        """Say whether what has run since ``since`` (perf_counter) fits once more."""
        return self.end is None or self.fits(time.perf_counter() - since)


#: Planning time (ms, median) of one step against the horizon with one person modelled, as
#: the planner node plans (safety on), with its 80 ms deadline and without a deadline:
#: measured with ``python -m legible_nav bench --quick --horizons 25,50,100,200,400``
#: (docs/reliability.md B2). Beyond the deadline's reach the time grows faster than the
#: horizon: the QPs' factorisations do.
MEASURED_STEP_MS = {
    True: {25: 8.6, 50: 15.1, 100: 25.9, 200: 75.7, 400: 1126.0},
    False: {25: 10.4, 50: 27.5, 100: 61.6, 200: 412.6, 400: 5762.0},
}
#: A setting is served when a step with one person takes at most this share of the time
#: available: the rest is for more modelled people and the machine's other load.
SERVED_SHARE = 0.5     # (the message says "half")


def expected_step_ms(horizon: int, with_deadline: bool) -> float:
    """Return the measured one-person step time (ms) at horizon, interpolated in log-log."""
    table = MEASURED_STEP_MS[bool(with_deadline)]
    n = np.log(sorted(table))
    ms = np.log([table[k] for k in sorted(table)])
    x = math.log(max(horizon, 1))
    if x <= n[0] or x >= n[-1]:     # beyond the table: the nearest end's slope
        i = 0 if x <= n[0] else len(n) - 2
        return float(math.exp(ms[i] + (ms[i + 1] - ms[i]) / (n[i + 1] - n[i]) * (x - n[i])))
    return float(math.exp(np.interp(x, n, ms)))


def unservable(horizon: int, max_planning_ms: float, period_ms: float) -> str | None:
    """
    Say why a real-time planner cannot keep its rate at this horizon, or None if it can.

    The time a step may take is the deadline ``max_planning_ms`` (0: none, then the period
    ``period_ms``); the horizon is served when one step with one person modelled takes at
    most ``SERVED_SHARE`` of it (``MEASURED_STEP_MS``).
    """
    with_deadline = max_planning_ms > 0
    available = max_planning_ms if with_deadline else period_ms
    cost = expected_step_ms(horizon, with_deadline)
    if cost <= SERVED_SHARE * available:
        return None
    longest = max((h for h in range(2, horizon) if expected_step_ms(h, with_deadline)
                   <= SERVED_SHARE * available), default=None)
    what = f'the {max_planning_ms:g} ms deadline' if with_deadline else \
        f'the {period_ms:g} ms period (no deadline)'
    return (f'horizon {horizon} would take about {cost:.0f} ms a planning step with one '
            f'person (measured), more than half of {what}: the rate would not '
            f'hold' + (f'; the longest horizon served is {longest}' if longest else ''))
