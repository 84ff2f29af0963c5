"""scripts/run_sim.sh (tools/run_graph): one episode, Ctrl-C, the lockstep CPU, bad options.

Every run gets the test run's isolated ROS environment (its own domain id, localhost discovery);
the nodes are found by the PIDs the script prints and checked to be gone afterwards.
"""
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from ehas_pso_tuner import launcher

SCRIPT = Path(__file__).resolve().parents[4] / 'scripts' / 'run_sim.sh'
STARTED = re.compile(r'run_graph: started (\w+) \(pid (\d+),')


def _run(ros_env, tmp_path, *args, timeout=180):
    try:
        return subprocess.run(['bash', str(SCRIPT), '--log-dir', str(tmp_path), *args],
                              env=ros_env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        # The script was killed before its trap could stop the nodes (own sessions): do it.
        output = exc.stdout.decode() if isinstance(exc.stdout, bytes) else exc.stdout or ''
        for _, pid in STARTED.findall(output):
            if launcher.pid_running(int(pid)):
                os.kill(int(pid), signal.SIGKILL)
        raise


def test_episode_runs_and_every_node_is_stopped(ros_env, tmp_path):
    result = _run(ros_env, tmp_path, '--episode', '--duration', '0.5', '--ki', '20',
                  '--kp', '0.5', '--ku', '2')
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert re.search(r'episode \d+ completed: 500 steps, ITAE [0-9.e+-]+ m s\^2', result.stdout)
    started = dict(STARTED.findall(result.stdout))
    assert set(started) == {'fuzzy_controller', 'load_profile', 'plant'}
    assert not any(launcher.pid_running(int(pid)) for pid in started.values())
    for name in started:
        assert (tmp_path / f'{name}_node.log').stat().st_size > 0
    assert 'on CPU' not in result.stdout   # the default leaves every CPU to the nodes


def test_ctrl_c_stops_the_graph_and_the_lockstep_pair_shares_one_cpu(ros_env, tmp_path):
    script = subprocess.Popen(['bash', str(SCRIPT), '--log-dir', str(tmp_path), '--pin-cpu',
                               'auto'], env=ros_env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              start_new_session=True)
    started = {}
    try:
        deadline = time.monotonic() + 120
        while len(started) < 3 and time.monotonic() < deadline:
            line = script.stdout.readline()
            assert line, 'run_sim.sh ended before starting its nodes'
            started.update(STARTED.findall(line))
        pids = {name: int(pid) for name, pid in started.items()}
        controller_log = tmp_path / 'fuzzy_controller_node.log'
        while not (controller_log.is_file() and
                   'fuzzy controller ready' in controller_log.read_text()) and \
                time.monotonic() < deadline:
            time.sleep(0.2)
        cpu = launcher.lockstep_cpu()
        if cpu is not None:
            assert os.sched_getaffinity(pids['plant']) == {cpu}
            assert os.sched_getaffinity(pids['fuzzy_controller']) == {cpu}
            assert os.sched_getaffinity(pids['load_profile']) == os.sched_getaffinity(0)
        # What a terminal's Ctrl-C sends to the script (the nodes run in their own sessions).
        os.kill(script.pid, signal.SIGINT)
        output, _ = script.communicate(timeout=60)
    finally:
        if script.poll() is None:
            os.killpg(script.pid, signal.SIGKILL)
            script.wait()
        # The nodes run in sessions of their own: a failed test must not leave them behind.
        for pid in (int(pid) for pid in started.values()):
            if launcher.pid_running(pid):
                os.kill(pid, signal.SIGKILL)
    assert script.returncode == 130
    assert 'all nodes stopped' in output
    assert not any(launcher.pid_running(pid) for pid in pids.values())
    assert 'shutdown: 0 V published' in controller_log.read_text()


@pytest.mark.parametrize('value', ['bogus', '-1', '4096'])
def test_a_bad_pin_cpu_is_refused_naming_what_is_allowed(ros_env, tmp_path, value):
    result = _run(ros_env, tmp_path, '--pin-cpu', value, timeout=60)
    assert result.returncode == 2
    assert f'--pin-cpu {value}: use auto, none or a CPU number' in result.stderr
    assert 'started' not in result.stdout
