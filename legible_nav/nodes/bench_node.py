"""
The planner node end to end: timer firing to ``cmd_vel`` published, under the simulator.

``python -m legible_nav bench --node 1000`` runs this after the planner benchmark, as
``python -m legible_nav.nodes.bench_node --steps 1000 --out FILE`` in a process of its own
(rclpy, and the ROS environment variables set here, stay out of the benchmark's process).

The real ``PlannerNode`` (``legible_nav.nodes.planner``) runs in this process in real-time
mode (its 10 Hz timer), instrumented from outside: the time its timer callback starts and
the time that callback hands the planned ``cmd_vel`` to ``publish``. The real ``simulator``
node runs as a separate process, over DDS, in real-time mode with simulated IBR humans, one
seeded head-on episode after another until the node has planned ``steps`` times. Reported:
median, p95 and max of that latency, the callback's start jitter, deadline overruns (latency
above the planning period) per 1,000 steps, and the node's own figures from
``diagnostic_values()`` (what it publishes on /diagnostics: ``plan()`` alone).

ROS isolation as the tests: a free ``ROS_DOMAIN_ID`` reserved with the tests' lock files,
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, logs in a temporary directory.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any, Sequence

from legible_nav.evaluation.bench_timing import ms_stats
from legible_nav.nodes.planner import PlannerNode
from legible_nav.nodes.ros_domains import reserve_domain
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter


# The directory holding this legible_nav package: on the simulator process's PYTHONPATH, so
# it runs the same code (the checkout's root when running from the source tree).
IMPORT_ROOT = Path(__file__).resolve().parents[2]
EPISODE_TIMEOUT_S = 60.0


class _Probe:
    """Marks of the timer callback under way, and every planning callback's figures."""

    def __init__(self) -> None:
        self.latencies: list[float] = []     # ms, timer callback start to cmd_vel publish
        self.cpu_times: list[float] = []     # ms, the callback's CPU time
        self.starts: list[float] = []        # perf_counter of each callback's start
        self.start: float | None = None
        self.planned: float | None = None
        self.sent: float | None = None


class TimedPlannerNode(PlannerNode):
    """The planner node, its timer callback timed from the outside."""

    def __init__(self, probe: _Probe, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.probe = probe
        publish, plan = self.cmd_pub.publish, self.policy.plan

        def timed_publish(msg):
            if probe.start is not None and probe.sent is None:
                probe.sent = time.perf_counter()
            return publish(msg)

        def marked_plan(obs):
            probe.planned = time.perf_counter()
            return plan(obs)

        self.cmd_pub.publish = timed_publish
        self.policy.plan = marked_plan

    def _on_timer(self) -> None:
        probe = self.probe
        cpu = time.thread_time()
        probe.start = time.perf_counter()
        probe.planned = probe.sent = None
        super()._on_timer()
        if probe.planned is not None and probe.sent is not None:
            probe.latencies.append(1e3 * (probe.sent - probe.start))
            probe.cpu_times.append(1e3 * (time.thread_time() - cpu))
            probe.starts.append(probe.start)


def _ros_environment(domain: int, log_dir: str) -> dict[str, str]:
    """Isolate this process's ROS and return the simulator process's environment."""
    ros_env = {'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
               'ROS_LOG_DIR': log_dir}
    os.environ.update(ros_env)          # this process's rclpy too
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(IMPORT_ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep)
                              if p]))


def _run_episodes(executor: SingleThreadedExecutor, probe: _Probe, steps: int,
                  first_run: int, human_mode: str, env: dict[str, str],
                  log_dir: str) -> list[dict[str, Any]]:
    """Spin the node against one simulator episode after another until ``steps`` plans."""
    episodes = []
    run = first_run
    while len(probe.latencies) < steps:
        before = len(probe.latencies)
        log = open(Path(log_dir) / f'simulator_{run}.log', 'w')
        sim = subprocess.Popen(
            [sys.executable, '-m', 'legible_nav.nodes.simulator', '--ros-args',
             '-p', 'mode:=realtime', '-p', f'scenario:=head-on:{run % 199}',
             '-p', f'human_mode:={human_mode}', '-p', f'seed:={run}',
             '-p', 'cmd_vel_stamped:=true', '-p', 'exit_when_done:=true'],
            cwd=IMPORT_ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.perf_counter() + EPISODE_TIMEOUT_S
        while sim.poll() is None and time.perf_counter() < deadline:
            executor.spin_once(timeout_sec=0.02)
        if sim.poll() is None:
            sim.terminate()
            sim.wait(10)
        log.close()
        episodes.append({'run': run, 'planned_steps': len(probe.latencies) - before,
                         'simulator_exit': sim.returncode})
        if len(probe.latencies) == before:
            raise RuntimeError(f'the planner node planned nothing in episode {run}; '
                               f'see {log_dir}/simulator_{run}.log')
        run += 1
    return episodes


def node_benchmark(steps: int = 1000, rate_hz: float = 10.0, human_mode: str = 'ibr',
                   first_run: int = 0) -> dict[str, Any]:
    """Run the planner node against simulator episodes until it planned ``steps`` times."""
    domain, lock_fd = reserve_domain()
    log_dir = tempfile.mkdtemp(prefix='legible_nav_bench_node_')
    env = _ros_environment(domain, log_dir)
    probe = _Probe()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = TimedPlannerNode(probe, context=context, parameter_overrides=[
        Parameter('rate_hz', value=float(rate_hz)), Parameter('cmd_vel_stamped', value=True),
        Parameter('lockstep', value=False), Parameter('humans', value=['human']),
        Parameter('goal_tolerance', value=0.0)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    load_start = os.getloadavg()[0]
    tic = time.perf_counter()
    try:
        episodes = _run_episodes(executor, probe, steps, first_run, human_mode, env, log_dir)
        values = node.diagnostic_values()
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        os.close(lock_fd)
    return {
        **_latency_summary(probe, steps, rate_hz, len(episodes)),
        'node_diagnostics': {k: values.get(k) for k in (
            'plans', 'planning_ms_median', 'planning_ms_p95', 'planning_ms_max',
            'deadline_overruns', 'fallback_steps')},
        'load_avg_1m': [load_start, os.getloadavg()[0]],
        'wall_s': time.perf_counter() - tic,
        'log_dir': log_dir,
    }


def _latency_summary(probe: _Probe, steps: int, rate_hz: float, episodes: int
                     ) -> dict[str, Any]:
    """Latency, CPU time, deadline overruns and start jitter of the first ``steps`` plans."""
    period_ms = 1e3 / rate_hz
    lat = np.asarray(probe.latencies[:steps])
    cpu_times = probe.cpu_times
    # start jitter: deviation of each callback's start from the 10 Hz grid, within episodes
    gaps = np.diff(np.asarray(probe.starts[:steps]))
    gaps = gaps[gaps < 2.5 / rate_hz]          # not across the pause between episodes
    jitter = np.abs(gaps - 1.0 / rate_hz) * 1e3
    overruns = int(np.sum(lat > period_ms))
    return {
        'steps': int(lat.size), 'episodes': episodes, 'rate_hz': rate_hz,
        'deadline_ms': period_ms,
        'timer_to_cmd_vel': ms_stats(lat.tolist()),
        # the whole callback's CPU time (planning and every message it publishes): what the
        # latency would be without other processes on the cores
        'callback_cpu': ms_stats(cpu_times[:steps]),
        'cpu_overruns': int(np.sum(np.asarray(cpu_times[:steps]) > period_ms)),
        'deadline_overruns': overruns,
        'overruns_per_1000_steps': 1000.0 * overruns / max(lat.size, 1),
        'above_30ms_per_1000_steps': 1000.0 * float(np.sum(lat > 30.0)) / max(lat.size, 1),
        'timer_start_jitter_ms': {'p95': float(np.percentile(jitter, 95)) if jitter.size
                                  else float('nan'),
                                  'max': float(jitter.max()) if jitter.size else float('nan')},
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run ``node_benchmark`` and write its JSON (``bench --node`` runs this)."""
    parser = argparse.ArgumentParser(prog='python -m legible_nav.nodes.bench_node',
                                     description='the planner node end to end under the '
                                     'simulator: timer firing to cmd_vel published')
    parser.add_argument('--steps', type=int, default=1000, help='planning steps to time')
    parser.add_argument('--out', type=Path, help='write the JSON object here, not to stdout')
    args = parser.parse_args(argv)
    # NaN stays NaN (json's default): the caller reads back exactly these numbers
    text = json.dumps(node_benchmark(args.steps))
    if args.out is None:
        print(text)
    else:
        args.out.write_text(text + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
