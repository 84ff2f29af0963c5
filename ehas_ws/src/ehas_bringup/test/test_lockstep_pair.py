"""The composed lockstep pair: plant and controller in one process behave as two nodes.

The same episode as the ROS-free ``run_episode`` bit for bit, each node's parameters set and
refused through its own parameter services, the last words of both nodes on SIGINT, and the
refusals of what the pair cannot run (realtime mode, process-wide parameter files).
"""
import signal
import subprocess
import sys

import numpy as np
import pytest

from ehas_bringup import launcher
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.graph.parameters import ParameterRefused
from ehas_bringup.lockstep_pair import process_wide_rule

NAMESPACE = 'pair'
DURATION = 2.0
GAINS = (2500.0, 12.0, 0.45)


@pytest.fixture(scope='module')
def pair(ros_env, ros_node, tmp_path_factory):
    logs = tmp_path_factory.mktemp('pair_logs')
    processes = launcher.start_graph(logs, NAMESPACE, ros_env, composed=True,
                                     plant={'leakage_opening': 235e-5,
                                            'episode_duration': DURATION})
    client = GraphClient(ros_node, NAMESPACE)
    try:
        client.wait_for_graph(120.0)
        yield client, processes
    finally:
        client.close()
        for proc in reversed(processes):
            proc.stop(timeout=5.0)


def test_the_pair_is_one_process_beside_the_load_profile(pair):
    _, processes = pair
    load_profile, lockstep_pair = processes
    assert 'load_profile_node' in load_profile.description
    assert 'lockstep_pair' in lockstep_pair.description
    log = lockstep_pair.read_log()
    assert f'[{NAMESPACE}.fuzzy_controller]: fuzzy controller ready (sim mode' in log
    assert f'[{NAMESPACE}.plant]: plant ready (sim mode' in log


def test_a_composed_episode_equals_run_episode_bit_for_bit(pair):
    client, _ = pair
    client.set_gains(*GAINS)
    episode = client.run_episode()
    expected = client.settings().run_ros_free(DURATION)
    assert episode.status == 'completed'
    assert episode.steps == round(DURATION / 1e-3)
    assert episode.itae == expected.itae
    np.testing.assert_array_equal(episode.position, expected.position)


def test_each_node_of_the_pair_sets_and_refuses_its_own_parameters(pair):
    client, _ = pair
    client.set_gains(*GAINS)
    assert client.get_gains() == GAINS
    client.set_plant_parameters(leakage_opening=8e-5)
    assert client.get_parameters('plant', ['leakage_opening']) == {'leakage_opening': 8e-5}
    with pytest.raises(ParameterRefused, match='error_gain'):
        client.set_gains(-1.0, 12.0, 0.45)
    with pytest.raises(ParameterRefused, match='leakage_opening'):
        client.set_plant_parameters(leakage_opening=-1.0)
    assert client.get_gains() == GAINS
    client.set_plant_parameters(leakage_opening=235e-5)


def test_sigint_stops_both_nodes_with_their_last_words(ros_env, tmp_path):
    processes = launcher.start_graph(tmp_path, 'pair_stop', ros_env, composed=True)
    try:
        lockstep_pair = processes[1]
        launcher.wait_until(lambda: 'plant ready' in lockstep_pair.read_log(), 60.0,
                            'the pair to start', processes=processes)
        lockstep_pair.send_signal(signal.SIGINT)
        assert lockstep_pair.popen.wait(10.0) == 0
        log = lockstep_pair.read_log()
        assert '[pair_stop.fuzzy_controller]: shutdown: 0 V published' in log
        assert 'Traceback' not in log
    finally:
        launcher.stop_all(reversed(processes))


def _run_pair(args, ros_env):
    return subprocess.run([sys.executable, '-m', 'ehas_bringup.lockstep_pair', *args],
                          env=ros_env, capture_output=True, text=True, timeout=60)


def _refusals(result):
    """The pair's own error lines (the nodes log their start-up before a refusal)."""
    assert 'Traceback' not in result.stderr
    return [line for line in result.stderr.splitlines() if line.startswith('lockstep_pair:')]


def test_realtime_mode_is_refused_in_one_line(ros_env, tmp_path):
    plant_file = launcher.write_params_file(tmp_path / 'plant.yaml', {'time_mode': 'realtime'})
    result = _run_pair(['--plant-params-file', str(plant_file)], ros_env)
    assert result.returncode == 1
    assert _refusals(result) == [
        "lockstep_pair: plant: time_mode 'realtime' is not allowed in the lockstep pair: it runs "
        "sim mode only; start the nodes in their own processes for realtime mode "
        "(scripts/run_sim.sh --mode realtime)"]
    with pytest.raises(Exception, match='composed lockstep pair needs time_mode sim'):
        launcher.start_graph(tmp_path, env=ros_env, time_mode='realtime', composed=True)


def test_a_parameter_the_node_does_not_have_is_refused(ros_env, tmp_path):
    controller_file = launcher.write_params_file(tmp_path / 'c.yaml', {'leakage_opening': 1e-4})
    result = _run_pair(['--fuzzy-controller-params-file', str(controller_file)], ros_env)
    assert result.returncode == 1
    refusal, = _refusals(result)
    assert "sets ['leakage_opening'], which node /fuzzy_controller does not have" in refusal


@pytest.mark.parametrize('rule', [['--params-file', 'x.yaml'], ['-p', 'error_gain:=5.0'],
                                  ['-r', '__node:=other']])
def test_rules_that_would_apply_to_both_nodes_are_refused(rule, ros_env):
    assert process_wide_rule(['lockstep_pair', '--ros-args', *rule]) == ' '.join(rule)
    result = _run_pair(['--ros-args', *rule], ros_env)
    assert result.returncode == 1
    assert result.stderr.strip() == (
        f"lockstep_pair: {' '.join(rule)} would apply to both nodes of the process: give each "
        f"node its files with --fuzzy-controller-params-file and --plant-params-file")


def test_node_scoped_and_namespace_rules_are_allowed():
    assert process_wide_rule(['lockstep_pair', '--ros-args', '-r', '__ns:=/g1', '-r',
                              '/clock:=/g1/clock', '-p', 'plant:leakage_opening:=1e-4']) is None
