"""
The planner node end to end: timer firing to ``cmd_vel`` published, under the simulator.

``python -m legible_nav bench --node 1000`` runs this after the planner benchmark.

The real ``PlannerNode`` (``legible_nav.nodes.planner``) runs in this process in real-time
mode (its 10 Hz timer), instrumented from outside: the time its timer callback starts and
the time that callback hands the planned ``cmd_vel`` to ``publish``. The real ``simulator``
node runs as a separate process, over DDS, in real-time mode with simulated IBR humans, one
seeded head-on episode after another until the node has planned ``steps`` times. Reported:
median, p95 and max of that latency, the callback's start jitter, deadline overruns (latency
above the planning period) per 1,000 steps, and the node's own figures from
``diagnostic_values()`` (what it publishes on /diagnostics: ``plan()`` alone).

ROS isolation as the tests: a free ``ROS_DOMAIN_ID`` reserved with the tests' lock files,
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, logs in a temporary directory. rclpy is imported
only here, never by the core.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

from legible_nav.nodes.ros_domains import reserve_domain
import numpy as np


REPO_ROOT = Path(__file__).resolve().parents[2]
EPISODE_TIMEOUT_S = 60.0


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, float)
    if not v.size:
        return {'median_ms': float('nan'), 'p95_ms': float('nan'), 'max_ms': float('nan')}
    return {'median_ms': float(np.median(v)), 'p95_ms': float(np.percentile(v, 95)),
            'max_ms': float(np.max(v))}


def node_benchmark(steps: int = 1000, rate_hz: float = 10.0, human_mode: str = 'ibr',
                   first_run: int = 0) -> dict[str, Any]:
    """Run the planner node against simulator episodes until it planned ``steps`` times."""
    domain, lock_fd = reserve_domain()
    log_dir = tempfile.mkdtemp(prefix='legible_nav_bench_node_')
    ros_env = {'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
               'ROS_LOG_DIR': log_dir}
    os.environ.update(ros_env)          # this process's rclpy too
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO_ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    from legible_nav.nodes.planner import PlannerNode
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    latencies: list[float] = []
    cpu_times: list[float] = []
    starts: list[float] = []
    pending: dict[str, float | None] = {'start': None, 'planned': None, 'sent': None}

    class TimedPlannerNode(PlannerNode):
        """The planner node, its timer callback timed from the outside."""

        def _on_timer(self) -> None:
            cpu = time.thread_time()
            pending['start'] = time.perf_counter()
            pending['planned'] = pending['sent'] = None
            super()._on_timer()
            if pending['planned'] is not None and pending['sent'] is not None:
                latencies.append(1e3 * (pending['sent'] - pending['start']))
                cpu_times.append(1e3 * (time.thread_time() - cpu))
                starts.append(pending['start'])

    context = rclpy.Context()
    rclpy.init(context=context)
    node = TimedPlannerNode(context=context, parameter_overrides=[
        Parameter('rate_hz', value=float(rate_hz)), Parameter('cmd_vel_stamped', value=True),
        Parameter('lockstep', value=False), Parameter('humans', value=['human']),
        Parameter('goal_tolerance', value=0.0)])
    publish, plan = node.cmd_pub.publish, node.policy.plan

    def timed_publish(msg):
        if pending['start'] is not None and pending['sent'] is None:
            pending['sent'] = time.perf_counter()
        return publish(msg)

    def marked_plan(obs):
        pending['planned'] = time.perf_counter()
        return plan(obs)

    node.cmd_pub.publish = timed_publish
    node.policy.plan = marked_plan
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    episodes = []
    load_start = os.getloadavg()[0]
    tic = time.perf_counter()
    try:
        run = first_run
        while len(latencies) < steps:
            before = len(latencies)
            log = open(Path(log_dir) / f'simulator_{run}.log', 'w')
            sim = subprocess.Popen(
                [sys.executable, '-m', 'legible_nav.nodes.simulator', '--ros-args',
                 '-p', 'mode:=realtime', '-p', f'scenario:=head-on:{run % 199}',
                 '-p', f'human_mode:={human_mode}', '-p', f'seed:={run}',
                 '-p', 'cmd_vel_stamped:=true', '-p', 'exit_when_done:=true'],
                cwd=REPO_ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
            deadline = time.perf_counter() + EPISODE_TIMEOUT_S
            while sim.poll() is None and time.perf_counter() < deadline:
                executor.spin_once(timeout_sec=0.02)
            if sim.poll() is None:
                sim.terminate()
                sim.wait(10)
            log.close()
            episodes.append({'run': run, 'planned_steps': len(latencies) - before,
                             'simulator_exit': sim.returncode})
            if len(latencies) == before:
                raise RuntimeError(f'the planner node planned nothing in episode {run}; '
                                   f'see {log_dir}/simulator_{run}.log')
            run += 1
        values = node.diagnostic_values()
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        os.close(lock_fd)
    period_ms = 1e3 / rate_hz
    lat = np.asarray(latencies[:steps])
    # start jitter: deviation of each callback's start from the 10 Hz grid, within episodes
    gaps = np.diff(np.asarray(starts[:steps]))
    gaps = gaps[gaps < 2.5 / rate_hz]          # not across the pause between episodes
    jitter = np.abs(gaps - 1.0 / rate_hz) * 1e3
    overruns = int(np.sum(lat > period_ms))
    return {
        'steps': int(lat.size), 'episodes': len(episodes), 'rate_hz': rate_hz,
        'deadline_ms': period_ms,
        'timer_to_cmd_vel': _stats(lat.tolist()),
        # the whole callback's CPU time (planning and every message it publishes): what the
        # latency would be without other processes on the cores
        'callback_cpu': _stats(cpu_times[:steps]),
        'cpu_overruns': int(np.sum(np.asarray(cpu_times[:steps]) > period_ms)),
        'deadline_overruns': overruns,
        'overruns_per_1000_steps': 1000.0 * overruns / max(lat.size, 1),
        'above_30ms_per_1000_steps': 1000.0 * float(np.sum(lat > 30.0)) / max(lat.size, 1),
        'timer_start_jitter_ms': {'p95': float(np.percentile(jitter, 95)) if jitter.size
                                  else float('nan'),
                                  'max': float(jitter.max()) if jitter.size else float('nan')},
        'node_diagnostics': {k: values.get(k) for k in (
            'plans', 'planning_ms_median', 'planning_ms_p95', 'planning_ms_max',
            'deadline_overruns', 'fallback_steps')},
        'load_avg_1m': [load_start, os.getloadavg()[0]],
        'wall_s': time.perf_counter() - tic,
        'log_dir': log_dir,
    }
