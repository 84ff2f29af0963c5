"""scripts/run_sim.sh (ehas_bringup.run_graph): one episode, Ctrl-C, the lockstep CPU, bad options, logs.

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

from ehas_bringup import launcher
from ehas_bringup.run_graph import STARTED
from ehas_graph import testing

SCRIPT = Path(__file__).resolve().parents[4] / 'scripts' / 'run_sim.sh'


def _run(run_reaping, ros_env, tmp_path, *args, timeout=180):
    return run_reaping(['bash', SCRIPT, '--log-dir', tmp_path, *args], ros_env, timeout)


def _hang_report(folder, pids):
    """What each node that has not stopped was doing: its log's end and its thread stacks (the
    test's folder is gone by the time a CI log is read)."""
    parts = ['run_sim.sh did not exit within 60 s of SIGINT']
    for name, pid in pids.items():
        log = folder / f'{name}_node.log'
        tail = log.read_text()[-1500:] if log.is_file() else '(no log)'
        if launcher.pid_running(pid):
            stacks = testing.dump_thread_stacks(pid, folder / f'{name}.stacks').read_text()
            parts.append(f'{name} (pid {pid}) still running; log:\n{tail}\nstacks:\n'
                         f'{stacks[:4000]}')
        else:
            parts.append(f'{name} (pid {pid}) stopped; log:\n{tail}')
    return '\n\n'.join(parts)


def test_episode_runs_and_every_node_is_stopped(run_reaping, ros_env, tmp_path):
    result = _run(run_reaping, ros_env, tmp_path, '--episode', '--duration', '0.5', '--ki', '20',
                  '--kp', '0.5', '--ku', '2')
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert re.search(r'episode \d+ completed: 500 of 500 steps \(plant 500\), '
                     r'ITAE [0-9.e+-]+ m s\^2', result.stdout)
    started = dict(STARTED.findall(result.stdout))
    assert set(started) == {'fuzzy_controller', 'load_profile', 'plant'}
    assert not any(launcher.pid_running(int(pid)) for pid in started.values())
    for name in started:
        assert (tmp_path / f'{name}_node.log').stat().st_size > 0
    assert 'on CPU' not in result.stdout   # the default leaves every CPU to the nodes


def test_a_composed_episode_runs_the_pair_as_one_process(run_reaping, ros_env, tmp_path):
    result = _run(run_reaping, ros_env, tmp_path, '--composed', '--episode', '--duration', '0.5',
                  '--x0', '235e-5')
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert 'completed: 500 of 500 steps (plant 500)' in result.stdout
    started = dict(STARTED.findall(result.stdout))
    assert set(started) == {'load_profile', 'lockstep_pair'}
    assert not any(launcher.pid_running(int(pid)) for pid in started.values())
    log = (tmp_path / 'lockstep_pair.log').read_text()
    assert 'X0 = 0.00235 m' in log and 'shutdown: 0 V published' in log
    # The option's refusal in realtime mode, before anything starts.
    refused = _run(run_reaping, ros_env, tmp_path, '--composed', '--mode', 'realtime',
                   timeout=60)
    assert refused.returncode == 2
    assert refused.stderr.strip() == ('run_graph: the composed lockstep pair needs time_mode sim '
                                      '(in realtime mode the controller runs in its own process)')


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
        try:
            output, _ = script.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(_hang_report(tmp_path, pids))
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
def test_a_bad_pin_cpu_is_refused_naming_what_is_allowed(run_reaping, ros_env, tmp_path, value):
    result = _run(run_reaping, ros_env, tmp_path, '--pin-cpu', value, timeout=60)
    assert result.returncode == 2
    assert f'--pin-cpu {value}: use auto, none or a CPU number' in result.stderr
    assert 'started' not in result.stdout


@pytest.mark.parametrize('args, message', [
    (['--x0', 'abc'], "run_graph: error: argument --x0: invalid float value: 'abc'"),
    (['--x0', 'nan'], 'run_graph: --x0=nan is not allowed: use a finite number in (-inf, inf)'),
    (['--duration', '-5x'], 'run_graph: error: argument --duration: expected one argument'),
], ids=['x0 abc', 'x0 nan', 'duration -5x'])
def test_a_bad_number_is_refused_before_anything_starts(run_reaping, ros_env, tmp_path, args,
                                                        message):
    result = _run(run_reaping, ros_env, tmp_path, *args, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == message
    assert 'started' not in result.stdout and 'Traceback' not in result.stderr


def test_a_value_a_node_refuses_ends_the_run_with_its_line_in_the_default_log_dir(ros_env,
                                                                                   tmp_path):
    env = dict(ros_env, XDG_STATE_HOME=str(tmp_path / 'state'))
    result = subprocess.run(['bash', str(SCRIPT), '--episode', '--duration', '-5'], env=env,
                            capture_output=True, text=True, timeout=180)
    started = dict(STARTED.findall(result.stdout))
    assert not any(launcher.pid_running(int(pid)) for pid in started.values())
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
    # The plant's own refusal, as soon as the plant ended (not after the graph wait).
    assert result.stderr.strip().splitlines() == [
        'run_graph: ehas_plant.plant_node stopped (exit status 1) refusing its configuration: '
        'plant: Invalid parameter value (-5.0) for parameter. Reason: Parameter episode_duration '
        'out of range Min: 0.001, Max: 100000.0, value: -5.0: episode_duration']
    log_dir = Path(re.search(r'run_graph: node logs in (\S+)', result.stdout).group(1))
    assert log_dir.parent == tmp_path / 'state' / 'ehas' / 'run_graph'
    assert 'episode_duration' in (log_dir / 'plant_node.log').read_text()


def test_default_log_dir_follows_the_xdg_rules(monkeypatch, tmp_path):
    from ehas_bringup.run_graph import default_log_dir
    monkeypatch.setenv('XDG_STATE_HOME', str(tmp_path))
    assert default_log_dir().parent == tmp_path / 'ehas' / 'run_graph'
    # A relative XDG_STATE_HOME is to be ignored; the checkout is never the default.
    monkeypatch.setenv('XDG_STATE_HOME', 'relative')
    monkeypatch.setenv('HOME', str(tmp_path / 'home'))
    assert default_log_dir().parent == tmp_path / 'home/.local/state/ehas/run_graph'


def test_record_without_episode_is_refused_before_anything_starts(run_reaping, ros_env,
                                                                  tmp_path):
    result = _run(run_reaping, ros_env, tmp_path, '--record', str(tmp_path / 'log.mcap'),
                  timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip() == (f'run_graph: --record {tmp_path / "log.mcap"}: only with '
                                     f'--episode (the log of the one episode run)')
    assert 'started' not in result.stdout and not (tmp_path / 'log.mcap').exists()
