"""Realtime mode at its default priorities: the controller on SCHED_FIFO, the simulated plant at
normal priority, and clients that join later are answered, also a graph client after a pause
between its episodes; without the permission, one warning and normal scheduling."""
import os
import shutil
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter_client import AsyncParameterClient

from ehas_bringup import launcher
from ehas_graph.runtime import DEFAULT_SCHEDULING, make_executor
from ehas_pso_tuner.graph.client import GraphClient

# Realtime: processes on SCHED_FIFO and their timing; run alone (scripts/test.sh, serial phase).
pytestmark = pytest.mark.serial

PRIORITY = DEFAULT_SCHEDULING['realtime_priority']
FRESH_CLIENTS = 5
ANSWER_S = 10.0   # s: a node on this machine class answers within milliseconds
EPISODE_S = 2.0   # s
#: Longer than the graph client's readers take to fill at 1 kHz (5000 samples), s.
PAUSE_S = 6.0
GAINS = ((2000.0, 10.0, 0.5), (2500.0, 12.0, 0.5))


def _permitted():
    """True if a process started here may take SCHED_FIFO at :data:`PRIORITY` (tried in a child:
    pytest itself stays a normal process)."""
    trial = subprocess.run([sys.executable, '-c', 'import os; os.sched_setscheduler(0, '
                            f'os.SCHED_FIFO, os.sched_param({PRIORITY}))'], capture_output=True)
    return trial.returncode == 0


def _threads(pid):
    """``{tid: (name, policy, priority)}`` of process ``pid`` (/proc/PID/task/*/stat)."""
    threads = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{tid}/stat') as stream:
                stat = stream.read()
        except OSError:
            continue   # the thread ended meanwhile
        fields = stat[stat.rindex(')') + 2:].split()
        threads[int(tid)] = (stat[stat.index('(') + 1:stat.rindex(')')], int(fields[38]),
                             int(fields[37]))
    return threads


def _fresh_client_gets(ros_env, index, names):
    """One new participant (context and node) that gets one parameter of each of ``names``
    ({node: parameter}); returns ``{node: value or None}`` and is gone after."""
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = rclpy.create_node(f'fresh_client_{index}', context=context,
                             start_parameter_services=False)
    executor = make_executor(context=context)
    executor.add_node(node)
    values = {}
    try:
        for remote, name in names.items():
            client = AsyncParameterClient(node, remote)
            values[remote] = None
            if not client.wait_for_services(timeout_sec=ANSWER_S):
                continue
            # Sent again without an answer, as every client of the project does
            # (graph.parameters.answer): the first request of a new client can be dropped
            # before the server matched it.
            deadline = time.monotonic() + ANSWER_S
            while values[remote] is None and time.monotonic() < deadline:
                future = client.get_parameters([name])
                executor.spin_until_future_complete(future, timeout_sec=0.5)
                if future.done():
                    values[remote] = future.result().values[0].integer_value
                else:
                    future.cancel()
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return values


@pytest.mark.skipif(not _permitted(), reason='SCHED_FIFO is not permitted here')
def test_clients_that_join_later_get_answers_at_the_default_priority(ros_env, ros_node,
                                                                     processes, tmp_path):
    # A watchdog that tolerates a stalled virtual CPU: the episodes are here for the answers.
    started = launcher.start_graph(tmp_path, 'rtsched', ros_env, time_mode='realtime',
                                   controller={'feedback_timeout': 0.5})
    processes.extend(started)
    controller, plant = started[0], started[-1]
    launcher.wait_until(
        lambda: all('ready (realtime mode' in proc.read_log() for proc in (controller, plant)),
        120.0, 'the realtime controller and plant', processes=started)
    assert f'scheduling: SCHED_FIFO {PRIORITY}' in controller.read_log()
    threads = _threads(controller.pid)
    assert threads[controller.pid][1:] == (os.SCHED_FIFO, PRIORITY)
    # Fast DDS's threads too: the loop takes locks they hold (ehas_graph.runtime).
    middleware = {(policy, priority) for name, policy, priority in threads.values()
                  if name.startswith('dds.')}
    assert middleware == {(os.SCHED_FIFO, PRIORITY)}, threads
    # The simulated plant stays at normal priority (ehas_plant.plant_node.SIMULATOR_SCHEDULING).
    assert 'scheduling: SCHED_OTHER' in plant.read_log()
    assert _threads(plant.pid)[plant.pid][1] == os.SCHED_OTHER
    names = {'/rtsched/fuzzy_controller': 'realtime_priority',
             '/rtsched/plant': 'realtime_priority'}
    for index in range(FRESH_CLIENTS):
        assert _fresh_client_gets(ros_env, index, names) == {
            '/rtsched/fuzzy_controller': PRIORITY, '/rtsched/plant': 0}, f'fresh client {index}'
    # The main job's verification: a graph client that sets gains again after an episode and
    # a pause without spinning (its analysis), while the loops publish at 1 kHz.
    client = GraphClient(ros_node, 'rtsched')
    try:
        client.wait_for_graph(120.0)
        for index, gains in enumerate(GAINS):
            if index:
                time.sleep(PAUSE_S)
            client.set_gains(*gains)
            assert client.get_gains() == gains
            assert client.run_episode(duration=EPISODE_S).status == 'completed'
    finally:
        client.close()
    assert all(proc.is_running() for proc in started)


def test_a_realtime_node_without_the_permission_warns_once_and_runs_normally(ros_env, processes,
                                                                             tmp_path):
    if shutil.which('prlimit') is None or (os.geteuid() == 0 and shutil.which('setpriv') is None):
        pytest.skip('prlimit (and, as root, setpriv) are needed to take the permission away')
    # No realtime priority by rlimit, and as root no CAP_SYS_NICE either (both exec the node,
    # so the PID stays the node's).
    argv = ['prlimit', '--rtprio=0:0']
    if os.geteuid() == 0:
        argv += ['setpriv', '--bounding-set', '-sys_nice']
    argv += [sys.executable, '-m', 'ehas_fuzzy_controller.controller_node', '--ros-args',
             '-r', '__ns:=/noperm', '-p', 'time_mode:=realtime']
    proc = launcher.start_process(argv, tmp_path / 'controller.log', env=ros_env,
                                  description='controller without SCHED_FIFO permission')
    processes.append(proc)
    launcher.wait_until(lambda: 'fuzzy controller ready' in proc.read_log(), 120.0,
                        'the controller', processes=[proc])
    log = proc.read_log()
    warnings = [line for line in log.splitlines() if '[WARN]' in line]
    assert len(warnings) == 1, log
    assert f'SCHED_FIFO priority {PRIORITY} is not permitted' in warnings[0]
    assert 'running without it' in warnings[0]
    assert 'scheduling: SCHED_OTHER' in log
    assert _threads(proc.pid)[proc.pid][1] == os.SCHED_OTHER
