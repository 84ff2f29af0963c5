"""The tuner node as a process: refused configurations, outputs, progress topic, resume, graph."""
import json
import os
import signal
import socket
import stat
import sys
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import Float64, String

from ehas_bringup import launcher
from ehas_log import analysis
from ehas_log.bag import BagReader
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.tuner_node import PROGRESS_QOS

CONFIG = Path(__file__).resolve().parents[2] / 'ehas_pso_tuner' / 'config' / 'tuner_node.yaml'


def _tuner(tmp_path, env, name, *parameters, config=CONFIG):
    argv = [sys.executable, '-m', 'ehas_pso_tuner.tuner_node', '--ros-args']
    if config is not None:
        argv += ['--params-file', str(config)]
    for parameter in parameters:
        argv += ['-p', parameter]
    return launcher.start_process(argv, tmp_path / f'{name}.log', env=env, description=name)


def _executor(node):
    # The session's node has one executor for the session (conftest); a node has only one.
    return node.executor


# A wrongly typed value is tested without the config file: rcl drops a -p override whose type
# differs from the same parameter's value in a --params-file (the file's value then applies).
@pytest.mark.parametrize('parameter, named, config', [
    ('n_particles:=0', 'n_particles', CONFIG),
    ('gamma:=0.0', 'gamma=0.0', CONFIG),
    ('error_gain_bounds:=[5.0, 1.0]', 'error_gain_bounds', CONFIG),
    ('evaluator:=swarm', 'evaluator', CONFIG),
    ('n_iterations:=2.5', 'n_iterations', None),
])
def test_bad_configuration_is_refused_before_anything_runs(tmp_path, ros_env, parameter,
                                                           named, config):
    output = tmp_path / 'out'
    proc = _tuner(tmp_path, ros_env, 'tuner', parameter, f'output_dir:={output}',
                  config=config)
    assert proc.popen.wait(60) == 2, proc.read_log()
    log = proc.read_log()
    assert 'configuration refused' in log and named in log, log
    assert not output.exists()


@pytest.mark.parametrize('resume', ['true', 'false'])
def test_a_checkpoint_that_is_a_fifo_is_refused_without_opening_it(tmp_path, ros_env, processes,
                                                                   resume):
    output = tmp_path / 'out'
    output.mkdir()
    os.mkfifo(output / 'checkpoint.json')
    proc = _tuner(tmp_path, ros_env, 'tuner', f'output_dir:={output}', f'resume:={resume}')
    processes.append(proc)
    # Opening the FIFO would block the node until the wait runs out.
    assert proc.popen.wait(60) == 2, proc.read_log()
    assert "checkpoint.json' is not allowed: it is not a regular file" in proc.read_log()
    assert stat.S_ISFIFO((output / 'checkpoint.json').lstat().st_mode)
    assert not (output / 'results.yaml').exists()


def test_batch_run_publishes_progress_checkpoints_and_resumes_after_ctrl_c(
        tmp_path, ros_env, ros_node, processes):
    received, best, status = [], [], []
    subscription = ros_node.create_subscription(
        String, '/tuner/progress', lambda msg: received.append(json.loads(msg.data)),
        PROGRESS_QOS)
    # The same progress typed, for plotting tools.
    typed = [ros_node.create_subscription(Float64, '/tuner/best_fitness',
                                          lambda msg: best.append(msg.data), PROGRESS_QOS),
             ros_node.create_subscription(DiagnosticStatus, '/tuner/status', status.append,
                                          PROGRESS_QOS)]
    executor = _executor(ros_node)
    output = tmp_path / 'out'
    # 25 particles of 20 s episodes: a tenth of a second per iteration or more here (pruned
    # episodes end early), so 100 iterations leave time to interrupt.
    iterations = 100
    parameters = (f'n_iterations:={iterations}', 'verify_best:=false', f'output_dir:={output}')
    proc = _tuner(tmp_path, ros_env, 'tuner', *parameters)
    processes.append(proc)
    deadline = time.monotonic() + 120
    while not any(r['iteration'] >= 2 for r in received):
        assert proc.is_running(), proc.read_log()
        assert time.monotonic() < deadline, proc.read_log()
        executor.spin_once(timeout_sec=0.1)
    proc.send_signal(signal.SIGINT)
    assert proc.popen.wait(60) == 130, proc.read_log()
    done = json.loads((output / 'checkpoint.json').read_text())['optimizer']['iteration']
    assert 2 <= done < iterations
    assert received[0]['total'] == iterations and received[0]['best_gains'] is not None
    assert not (output / 'results.yaml').exists()

    resumed = _tuner(tmp_path, ros_env, 'tuner_resumed', *parameters)
    processes.append(resumed)
    assert resumed.popen.wait(120) == 0, resumed.read_log()
    assert f'resuming from {output / "checkpoint.json"} after iteration {done}' in \
        resumed.read_log()
    results = yaml.safe_load((output / 'results.yaml').read_text())
    # No iteration lost or repeated: one history record per iteration, numbered in order.
    assert [record['iteration'] for record in results['history']] == list(range(iterations))
    assert results['iterations'] == iterations
    params = yaml.safe_load((output / 'best_gains.yaml').read_text())
    assert params['/**']['ros__parameters'] == results['best_gains']
    # Three topics, each delivered at its own pace: wait for the last message of each.

    def final_of_each_arrived():
        return (received and received[-1]['state'] == 'done' and status
                and status[-1].message.startswith('done') and best
                and best[-1] == received[-1]['best_fitness'])
    deadline = time.monotonic() + 20
    while not final_of_each_arrived() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    assert received[-1]['state'] == 'done' and received[-1]['iteration'] == iterations
    assert best[-1] == received[-1]['best_fitness']
    values = {item.key: item.value for item in status[-1].values}
    assert status[-1].message == f'done: iteration {iterations} of {iterations}'
    assert status[-1].level == DiagnosticStatus.OK and float(values['best_fitness']) == best[-1]
    assert float(values['error_gain']) == received[-1]['best_gains']['error_gain']
    for item in [subscription] + typed:
        ros_node.destroy_subscription(item)


def test_graph_run_verifies_records_and_applies_the_best(tmp_path, ros_env, ros_node,
                                                         processes, decode_independently):
    processes += launcher.start_graph(tmp_path / 'logs', 'tuned', ros_env,
                                     plant={'leakage_opening': 235e-5})
    output = tmp_path / 'out'
    proc = _tuner(tmp_path, ros_env, 'tuner', 'evaluator:=graph', 'n_particles:=2',
                  'n_iterations:=2', 'duration:=2.0', 'apply_best:=true',
                  "graph_namespaces:=['tuned']", f'output_dir:={output}', 'graph_timeout:=60.0')
    processes.append(proc)
    assert proc.popen.wait(240) == 0, proc.read_log()
    results = yaml.safe_load((output / 'results.yaml').read_text())
    verification = yaml.safe_load((output / 'verification.yaml').read_text())
    for name in ('initial', 'best'):
        assert verification[name]['relative_difference'] <= 1e-6, verification
        assert verification[name]['graph_status'] == ['completed']
        assert verification[name]['graph_ending'] == ['completed']
    assert verification['best']['gains'] == results['best_gains']
    for log in ('initial', 'best', 'verify_best'):
        reader = BagReader(output / 'episodes' / f'{log}.mcap')
        assert reader.finalised
        assert set(reader.settings) >= {'iteration', 'particle', 'gains', 'itae'}
        assert decode_independently(reader.path) == reader.message_counts
        assert yaml.safe_load(reader.rosbag2_metadata)['relative_file_paths'] == [f'{log}.mcap']
        # As the graph published it: the copy's clock at 20 Hz of sim time, the offered QoS.
        # (A client that lags under load loses some samples of the depth-10 clock; the resets'
        # ticks add a few: 50 once.) Far from one per step, as a reconstruction had.
        assert 0 < reader.message_counts['/tuned/clock'] <= 100, reader.message_counts
        assert 'transient_local' in reader.topics['/tuned/scenario/load'].offered_qos_profiles
        series = analysis.load_log(reader.path)
        assert series.position.size == 2000 and not series.gaps
        assert abs(series.metrics()['itae'] - reader.settings['itae']) <= \
            1e-12 * reader.settings['itae']
    client = GraphClient(ros_node, 'tuned')
    assert client.get_gains() == tuple(results['best_gains'][name] for name in (
        'error_gain', 'error_rate_gain', 'output_gain'))
    client.close()


def test_dask_evaluator_over_an_uncertainty_set_names_an_unreachable_scheduler(
        tmp_path, ros_env, processes):
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        address = f'tcp://127.0.0.1:{probe.getsockname()[1]}'
    output = tmp_path / 'out'
    robust = ('uncertainty:=mass uniform 18 180; peak_load uniform 250 2000', 'n_variants:=4')
    proc = _tuner(tmp_path, ros_env, 'tuner', 'evaluator:=dask', f'scheduler_address:={address}',
                  'scheduler_timeout:=1.0', *robust, f'output_dir:={output}')
    processes.append(proc)
    assert proc.popen.wait(60) == 2, proc.read_log()
    # The graph cannot verify a robust fitness: refused before anything runs.
    assert 'verify_best=true is not allowed with an uncertainty set' in proc.read_log()
    proc = _tuner(tmp_path, ros_env, 'tuner_dask', 'evaluator:=dask',
                  f'scheduler_address:={address}', 'scheduler_timeout:=1.0', *robust,
                  'verify_best:=false', f'output_dir:={output}')
    processes.append(proc)
    assert proc.popen.wait(60) == 2, proc.read_log()
    assert f"scheduler_address='{address}' cannot be reached within 1 s" in proc.read_log()
