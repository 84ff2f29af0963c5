"""Benchmarks of the ROS 2 node graph (registered in scripts/bench.py).

Every graph runs in its own isolated ROS domain (ehas_bringup.launcher), each node in its own
process, and every process is stopped by its PID.

* :func:`lockstep_figures`: ``lockstep_realtime_factor`` (simulated seconds per wall second of a
  20 s sim-mode episode at 1 kHz, from ``plant/start_episode`` to the ``completed`` status, with
  no recorder attached, every node free to use every CPU as ``run_sim.sh`` and
  ``launcher.start_graph`` start them by default), ``lockstep_realtime_factor_pinned`` (the
  same graph with the plant and the controller on one CPU, as ``run_sim.sh --pin-cpu auto``),
  ``lockstep_speedup_vs_naive_pingpong`` and
  ``graph_vs_batch_itae_rel_diff`` (a recorded episode of the same graph against
  ``episode.run_episode`` with the same settings; sim mode is deterministic, so all graph
  episodes are the same episode); then the same figures with the suffix ``_composed`` for the
  sim graph's fast path, the plant and the controller in one process.
* :func:`realtime_figures`: ``realtime_period_jitter_p99_us``, ``realtime_missed_periods``
  and ``realtime_missed_period_fraction`` of the controller's 1 kHz timer over 30 s in
  realtime mode, then ``realtime_missed_period_fraction_loaded`` (and the loaded p99) over 30 s
  more with one CPU burner; the controller runs with ``REALTIME_CONTROLLER`` (SCHED_FIFO 80 and
  mlockall where permitted), the plant with the realtime default (SCHED_FIFO 50 and mlockall;
  normal scheduling before issue 21).
* :func:`startup_figures`: ``graph_startup_s``, from launching ``scripts/run_sim.sh --episode``
  to the first valve command (the first control step).
* :func:`codec_figures`: per-sample cost of the lockstep CDR codecs of
  :mod:`ehas_graph.messages` against rclpy's serializer (in-process, no graph).
"""
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import rclpy
from rclpy.context import Context
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from ehas_fuzzy_controller.safety import ControllerSettings
from ehas_graph import contract
from ehas_graph.contract import qos
from ehas_graph.messages import JointReader, JointStateLayout
from ehas_graph.runtime import make_executor
from ehas_graph.stamps import seconds_to_ns
from ehas_load_profile.scenario import ExcavatorScenario
from ehas_plant.parameters import PlantParameters
from ehas_bringup import launcher
from ehas_graph import ros_domain
from ehas_pso_tuner.episode import run_episode
from ehas_pso_tuner.errors import GraphError
from ehas_pso_tuner.graph.client import arm_may_succeed_later

import pingpong

#: Gains of the benchmark episodes (KI 1/m, KP s/m, KU V): a controller that tracks the default
#: scenario, so the episode exercises the whole stroke.
GAINS = dict(error_gain=20.0, error_rate_gain=0.5, output_gain=2.0)
EPISODE_DURATION = 20.0
#: Realtime measurement window (s): three of the controller's 10 s timing reports.
REALTIME_WINDOW = 30.0
#: The realtime controller's process settings in the benchmark (ignored by a controller that
#: does not declare them, so the same benchmark measures older code).
REALTIME_CONTROLLER = dict(realtime_priority=80, lock_memory=True)
REPO = Path(__file__).resolve().parents[1]
_TIMING = re.compile(r'timing: (\d+) periods, interval jitter p99 ([0-9.]+) us, max ([0-9.]+) '
                     r'us, missed periods (\d+)')


class _Client:
    """Minimal episode client in its own context: status, triggers, optional recording."""

    def __init__(self, env):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node('graph_bench_client', context=self.context)
        self.executor = make_executor(context=self.context)
        self.executor.add_node(self.node)
        self.statuses = []
        self.node.create_subscription(
            String, contract.STATUS_TOPIC,
            lambda m: self.statuses.append(contract.decode_status(m.data)), qos('status'))
        self.recording = None

    def record(self):
        """Record states and references (stamp ns -> position m) from now on.

        Raw samples decoded by the lockstep's CDR reader on the events executor (a few us a
        sample), so the recorder keeps up with the lockstep. A state the plant re-sent is kept
        once (same stamp).
        """
        self.recording = {contract.STATE_TOPIC: {}, contract.REFERENCE_TOPIC: {}}
        for topic, table in self.recording.items():
            reader = JointReader(contract.PISTON_JOINT, 'position',
                                 (1, 1, 1) if topic == contract.STATE_TOPIC else (1, 1, 0))

            def put(data, table=table, reader=reader):
                stamp, position = reader.read(data)
                table[stamp] = position
            self.node.create_subscription(JointState, topic, put, qos('recorded'), raw=True)

    def spin_until(self, predicate, timeout, what, processes=(), progress=None):
        deadline = time.monotonic() + timeout
        while not predicate():
            for proc in processes:
                if not proc.is_running():
                    raise GraphError(f'{proc.description} exited while waiting for {what}:\n'
                                     f'{proc.read_log()[-2000:]}')
            if time.monotonic() > deadline:
                got = f' (got {progress()})' if progress else ''
                raise GraphError(f'timed out after {timeout} s waiting for {what}{got}')
            self.executor.spin_once(timeout_sec=0.05)

    def trigger(self, service, processes=()):
        client = self.node.create_client(Trigger, service)
        self.spin_until(client.service_is_ready, 60.0, service, processes)
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done, 10.0, f'{service} to answer', processes)
        if not future.result().success:
            raise GraphError(f'{service}: {future.result().message}')

    def arm(self, processes):
        """Arm the controller if it has an arming service (realtime mode, docs/driver.md)."""
        client = self.node.create_client(SetBool, 'fuzzy_controller/arm')
        if not client.wait_for_service(timeout_sec=5.0):
            return
        deadline = time.monotonic() + 10.0
        while True:
            future = client.call_async(SetBool.Request(data=True))
            self.spin_until(future.done, 10.0, 'fuzzy_controller/arm to answer', processes)
            message = future.result().message
            if future.result().success:
                return
            if not arm_may_succeed_later(message) or time.monotonic() > deadline:
                raise GraphError(f'fuzzy_controller/arm: {message}')
            retry = time.monotonic() + 0.05
            self.spin_until(lambda: time.monotonic() > retry, 1.0, 'an arming retry', processes)

    def episode(self, processes, arm=False):
        """Reset and run one episode; return (final status, wall seconds start -> end)."""
        for service in ('fuzzy_controller/reset', 'load_profile/reset', 'plant/reset'):
            self.trigger(service, processes)
        if arm:
            self.arm(processes)
        self.spin_until(lambda: self.statuses and self.statuses[-1]['status'] == 'ready', 10.0,
                        'the ready status', processes)
        number = self.statuses[-1]['episode']
        start = time.monotonic()
        self.trigger('plant/start_episode', processes)
        self.spin_until(lambda: self.statuses[-1]['episode'] == number
                        and self.statuses[-1]['status'] in ('completed', 'aborted'),
                        600.0, f'the end of episode {number}', processes)
        wall = time.monotonic() - start
        status = self.statuses[-1]
        if status['status'] != 'completed':
            raise GraphError(f'episode {number} aborted: {status["reason"]}')
        return status, wall

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _start_graph(env, log_dir, mode, duration, controller=None, composed=False):
    return launcher.start_graph(log_dir, env=env, time_mode=mode,
                                controller=dict(GAINS, **(controller or {})),
                                plant={'episode_duration': duration}, composed=composed)


def _set_affinity(process, cpus):
    # Every thread: the DDS threads exist already, and a new affinity applies per thread.
    for task in Path(f'/proc/{process.pid}/task').iterdir():
        os.sched_setaffinity(int(task.name), cpus)


def _recorded_itae(client, processes):
    """ITAE of one recorded episode of the graph (m s^2): references and states as received."""
    client.record()
    recorded, _ = client.episode(processes)
    steps = recorded['steps_total']
    client.spin_until(lambda: all(len(t) >= steps for t in client.recording.values()),
                      60.0, 'the recorder to receive every sample', processes,
                      progress=lambda: {topic: len(table) for topic, table
                                        in client.recording.items()})
    states = client.recording[contract.STATE_TOPIC]
    references = client.recording[contract.REFERENCE_TOPIC]
    period_ns = seconds_to_ns(recorded['control_period'])
    itae = 0.0
    for k in range(steps):
        stamp = recorded['start_time_ns'] + k * period_ns
        itae += (k * recorded['control_period']) * abs(references[stamp] - states[stamp]) \
            * recorded['control_period']
    return itae


def _composed_figures(expected):
    """Period and equality of the composed lockstep pair (``start_graph(composed=True)``)."""
    env = ros_domain.isolated_ros_env()
    log_dir = Path(tempfile.mkdtemp(prefix='graph_bench_composed_'))
    processes = _start_graph(env, log_dir, 'sim', EPISODE_DURATION, composed=True)
    client = _Client(env)
    try:
        status, wall = client.episode(processes)
        itae = _recorded_itae(client, processes)
    finally:
        client.close()
        launcher.stop_all(processes)
    return status, wall, abs(itae - expected) / expected


def lockstep_figures():
    """Realtime factor of the sim lockstep and equality with the ROS-free episode.

    Returns
    -------
    list of (str, float, str)
        ``lockstep_realtime_factor`` (x), ``lockstep_period_us`` (wall us per control period),
        ``lockstep_realtime_factor_pinned`` (x, plant and controller on one CPU; absent with
        a single allowed CPU),
        ``graph_vs_batch_itae_rel_diff`` (1), ``pingpong_round_trip_us`` (a plain rclpy
        Float64 ping-pong between two processes, :mod:`pingpong`, measured right after the
        episodes) and ``lockstep_speedup_vs_naive_pingpong`` (that round trip over
        ``lockstep_period_us``: one lockstep step is the same two hops; goal >= 2); the same
        three with the suffix ``_composed`` for the composed lockstep pair (plant and controller
        in one process, ``start_graph(composed=True)``), measured after the separate graph
        has stopped.
    """
    expected = run_episode(PlantParameters(), ControllerSettings(**GAINS).gains,
                           ExcavatorScenario(), duration=EPISODE_DURATION).itae
    env = ros_domain.isolated_ros_env()
    log_dir = Path(tempfile.mkdtemp(prefix='graph_bench_lockstep_'))
    processes = _start_graph(env, log_dir, 'sim', EPISODE_DURATION)
    client = _Client(env)
    try:
        status, wall = client.episode(processes)
        cpu = launcher.lockstep_cpu()
        pinned = pinned_wall = None
        if cpu is not None:
            for process in (processes[0], processes[2]):
                _set_affinity(process, {cpu})
            pinned, pinned_wall = client.episode(processes)
            for process in (processes[0], processes[2]):
                _set_affinity(process, os.sched_getaffinity(0))
        itae = _recorded_itae(client, processes)
    finally:
        client.close()
        launcher.stop_all(processes)
    composed, composed_wall, composed_diff = _composed_figures(expected)
    period_us = wall / status['steps'] * 1e6
    composed_period_us = composed_wall / composed['steps'] * 1e6
    round_trip = pingpong.round_trip_us()
    return [('lockstep_realtime_factor', status['sim_time'] / wall, 'x'),
            ('lockstep_period_us', period_us, 'us'),
            ('pingpong_round_trip_us', round_trip, 'us'),
            ('lockstep_speedup_vs_naive_pingpong', round_trip / period_us, 'x'),
            *([] if pinned is None else [
                ('lockstep_realtime_factor_pinned', pinned['sim_time'] / pinned_wall, 'x')]),
            ('graph_vs_batch_itae_rel_diff', abs(itae - expected) / expected, '1'),
            ('lockstep_realtime_factor_composed', composed['sim_time'] / composed_wall, 'x'),
            ('lockstep_period_us_composed', composed_period_us, 'us'),
            ('lockstep_speedup_vs_naive_pingpong_composed', round_trip / composed_period_us,
             'x'),
            ('graph_vs_batch_itae_rel_diff_composed', composed_diff, '1')]


def _realtime_window(burner):
    env = ros_domain.isolated_ros_env()
    log_dir = Path(tempfile.mkdtemp(prefix='graph_bench_realtime_'))
    processes = _start_graph(env, log_dir, 'realtime', REALTIME_WINDOW, REALTIME_CONTROLLER)
    client = _Client(env)
    burn = None
    try:
        if burner:
            burn = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
        client.episode(processes, arm=True)
        time.sleep(1.0)   # the controller's third 10 s report has been written
    finally:
        if burn is not None:
            burn.kill()
            burn.wait()
        client.close()
        launcher.stop_all(processes)
    windows = round(REALTIME_WINDOW / 10.0)
    reports = _TIMING.findall(processes[0].read_log())[:windows]
    if len(reports) < windows:
        raise GraphError(f'{len(reports)} timing reports in {processes[0].log_path}, '
                         f'{windows} needed')
    periods = sum(int(r[0]) for r in reports)
    missed = sum(int(r[3]) for r in reports)
    return (periods, missed, max(float(r[1]) for r in reports),
            max(float(r[2]) for r in reports))


def realtime_figures():
    """Jitter and missed periods of the controller's timer in realtime mode, 30 s idle and 30 s
    with one CPU burner (a busy Python loop).

    The controller logs a timing report every 10 s; the first three are combined: periods and
    missed periods are summed, the jitter maximum is the largest, and the p99 is the largest of
    the three 10 s p99 values (an upper bound of the 30 s p99). The missed fraction is missed
    periods over the periods that were due (executed + missed).

    Returns
    -------
    list of (str, float, str)
        ``realtime_period_jitter_p99_us`` (us), ``realtime_period_jitter_max_us`` (us),
        ``realtime_missed_periods`` (periods in the window), ``realtime_missed_period_fraction``
        (1), ``realtime_period_jitter_p99_us_loaded`` (us) and
        ``realtime_missed_period_fraction_loaded`` (1).
    """
    periods, missed, p99, worst = _realtime_window(burner=False)
    loaded_periods, loaded_missed, loaded_p99, _ = _realtime_window(burner=True)
    return [('realtime_period_jitter_p99_us', p99, 'us'),
            ('realtime_period_jitter_max_us', worst, 'us'),
            ('realtime_missed_periods', float(missed), f'periods of {periods + missed}'),
            ('realtime_missed_period_fraction', missed / (periods + missed), '1'),
            ('realtime_period_jitter_p99_us_loaded', loaded_p99, 'us'),
            ('realtime_missed_period_fraction_loaded',
             loaded_missed / (loaded_periods + loaded_missed), '1')]


def startup_figures():
    """Time from launching ``scripts/run_sim.sh --episode`` to the first control step.

    Returns
    -------
    list of (str, float, str)
        ``graph_startup_s`` (s).
    """
    env = ros_domain.isolated_ros_env()
    log_dir = Path(tempfile.mkdtemp(prefix='graph_bench_startup_'))
    client = _Client(env)
    commands = []
    client.node.create_subscription(
        JointState, contract.VALVE_COMMAND_TOPIC, lambda m: commands.append(time.monotonic()),
        qos('recorded'))
    start = time.monotonic()
    script = subprocess.Popen(
        ['bash', str(REPO / 'scripts' / 'run_sim.sh'), '--episode', '--duration', '1',
         '--log-dir', str(log_dir), '--ki', str(GAINS['error_gain']),
         '--kp', str(GAINS['error_rate_gain']), '--ku', str(GAINS['output_gain'])],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = start + 120.0
        while not commands and time.monotonic() < deadline and script.poll() is None:
            client.executor.spin_once(timeout_sec=0.01)
        if not commands:
            raise GraphError(f'no valve command after launching run_sim.sh (logs in {log_dir})')
        startup = commands[0] - start
        script.wait(timeout=120.0)
    finally:
        if script.poll() is None:
            os.kill(script.pid, signal.SIGINT)
            script.wait(timeout=30.0)
        client.close()
    return [('graph_startup_s', startup, 's')]


def codec_figures(repeats=20000):
    """Cost of one actuator/state sample through the CDR codecs and through rclpy.

    Returns
    -------
    list of (str, float, str)
        ``cdr_encode_us`` / ``rclpy_serialize_us`` (us per one-joint JointState) and
        ``cdr_read_us`` / ``rclpy_deserialize_us`` (us per decoded sample); best of 5.
    """
    from rclpy.serialization import deserialize_message, serialize_message
    layout = JointStateLayout(['piston'], (1, 1, 1))
    reader = JointReader('piston', 'position', (1, 1, 1))
    message = JointState(name=['piston'], position=[0.1], velocity=[0.2], effort=[300.0])
    data = serialize_message(message)
    cases = (('cdr_encode_us', lambda: layout.encode(123_456_789_012, 0.1, 0.2, 300.0)),
             ('rclpy_serialize_us', lambda: serialize_message(message)),
             ('cdr_read_us', lambda: reader.read(data)),
             ('rclpy_deserialize_us', lambda: deserialize_message(data, JointState)))
    return [(name, min(timeit.repeat(call, number=repeats, repeat=5)) / repeats * 1e6, 'us')
            for name, call in cases]
