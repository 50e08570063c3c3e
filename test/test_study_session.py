"""A study session as a participant has it: a real X server, keys sent to the viewer's window."""

import csv
import os
from pathlib import Path
import select
import shutil
import subprocess
import sys
import time

import pytest

from ros_harness import mcap_messages


pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
SCENARIO = """\
name: short-head-on
duration: 3.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [6.0, 0.0]}
humans:
  - {start: [6.0, 0.6, 3.141592653589793, 0.0], goal: [0.0, 0.6]}
"""
QUESTIONS = """\
items:
  - {id: legible, text: I could tell early which way the robot would go}
  - {id: room, text: The robot made room for me}
  - {id: comfortable, text: I felt comfortable}
"""


@pytest.fixture
def x_display():
    """Start an Xvfb server on a display it picks free (-displayfd); yield its name (':3')."""
    if not (shutil.which('Xvfb') and shutil.which('xdotool')):
        pytest.skip('needs Xvfb and xdotool (apt-get install xvfb xdotool; scripts/test.sh '
                    'installs them as root)')
    read, write = os.pipe()
    server = subprocess.Popen(['Xvfb', '-displayfd', str(write), '-screen', '0',
                               '1024x768x24', '-nolisten', 'tcp'], pass_fds=(write,),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    try:
        ready, _, _ = select.select([read], [], [], 30)
        assert ready, 'Xvfb gave no display number'
        yield ':' + os.read(read, 64).decode().strip()
    finally:
        os.close(read)
        server.terminate()
        server.wait(10)


class Session:
    """study.sh running against the display: its logs, and keys for the viewer's window."""

    def __init__(self, process: subprocess.Popen, log: Path, out: Path, display: str) -> None:
        self.process, self.log, self.out, self.display = process, log, out, display

    def attempt(self, trial: int, attempt: int) -> Path:
        return self.out / 'trials' / f'{trial:02d}' / f'attempt_{attempt}'

    def wait_for(self, path: Path, text: str, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while not (path.exists() and text in path.read_text()):
            assert self.process.poll() is None, self.log.read_text()
            assert time.monotonic() < deadline, f'{text!r} not in {path}\n' + \
                self.log.read_text() + (path.read_text() if path.exists() else '')
            time.sleep(0.1)

    def ready(self, trial: int, attempt: int) -> None:
        """Wait until the attempt's viewer has its window and its planner plans."""
        logs = self.attempt(trial, attempt) / 'logs'
        self.wait_for(logs / 'viewer.log', 'window; humans')
        self.wait_for(logs / 'simulator.log', 'holding every agent')
        self.wait_for(logs / 'planner.log', '-> planning')
        # the recorder subscribes as it discovers each publisher: before the first key it
        # must have the robot's odometry and the participant's commands
        for topic in ('/odom', '/human/cmd_vel', '/human/twist'):
            self.wait_for(logs / 'recorder.log', f'recording {topic} ')

    def start(self, trial: int, attempt: int, key: str) -> None:
        """
        Press key until the simulator says the trial runs, as a participant would.

        A press may miss a window just up, or reach the simulator before its subscription
        has matched the new viewer's publisher (the viewer then runs while the agents wait).
        """
        simulator = self.attempt(trial, attempt) / 'logs' / 'simulator.log'
        for _ in range(3):
            self.keys(key)
            try:
                self.wait_for(simulator, 'the participant started', timeout=5)
                return
            except AssertionError:
                print(f'trial {trial}, attempt {attempt}: {key} pressed again', file=sys.stderr)
        self.wait_for(simulator, 'the participant started', timeout=1)

    def keys(self, *keys: str) -> None:
        env = dict(os.environ, DISPLAY=self.display)
        deadline = time.monotonic() + 30
        while True:         # the window is mapped a moment after the viewer says so
            found = subprocess.run(['xdotool', 'search', '--onlyvisible', '--name',
                                    'legible_nav viewer'], capture_output=True, text=True,
                                   env=env, timeout=10).stdout.split()
            if found or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert found, 'no viewer window'
        window = found[-1]
        for key in keys:
            # Focus, then a real key press (XTEST), as from the participant's keyboard.
            subprocess.run(['xdotool', 'windowfocus', '--sync', window, 'key', key],
                           check=True, env=env, timeout=10)
            time.sleep(0.3)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline='') as f:
        return list(csv.DictReader(f))


# About 60 s at a light load (143 s at load 12 on 2 cores): three attempts, each starting
# four nodes and stopping them.
@pytest.mark.slow
def test_a_participant_runs_a_two_trial_study_with_the_viewers_keys(
        ros_env, x_display, tmp_path):
    from legible_nav.evaluation.hitl_trials import condition_order

    scenario, questions = tmp_path / 'short.yaml', tmp_path / 'questions.yaml'
    scenario.write_text(SCENARIO)
    questions.write_text(QUESTIONS)
    env = dict(ros_env, LEGIBLE_NAV_VENV=sys.prefix, DISPLAY=x_display, MPLBACKEND='TkAgg')
    env.pop('AMENT_PREFIX_PATH', None)
    log = tmp_path / 'study.err'
    with log.open('w') as err:
        process = subprocess.Popen(
            ['bash', str(REPO / 'scripts' / 'study.sh'), '--participant', 'P01',
             '--conditions', 'ours,sfm', '--scenarios', str(scenario), '--questionnaire',
             str(questions), '--out', str(tmp_path / 'studies')],
            stdout=subprocess.PIPE, stderr=err, text=True, env=env, cwd=tmp_path,
            start_new_session=True)
        session = Session(process, log, tmp_path / 'studies' / 'P01', x_display)
        try:
            session.ready(1, 1)
            time.sleep(1.0)                   # the robot's planner plans: it would drive
            session.start(1, 1, 'w')          # the first key starts the trial
            session.keys('w', 'w')
            time.sleep(1.0)
            session.keys('r')                 # again, from the start
            session.ready(1, 2)
            session.start(1, 2, 'Up')
            session.wait_for(session.attempt(1, 2) / 'logs' / 'viewer.log', 'questions')
            session.keys('5', '6', '7')
            session.ready(2, 1)
            session.start(2, 1, 'space')
            session.wait_for(session.attempt(2, 1) / 'logs' / 'viewer.log', 'questions')
            session.keys('1', '2', '3')
            status = process.wait(timeout=60)
        finally:
            if process.poll() is None:
                # SIGTERM: the script's trap stops every node (each in a group of its own).
                process.terminate()
                try:
                    process.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    process.kill()
    stderr = log.read_text()
    assert status == 0, stderr
    assert 'the session is complete' in stderr and 'not closed' not in stderr

    # Held until the first key: the robot at its start, then driving; the human moved by keys.
    first = mcap_messages(session.attempt(1, 1) / 'bag')
    # (the phase is latched, so the bag always has it; the recorder may still be discovering
    # the viewer's cmd_vel publisher when the first key goes out)
    key_at = next(t for topic, _, t, m in first
                  if topic == '/episode/phase' and m.data == 'running')
    robot = [(t, m.pose.pose.position.x) for topic, _, t, m in first if topic == '/odom']
    before = [x for t, x in robot if t < key_at]
    assert len(before) >= 10 and max(map(abs, before)) == 0.0, before
    assert max(x for t, x in robot if t > key_at) > 0.05, robot
    human = [m.pose.position.x for topic, _, t, m in first if topic == '/human/pose']
    speeds = [round(m.twist.linear.x, 6) for topic, _, t, m in first
              if topic == '/human/twist' and t > key_at]
    # three keys, 0.1 m/s each: two that come within one simulator step make one command
    # of 0.3 m/s, which the acceleration limit reaches in steps of its own (0.1, 0.25, 0.3)
    levels = list(dict.fromkeys(speeds))
    assert levels[0] == 0.1 and levels[-1] == 0.3 and levels == sorted(levels), speeds
    assert human[-1] < human[0] - 0.1
    # r: a new attempt from the start (the first one's bag closed); the answers in trials.csv.
    second = mcap_messages(session.attempt(1, 2) / 'bag')
    assert next(m.pose.pose.position.x for topic, _, _, m in second if topic == '/odom') == 0.0
    assert (session.attempt(1, 1) / 'bag' / 'metadata.yaml').exists()
    rows = _rows(session.out / 'trials.csv')
    assert [r['condition'] for r in rows] == condition_order('P01', ['ours', 'sfm'])
    assert [(r['trial'], r['outcome'], r['restarts']) for r in rows] == \
        [('1', 'done', '1'), ('2', 'done', '0')]
    assert [[r[f'q_{q}'] for q in ('legible', 'room', 'comfortable')] for r in rows] == \
        [['5', '6', '7'], ['1', '2', '3']]
    assert all(r['min_dist'] and r['steps'] == '30' and r['started_at'] for r in rows), rows

    report = subprocess.run([sys.executable, '-m', 'legible_nav', 'study-report',
                             str(tmp_path / 'studies')], capture_output=True, text=True,
                            env=dict(env, MPLBACKEND='Agg'), timeout=120, cwd=REPO)
    assert report.returncode == 0, report.stderr
    text = (tmp_path / 'studies' / 'study_report.md').read_text()
    assert '## q_comfortable' in text and 'Paired against ours' in text
    assert (tmp_path / 'studies' / 'study_report.png').read_bytes()[:4] == b'\x89PNG'
