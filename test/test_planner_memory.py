"""
The planner's memory: bounded QP caches in process, and the planner node over DDS.

In process, a planner meets many QP shapes (walls and people coming and going) and keeps
at most ``MAX_SHAPES`` set-up OSQP solvers per optimiser, all freed with the planner.

Over DDS, a long series of run-time parameter changes must not leave memory behind: 400 of
them leave the resident set within 8 kB per request of where it was once every kind of change
had been made once, also after plans with a long horizon, whose memory glibc kept when the
planner was dropped. The resident set varies far less than that between chunks of 100
requests (the test prints it), so the bound per request catches a leak of 8 kB a request, or
of 800 kB a long-horizon plan, in 400 requests as surely as the old 8 MB did in 1,000.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import re
import time

from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.osqp_session import OSQPSession
from legible_nav.core.params import method_preset
from legible_nav.core.planner import Planner
from legible_nav.core.qp_cache import MAX_SHAPES
from legible_nav.recording.soak import rss_kb
import pytest
from test_node_robustness import ParameterClient, start_planner, wait_moving
from test_planner_node import PLANNER_YAML


def _live_solvers() -> int:
    """Return how many OSQP sessions in this process hold a set-up solver."""
    gc.collect()
    return sum(1 for o in gc.get_objects() if isinstance(o, OSQPSession) and o.ready)


def test_a_planner_meeting_many_qp_shapes_keeps_a_bounded_number_of_osqp_solvers():
    # about 3 s: walls off the path (each count a new shape of every QP: 2 MAX_SHAPES + 1 of
    # them, twice) and people coming and going; the robot's optimisers (its own, each
    # modelled human's, the side-by-side ideals, the safety re-solve) keep at most
    # MAX_SHAPES set-up solvers each, and none once the planner is dropped
    base = _live_solvers()
    params = dataclasses.replace(method_preset('ours_safe'), horizon=8, max_planning_ms=0.0)
    planner = Planner(params)
    caches = 1 + 2 + 1 + 1              # the robot, two modelled humans, side by side, safety
    shapes = 2 * MAX_SHAPES + 1
    counts = []
    for k in range(2 * shapes):
        walls = [Wall((0.0, -4.0 - 0.5 * i), (1.0, -4.0 - 0.5 * i), (0.0, 0.0))
                 for i in range(k % shapes)]
        humans = [[4.0, 0.5, math.pi, 0.8], [5.0, -0.5, math.pi, 0.8]][:1 + k % 2]
        peripheral = [[3.0 + 0.5 * i, 1.5, -math.pi / 2, 0.5] for i in range(k % 3)]
        result = planner.plan(Observation([0.0, 0.0, 0.0, 0.5], [10.0, 0.0], humans,
                                          peripheral_states=peripheral, walls=walls))
        assert result.diagnostics.mode == 'planning', result.diagnostics.message
        if k % 4 == 3 or k == 2 * shapes - 1:
            counts.append(_live_solvers() - base)
    print(f'live OSQP solvers every 4 steps: {counts}')
    assert max(counts) <= caches * MAX_SHAPES, counts
    assert counts[-1] == max(counts), counts         # full, and no more
    del planner, result
    assert _live_solvers() == base


REQUESTS = 400
GROWTH_KB_PER_REQUEST = 8    # the bound: 8 MB over 1,000 requests
LONG_HORIZON = 130           # about the longest served at the 80 ms deadline (core.deadline)


def _series(k: int) -> dict:
    """Return the k-th request: a wrong type, out of range, or a valid value (two shapes)."""
    kind = k % 4
    if kind == 0:
        return {'ego__markup': 'wide'}                 # wrong type
    if kind == 1:
        return {'ego__markup': 3.0}                    # out of range
    if kind == 2:
        return {'ego__markup': 1.0 + 0.01 * (k % 7)}   # valid: a new Planner
    if k % 100 == 99:
        return {'horizon': LONG_HORIZON}               # valid: large QPs for a while
    return {'horizon': 20 + 5 * (k % 2)}               # valid: a new Planner, new QP shapes


@pytest.mark.ros
@pytest.mark.slow
def test_hundreds_of_parameter_changes_leave_the_resident_set_where_it_was(
        start_node, ros_node):
    planner, world = start_planner(start_node, ros_node)
    world.publish_odom = world.publish_human = True
    world.send_goal()
    wait_moving(world, planner, 0.0)
    params = ParameterClient(ros_node)

    def run(requests: range) -> None:
        for k in requests:
            change = _series(k)
            (result,) = params.set_parameters(**change)
            assert result.successful == (k % 4 >= 2), (k, result.reason)
            if change.get('horizon') == LONG_HORIZON:
                n = len(world.plans)
                ros_node.wait_for(lambda: len(world.plans) > n and
                                  len(world.plans[-1].poses) == LONG_HORIZON + 1, 60,
                                  f'a plan with the long horizon:\n{planner.output()}')

    run(range(40))                # every kind of change made, the planner planning again
    time.sleep(2.0)
    start_kb = rss_kb(planner.pid)
    peak_kb = start_kb
    t0 = time.monotonic()
    for chunk in range(REQUESTS // 100):
        run(range(40 + 100 * chunk, 140 + 100 * chunk))
        peak_kb = max(peak_kb, rss_kb(planner.pid))
        print(f'{100 * (chunk + 1)} requests: RSS {rss_kb(planner.pid) / 1024:.1f} MB')
    time.sleep(2.0)
    end_kb = rss_kb(planner.pid)
    print(f'{REQUESTS} requests in {time.monotonic() - t0:.0f} s: RSS {start_kb / 1024:.1f} -> '
          f'{end_kb / 1024:.1f} MB (peak {peak_kb / 1024:.1f} MB)')
    assert end_kb - start_kb < GROWTH_KB_PER_REQUEST * REQUESTS, (start_kb, end_kb, peak_kb)
    assert planner.running, planner.output()
    wait_moving(world, planner, time.monotonic())


#: The crowd run: warm-up (s: people discovered, every usual QP shape met), then measured.
CROWD_WARM_UP_S = 25.0
CROWD_MEASURED_S = 25.0
#: RSS slope bound after the warm-up (MB/min): about 12 kB a planning step at 10 Hz. With
#: MAX_SHAPES QPs per optimiser the caches are full within the warm-up; what the 25 s still
#: show is noise of the resident set (2.0 MB/min alone, 3.7 with an in-process crowd run
#: beside it, against 2.7 and 6.8 when the caches held 8 and were still filling); a leak of
#: 20 kB a step gives about 12 MB/min. The bound on cached QPs: the in-process test above.
CROWD_SLOPE_MB_PER_MIN = 7.0
#: Measured windows at most, each after the last whose slope was over the bound.
CROWD_WINDOWS = 3
#: The closest the robot's centre may come to a person's in the crowd run (m), as the
#: crowd soak's target: the shipped command guard keeps safety.stop_radius (0.8) from
#: people walking on; people turning at a lane's end leave it less.
CROWD_CLOSEST_M = 0.5
CLOSEST_SINCE_START = re.compile(r'([0-9.]+) m since the start')


@pytest.mark.ros
@pytest.mark.slow
def test_among_twenty_people_pacing_across_the_path_memory_stops_growing_and_no_one_is_hit(
        start_node, ros_node):
    # about 55 s: the shipped config in real time, people found under people/, a base
    # integrating cmd_vel (legible_nav.nodes.pacing_crowd)
    import numpy as np
    from test_planner_node import FakeWorld

    planner = start_node('planner', '--params-file', PLANNER_YAML)
    world = FakeWorld(ros_node)
    world.publish_odom = world.publish_human = False
    crowd = start_node('pacing_crowd', '-p', 'people:=20', '-p', 'report_s:=5.0',
                       module='legible_nav.nodes.pacing_crowd')
    world.wait_for_diag(lambda d: len(d.get('people_discovered', '').split(',')) == 20, 30,
                        f'20 people discovered:\n{planner.output()}')
    t0 = time.monotonic()
    samples = []
    slopes = []
    # A window whose slope is over the bound is followed by another, up to
    # CROWD_WINDOWS: a leak keeps every window over it, while a loaded machine's slow
    # planning only delays the last QP shapes of the warm-up (CI: 7.4 MB/min in one window).
    while len(slopes) < CROWD_WINDOWS and (not slopes or slopes[-1] >= CROWD_SLOPE_MB_PER_MIN):
        end = CROWD_WARM_UP_S + (len(slopes) + 1) * CROWD_MEASURED_S
        while time.monotonic() - t0 < end:
            samples.append((time.monotonic() - t0, rss_kb(planner.pid) / 1024))
            time.sleep(1.0)
        t, mb = np.array([s for s in samples if s[0] >= end - CROWD_MEASURED_S]).T
        slopes.append(float(np.polyfit(t / 60.0, mb, 1)[0]))
        print(f'planner RSS {samples[0][1]:.1f} MB at discovery, {mb[0]:.1f} MB at '
              f'{end - CROWD_MEASURED_S:.0f} s, {mb[-1]:.1f} MB at {end:.0f} s: '
              f'{slopes[-1]:+.2f} MB/min')
    assert slopes[-1] < CROWD_SLOPE_MB_PER_MIN, (slopes, samples)
    moving = [v for _, v, _ in world.commands_since(t0)]
    assert len(moving) > 10 * CROWD_MEASURED_S and max(moving) > 0.1, planner.output()
    assert planner.running and crowd.running, (planner.output(), crowd.output())
    # the crowd reports the closest approach every 5 s; the last report covers the run
    closest = [float(m) for m in CLOSEST_SINCE_START.findall(crowd.output())]
    assert closest, crowd.output()
    print(f'closest approach {closest[-1]:.3f} m over {len(closest) * 5} s')
    if closest[-1] < CROWD_CLOSEST_M:
        # in full: the assertion's message is cut short, and the close pass is in the middle
        print(f'--- the crowd:\n{crowd.output()}\n--- the planner:\n{planner.output()}')
    assert closest[-1] >= CROWD_CLOSEST_M
