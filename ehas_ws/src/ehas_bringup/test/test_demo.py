"""The main job end to end with a tiny budget, and Ctrl-C of it leaving nothing behind."""
import re
import signal
import subprocess
import sys
import time

import pytest
import yaml

from ehas_bringup import launcher
from ehas_log import analysis
from ehas_log.bag import BagReader
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.outputs import GAIN_NAMES

# The main job verifies gains on the realtime graph: run alone (scripts/test.sh, serial phase).
pytestmark = pytest.mark.serial

# Two iterations of three particles on 2 s episodes: every step of the job, in well under a
# minute. The domain id comes from the test run, so the job's graph stays isolated.
TINY = ['--particles', '3', '--iterations', '2', '--duration', '2', '--quiet']


def _demo(ros_env, out, *extra):
    return subprocess.Popen(
        [sys.executable, '-m', 'ehas_bringup.demo', '--out', str(out), '--domain-id',
         ros_env['ROS_DOMAIN_ID'], *TINY, *extra], env=ros_env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)


def _pids(text):
    return [int(pid) for pid in re.findall(r'^demo: started .* pid (\d+) ', text, re.M)]


def test_demo_writes_every_output(ros_env, ros_node, tmp_path, processes, decode_independently):
    out = tmp_path / 'demo'
    proc = _demo(ros_env, out)
    text, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, text
    pids = _pids(text)
    # The sim graph (load profile and the composed lockstep pair), then the realtime graph of
    # the verification (three processes): every node stopped.
    assert len(pids) == 5 and not any(launcher.pid_running(pid) for pid in pids)
    assert text.count('lockstep_pair') >= 1, text
    summary = yaml.safe_load((out / 'summary.yaml').read_text())
    assert summary['loop_delay_s'] == 1e-3 and summary['tuning']['mode'] == 'rig'
    assert summary['tuning']['n_variants'] == 18   # the ideal loop at two X0 and 16 sampled
    verification = summary['realtime_verification']
    assert verification['episodes_per_gain_set'] == 3
    assert isinstance(verification['tuned_better'], bool) and verification['reason']
    for label in ('FLC', 'PSO-FLC'):
        row = summary['runs'][label]
        # The lockstep episode with the nominal loop delay equals the batch one bit for bit.
        assert row['itae_relative_difference'] == 0.0, row
        assert row['graph_status'] == row['graph_ending'] == ['completed']
        # Sim mode: a lockstep has no latency to report.
        assert row['graph_reason'] == [''] and row['graph_latency'] == [None]
        assert row['max_error_m'] > 0.0 and isinstance(row['chattering_s'], list)
        assert len(row['realtime_itae']) == 3 and len(row['realtime_logs']) == 3, row
        # The nodes answered each episode's parameter changes (a loaded machine may still stall
        # the wall-clock loop long enough for the watchdog to end an episode: that is the safety
        # working, and the verdict counts it).
        assert not any('did not answer' in reason for reason in row['realtime_reason']), row
        assert verification[label]['episodes'] == 3
        for log in row['realtime_logs']:
            assert BagReader(out / log).settings['mode'] == 'realtime'
        # Each realtime episode says why it ended and which loop delay the gains met.
        assert len(row['realtime_ending']) == 3
        for latency in row['realtime_latency']:
            assert latency['sample_to_apply']['median_s'] > 0.0, latency
    if not verification['tuned_better']:
        assert 'WARNING: the tuned gains are NOT better' in text
    assert 'realtime verification: tuned gains' in text
    results = yaml.safe_load((out / 'results.yaml').read_text())
    assert results['iterations'] == 2 and len(results['best_fitness_per_iteration']) == 2
    params = yaml.safe_load((out / 'best_gains.yaml').read_text())
    assert params['/**']['ros__parameters'] == results['best_gains']
    # The file applies to a controller in a namespace too (a bare node-name key would not).
    controller = launcher.GRAPH_NODES[0]
    processes.append(launcher.start_node(
        controller.module, namespace='rig1', env=ros_env, log_path=tmp_path / 'rig1.log',
        params_files=[launcher.config_file(controller.package, controller.config),
                      out / 'best_gains.yaml']))
    client = GraphClient(ros_node, 'rig1', timeout=30.0)
    try:
        assert dict(zip(GAIN_NAMES, client.get_gains())) == results['best_gains']
    finally:
        client.close()
    for name, label in (('flc_default.mcap', 'FLC'), ('pso_flc_best.mcap', 'PSO-FLC')):
        reader = BagReader(out / name)
        assert reader.finalised and not reader.damage
        series = analysis.load_log(out / name)
        assert series.position.size == 2000
        # The graph episode as published: /clock at the plant's 20 Hz of sim time (not one per
        # step), the load profile's transient_local offers, the ITAE of the same samples. A
        # client that lags under load loses some samples of the depth-10 clock (36 of 42 once).
        assert 0 < reader.message_counts['/clock'] <= 100, reader.message_counts
        assert 'transient_local' in reader.topics['/scenario/reference'].offered_qos_profiles
        assert series.settings['itae'] == summary['runs'][label]['itae_graph']
        assert abs(series.metrics()['itae'] - series.settings['itae']) <= \
            1e-12 * series.settings['itae']
        # rosbags (strict) and mcap_ros2 decode every message; the embedded rosbag2
        # metadata names the file, not the temporary it was written to.
        assert decode_independently(out / name) == reader.message_counts
        assert yaml.safe_load(reader.rosbag2_metadata)['relative_file_paths'] == [name]
    assert BagReader(out / 'pso_flc_best.mcap').settings['gains'] == results['best_gains']
    for figure in ('position', 'error', 'error_zoom', 'valve_command', 'load', 'convergence',
                   'realtime'):
        assert (out / 'figures' / f'{figure}.png').stat().st_size > 0
    assert not (out / 'checkpoint.json').exists()
    assert 'ITAE batch' in text and 'PSO-FLC' in text
    assert not list(out.rglob('*.part')) and not list(out.rglob('.*.tmp'))


def test_ctrl_c_stops_every_node_and_leaves_complete_files(ros_env, tmp_path):
    out = tmp_path / 'demo'
    # 20 s episodes: the first graph episode is still running when the signal comes.
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ehas_bringup.demo', '--out', str(out), '--domain-id',
         ros_env['ROS_DOMAIN_ID'], '--particles', '3', '--iterations', '2', '--quiet',
         '--separate-processes'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if 'through the graph' in line or not line:
                break
        assert 'through the graph' in lines[-1], ''.join(lines)
        pids = _pids(''.join(lines))
        assert len(pids) == 3 and all(launcher.pid_running(pid) for pid in pids)
        assert 'lockstep_pair' not in ''.join(lines)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = ''.join(lines) + text
    assert proc.returncode == 130, text
    assert 'interrupted; every node stopped; the search had not started' in text
    assert not any(launcher.pid_running(pid) for pid in pids)
    # Nothing half-written: no partial log, no temporary file; whatever exists is complete.
    assert not list(out.rglob('*.part')) and not list(out.rglob('.*.tmp'))
    for log in out.rglob('*.mcap'):
        assert BagReader(log).finalised
    assert yaml.safe_load((out / 'settings.yaml').read_text())['n_particles'] == 3
    # Stopped by PID only: the controller got SIGINT and published 0 V on its way out.
    controller_log = (out / 'logs' / 'graph' / 'fuzzy_controller_node.log').read_text()
    assert '0 V' in controller_log, controller_log


def test_bad_option_is_refused_before_anything_starts(ros_env, tmp_path):
    out = tmp_path / 'demo'
    proc = subprocess.run([sys.executable, '-m', 'ehas_bringup.demo', '--out', str(out),
                           '--particles', '0'], env=ros_env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'n_particles=0 is not allowed' in proc.stderr
    assert 'started' not in proc.stdout and not out.exists()
