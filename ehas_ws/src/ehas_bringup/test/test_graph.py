"""The sim-mode node graph through GraphClient: lockstep equality, parameters, episodes, copies.

Two copies of the graph (namespaces /g1 and /g2, three node processes each, the real nodes with
their config files) run in one isolated ROS domain for the whole module. Episodes are 2 s, long
enough for the reference to move (the dig cycle starts at 1 s) and short enough for the suite.
"""
import io
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ehas_load_profile.scenario import sample
from ehas_bringup import launcher
from ehas_pso_tuner.errors import GraphError, TunerError
from ehas_pso_tuner.episode import run_episode_batch
from ehas_pso_tuner.graph.actuator import PlantActuator
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.graph.episode_run import run_episodes
from ehas_pso_tuner.graph.limits import EpisodeLimits
from ehas_bringup import param

DURATION = 2.0
REL_TOL = 1e-6
# Gains that make the 2 s episode differ visibly from the config defaults.
OTHER_GAINS = (2.0, 0.02, 2.0)


@pytest.fixture(scope='module')
def graphs(ros_env, ros_node, tmp_path_factory):
    """{namespace: (GraphClient, processes)} for /g1 and /g2."""
    started = {}
    try:
        for namespace in ('g1', 'g2'):
            # g1 with the lockstep pair on one CPU, g2 as started by default (any CPU).
            started[namespace] = (None, launcher.start_graph(
                tmp_path_factory.mktemp(namespace), namespace, ros_env,
                pin_cpu='auto' if namespace == 'g1' else None))
        for namespace, (_, procs) in started.items():
            client = GraphClient(ros_node, namespace, timeout=20.0)
            started[namespace] = (client, procs)
            client.wait_for_graph(timeout=60.0)
        yield started
    finally:
        for client, procs in started.values():
            if client is not None:
                client.close()
            launcher.stop_all(reversed(procs), timeout=5.0)


def assert_equal_to_ros_free(episode, reference):
    assert episode.status == 'completed' and reference.status == 'ok'
    assert abs(episode.itae - reference.itae) <= REL_TOL * reference.itae
    np.testing.assert_allclose(episode.position, reference.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(episode.command, reference.command, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(episode.reference, reference.reference)
    np.testing.assert_array_equal(episode.load, reference.load)


def test_lockstep_equals_ros_free_episode_and_repeats(graphs):
    client, _ = graphs['g1']
    settings = client.settings()
    reference = settings.run_ros_free(DURATION)
    first = client.run_episode(DURATION)
    assert first.steps == round(DURATION / settings.controller.control_period)
    assert first.itae > 0.0
    assert_equal_to_ros_free(first, reference)
    second = client.run_episode(DURATION)
    assert second.episode == first.episode + 1
    assert second.itae == first.itae
    np.testing.assert_array_equal(second.position, first.position)
    np.testing.assert_array_equal(second.command, first.command)


def test_a_stalled_controller_gets_the_state_again_and_the_episode_stays_exact(graphs):
    # SIGSTOP stands for a lost command or state: the plant sends the state again every
    # state_retransmit_interval (0.1 s), and the controller, once resumed, answers the copies it
    # still finds with the command it already computed, which the plant then drops.
    client, (controller, _, _) = graphs['g1']
    run = client.start_episode(DURATION)
    controller.send_signal(signal.SIGSTOP)
    try:
        # Ten intervals: on a loaded machine the plant's 10 ms timer may itself wait for a CPU
        # for most of them (0.5 s once gave a single re-send), and one re-send is the case.
        time.sleep(1.0)
    finally:
        controller.send_signal(signal.SIGCONT)
    episode = client.finish_episode(run)
    assert_equal_to_ros_free(episode, client.settings().run_ros_free(DURATION))
    # The plant's final status: re-sent states, and the repeated answers it dropped. How many
    # copies the stopped controller still finds depends on where the stop lands (best effort:
    # samples sent to a stopped reader can be lost, so there may be one answer and nothing to
    # drop); each repeated answer answers a re-sent copy.
    # test_node_support.py drops repeated commands deterministically.
    assert run.end_status['retransmissions'] >= 1, run.end_status
    assert run.end_status['repeated_commands'] <= run.end_status['retransmissions'], \
        run.end_status


def test_start_graph_can_put_the_lockstep_pair_on_one_cpu(graphs):
    import os
    cpu = launcher.lockstep_cpu()
    if cpu is None:
        pytest.skip('this process may use one CPU only: nothing to choose')
    controller, load_profile, plant = graphs['g1'][1]
    assert os.sched_getaffinity(controller.pid) == {cpu}
    assert os.sched_getaffinity(plant.pid) == {cpu}
    assert os.sched_getaffinity(load_profile.pid) == os.sched_getaffinity(0)


def test_gain_changes_applied_or_refused_unchanged(graphs):
    client, _ = graphs['g1']
    before = client.get_gains()
    try:
        client.set_gains(*OTHER_GAINS)
        assert client.get_gains() == OTHER_GAINS
        for bad, reason in (((-1.0, 0.02, 2.0), 'error_gain'),
                            ((math.nan, 0.02, 2.0), 'error_gain'),
                            ((2.0, 0.02, math.inf), 'output_gain')):
            with pytest.raises(GraphError, match=reason):
                client.set_gains(*bad)
            assert client.get_gains() == OTHER_GAINS
        with pytest.raises(GraphError, match='fuzzy_controller refused'):
            client.set_parameters('fuzzy_controller', error_gain='strong')
        with pytest.raises(GraphError, match='rule_table'):
            client.set_parameters('fuzzy_controller', rule_table='diagonal')
        with pytest.raises(GraphError, match='read-only|read_only|control_rate'):
            client.set_parameters('fuzzy_controller', control_rate=500.0)
        assert client.get_gains() == OTHER_GAINS
        # The changed gains are what the next episode runs with.
        settings = client.settings()
        assert (settings.controller.error_gain, settings.controller.output_gain) == (2.0, 2.0)
        assert_equal_to_ros_free(client.run_episode(DURATION), settings.run_ros_free(DURATION))
    finally:
        client.set_gains(*before)


def test_plant_parameter_change_reaches_the_episode(graphs):
    client, _ = graphs['g2']
    original = client.get_parameters('plant', ['leakage_opening'])['leakage_opening']
    try:
        client.set_plant_parameters(leakage_opening=235e-5)
        with pytest.raises(GraphError, match='leakage_opening'):
            client.set_plant_parameters(leakage_opening=-1.0)
        settings = client.settings()
        assert settings.plant_params.leakage_opening == 235e-5
        assert_equal_to_ros_free(client.run_episode(DURATION), settings.run_ros_free(DURATION))
    finally:
        client.set_plant_parameters(leakage_opening=original)


def run_param_cli(ros_env, *args):
    """The param tool as a user runs it (own process); returns (exit code, stdout, stderr)."""
    done = subprocess.run([sys.executable, '-m', 'ehas_bringup.param', *args],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    return done.returncode, done.stdout, done.stderr


def param_in_process(ros_node, *argv):
    """One ``param`` command through the test's node (the tool's code without its start-up)."""
    out, err = io.StringIO(), io.StringIO()
    code = param.execute(ros_node, param.build_parser().parse_args(['--timeout', '10', *argv]),
                         out, err)
    return code, out.getvalue(), err.getvalue()


def test_param_tool_against_the_real_controller(graphs, ros_env, ros_node):
    client, _ = graphs['g2']
    node = '/g2/fuzzy_controller'
    before = client.get_gains()
    try:
        code, out, err = run_param_cli(ros_env, 'set', node, 'error_gain', '3.5')
        assert (code, out.strip()) == (0, 'Set parameter successful'), err
        assert client.get_gains()[0] == 3.5
        code, out, err = run_param_cli(ros_env, 'set', node, 'error_gain', '-3.5')
        assert code == 1 and err.startswith('Setting parameter failed'), (out, err)
        # Non-finite, a string and an integer (YAML typing) are refused as well.
        for value in ('.nan', 'strong', '3'):
            code, out, err = param_in_process(ros_node, 'set', node, 'error_gain', value)
            assert code == 1 and err.startswith('Setting parameter failed'), (value, out, err)
        code, out, _ = param_in_process(ros_node, 'get', node, 'error_gain')
        assert out.strip() == 'Double value is: 3.5'
        code, out, _ = param_in_process(ros_node, 'describe', node, 'error_gain')
        assert code == 0 and 'Min value: 0.0' in out and 'KI' in out
    finally:
        client.set_gains(*before)


def test_running_episodes_report_their_progress(graphs):
    one, _ = graphs['g1']
    calls = []
    (episode,) = run_episodes([one], DURATION, progress=lambda *call: calls.append(call))
    assert episode.ok
    steps = round(DURATION / 1e-3)
    assert calls and {total for _, total in calls} == {steps}
    assert all(0 <= done <= steps for done, _ in calls) and calls[-1][0] == steps


def test_two_copies_at_once_equal_the_batch_evaluator(graphs):
    one, _ = graphs['g1']
    two, _ = graphs['g2']
    defaults = one.get_gains()
    try:
        two.set_gains(*OTHER_GAINS)
        episodes = run_episodes([one, two], DURATION)
    finally:
        two.set_gains(*defaults)
    assert [e.namespace for e in episodes] == ['g1', 'g2']
    settings = one.settings()
    time, reference, load = sample(settings.scenario, settings.controller.control_period,
                                   DURATION)
    batch, status = run_episode_batch(
        np.tile(settings.plant_params.to_vector(), (2, 1)), np.array([defaults, OTHER_GAINS]),
        reference, load, settings.controller.control_period, settings.n_substeps,
        settings.controller.rules, settings.controller.output_limit)
    assert list(status) == [0, 0] and batch[0] != batch[1]
    np.testing.assert_allclose([e.itae for e in episodes], batch, rtol=REL_TOL, atol=0.0)


def test_clean_shutdown_of_the_graph(graphs):
    client, procs = graphs['g1']
    controller = procs[0]
    for proc in reversed(procs):
        proc.send_signal(signal.SIGINT)
    codes = [proc.popen.wait(10.0) for proc in procs]
    assert codes == [0, 0, 0], [p.read_log()[-2000:] for p in procs]
    assert 'shutdown: 0 V published' in controller.read_log()
    assert not any(proc.is_running() for proc in procs)


def test_episode_limits_validate_and_name_the_violation():
    limits = EpisodeLimits(error_limit=0.01, min_position=0.0, max_position=0.3)
    assert limits.violation(0.10, 0.105) == ''
    assert limits.violation(0.10, 0.12).startswith('error_limit')
    assert limits.violation(0.30, 0.31).startswith('stroke_limit')
    assert limits.violation(0.10, math.nan).startswith('stroke_limit')
    for bad in (dict(error_limit=0.0), dict(error_limit=math.nan),
                dict(min_position=0.2, max_position=0.1), dict(max_position='far')):
        with pytest.raises(TunerError, match=next(iter(bad))):
            EpisodeLimits(**bad)


class _FinishedPlant(PlantActuator):
    """A plant that already announced 'completed' after ``steps`` steps (no subscription)."""

    def __init__(self, client, steps=4):
        self.client = client
        self.steps = steps

    def latest_status(self, episode=None, states=None):
        return {'status': 'completed', 'episode': episode, 'steps': self.steps, 'reason': ''} \
            if 'completed' in states else None


class _FinishedSimClient:
    """What EpisodeRun needs of a GraphClient whose plant already announced 'completed'."""

    namespace = 'late'
    record_command_and_load = True
    mode = 'sim'

    def __init__(self):
        self.triggered = []
        self.gains = None
        self._recorder = None
        self.actuator = _FinishedPlant(self)
        import rclpy.logging
        self.node = type('Node', (), {'get_logger': staticmethod(
            lambda: rclpy.logging.get_logger('late_client'))})()

    def set_gains(self, *gains):
        self.gains = gains

    def trigger(self, service):
        self.triggered.append(service)

    def stop_recording(self):
        self.stopped = True


class _FinishedRealtimeClient(_FinishedSimClient):
    """A realtime GraphClient whose controller reported ``controller`` (a list of (stamp ns,
    values)) on /diagnostics; its clock reads ``now_ns``."""

    mode = 'realtime'

    def __init__(self, controller=(), now_ns=10**12):
        from ehas_pso_tuner.graph.loop_report import NodeStatuses
        super().__init__()
        self.loop_reports = NodeStatuses('/late/')
        for stamp, values in controller:
            self.loop_reports.add(stamp, '/late/fuzzy_controller', 'OK', '', values)
        clock = type('Clock', (), {'now': staticmethod(
            lambda: type('Time', (), {'nanoseconds': now_ns})())})()
        self.node.get_clock = lambda: clock


#: The controller's report after an episode: armed, its latency over the episode.
ARMED_REPORT = {'armed': 'True', 'disarm_cause': '', 'disarm_reason': '',
                'feedback_timeout': 0.05,
                'episode_sample_to_command_median_s': 4e-4,
                'episode_sample_to_command_p99_s': 1.2e-3,
                'episode_sample_to_command_max_s': 2e-3,
                'episode_sample_to_command_samples': 10,
                'episode_sample_to_command_negative': 0}


def test_a_sim_episode_that_completed_before_its_samples_were_checked_still_aborts():
    # The lockstep may finish before this client looked at its samples; the record must end
    # with the limit the batch episode stops at, not as a completed episode.
    from ehas_pso_tuner.graph.episode_run import EpisodeRun
    from ehas_pso_tuner.graph.recording import Recording
    period_ns = 1_000_000
    for bad_step, expected in ((None, 'completed'), (2, 'error_limit')):
        client = _FinishedSimClient()
        recorder = Recording()
        run = EpisodeRun(client, {'episode': 3, 'control_period': 1e-3, 'start_time_ns': 0,
                                   'mode': 'sim'}, 4e-3, EpisodeLimits(error_limit=0.005),
                          (1.0, 2.0, 3.0), recorder)
        for k in range(4):
            if k == 2:
                # The 'completed' status is here, the last two steps are still on the way.
                assert run.poll() is False
            stamp = k * period_ns
            position = 0.05 + (0.01 if k == bad_step else 0.0)
            recorder.put(recorder.state, stamp, (position, 0.0, 0.0))
            recorder.unchecked.append(stamp)
            recorder.put(recorder.reference, stamp, (0.05, 0.0))
            recorder.put(recorder.command, stamp, 0.0)
            recorder.put(recorder.load, stamp, 0.0)
        assert run.poll() is True
        episode = run.result()
        assert episode.status == expected
        if bad_step is None:
            assert math.isfinite(episode.itae) and client.gains is None
        else:
            assert math.isinf(episode.itae) and client.gains == (1.0, 2.0, 3.0)
            assert client.triggered == ['load_profile/reset', 'plant/reset']


def test_repeated_samples_are_recorded_once_and_conflicting_ones_abort_the_record():
    # A re-sent state and the controller's repeated answer carry the same values.
    from ehas_pso_tuner.graph.episode_run import EpisodeRun
    from ehas_pso_tuner.graph.recording import Recording
    for conflict in (False, True):
        recorder = Recording()
        run = EpisodeRun(_FinishedSimClient(), {'episode': 3, 'control_period': 1e-3,
                                                 'start_time_ns': 0, 'mode': 'sim'},
                          4e-3, EpisodeLimits(), (1.0, 2.0, 3.0), recorder)
        for k in range(4):
            stamp = k * 1_000_000
            for copy in range(1 if k != 1 else 2):
                recorder.put(recorder.state, stamp, (0.05 + 0.001 * k, 0.0, 0.0))
                recorder.unchecked.append(stamp)
                recorder.put(recorder.command, stamp, 1.0 + (copy if conflict else 0.0))
            recorder.put(recorder.reference, stamp, (0.05, 0.0))
            recorder.put(recorder.load, stamp, 0.0)
        assert run.poll() is True
        if conflict:
            with pytest.raises(GraphError, match='1 samples arrived twice with the same stamp '
                                                 'and different values'):
                run.result()
        else:
            episode = run.result()
            assert episode.status == 'completed' and episode.steps == 4
            np.testing.assert_array_equal(episode.command, [1.0] * 4)
            assert episode.itae == pytest.approx(sum(
                k * 1e-3 * 0.001 * k * 1e-3 for k in range(4)))


def test_a_starved_realtime_episode_reports_the_steps_that_ran_and_is_degraded():
    # The bug: "completed: 10000 steps" while the plant integrated 2195.
    from ehas_pso_tuner.graph.episode_run import EpisodeRun
    from ehas_pso_tuner.graph.recording import Recording
    client = _FinishedRealtimeClient([(10**12, ARMED_REPORT)])
    client.actuator = _FinishedPlant(client, steps=3)   # a realtime plant starved of CPU
    recorder = Recording()
    run = EpisodeRun(client, {'episode': 5, 'control_period': 1e-3, 'start_time_ns': 0,
                              'mode': 'realtime'}, 10e-3, EpisodeLimits(), None, recorder)
    for stamp in (0, 4_000_000, 9_000_000):
        recorder.put(recorder.state, stamp, (0.05, 0.0, 0.0))
        recorder.put(recorder.reference, stamp, (0.05, 0.0))
        recorder.latest_reference = (stamp, 0.05)
    recorder.command_stamps += [0, 0, 4_000_000, 4_000_000, 9_000_000, 9_000_000]
    assert run.poll() is True
    episode = run.result()
    assert episode.status == 'completed' and episode.steps == 3 and episode.time.size == 10
    assert episode.executed_steps == {'plant': 3, 'fuzzy_controller': 6, 'actuator/state': 3}
    assert episode.missed_fraction == pytest.approx(0.7) and episode.degraded
    assert episode.summary().startswith(
        'episode 5 completed: 3 of 10 steps (plant 3, fuzzy_controller 6, actuator/state 3); '
        'DEGRADED: 70.0% of the periods missed (more than 1%), ITAE')


def test_realtime_limits_compare_each_sample_with_the_reference_of_its_stamp():
    # A client that falls behind takes a burst of samples at once: the newest reference is then
    # 9 ms ahead of the oldest sample, 9 mm on this 1 m/s ramp, and would abort a perfect track.
    from ehas_pso_tuner.graph.episode_run import EpisodeRun
    from ehas_pso_tuner.graph.recording import Recording
    period_ns = 1_000_000
    for offset, expected in ((0.0, ''), (2e-3, 'error_limit')):
        client = _FinishedRealtimeClient()
        recorder = Recording()
        run = EpisodeRun(client, {'episode': 4, 'control_period': 1e-3, 'start_time_ns': 0,
                                  'mode': 'realtime'}, 10e-3, EpisodeLimits(error_limit=1e-3),
                         None, recorder)
        for k in range(10):
            recorder.put(recorder.reference, k * period_ns, (k * 1e-3, 1.0))
            recorder.latest_reference = (k * period_ns, k * 1e-3)
        for k in range(10):
            # Measured half a period after the reference sample, off the ramp by ``offset``.
            stamp = k * period_ns + period_ns // 2
            recorder.put(recorder.state, stamp, (k * 1e-3 + (offset if k == 3 else 0.0),
                                                 0.0, 0.0))
            recorder.unchecked.append(stamp)
        run.poll()
        assert run.abort_status == expected, run.abort_reason
        # Every sample was checked, or the check stopped at the bad one.
        assert len(recorder.unchecked) == (0 if not expected else 10 - 4)


@pytest.mark.parametrize('pin_cpu', [True, 1.0, 'last', 4096, -1])
def test_start_graph_refuses_a_bad_pin_cpu_before_starting_anything(tmp_path, pin_cpu):
    with pytest.raises(GraphError, match="pin_cpu=.* is not allowed: use 'auto', None or one of"):
        launcher.start_graph(tmp_path, pin_cpu=pin_cpu)
    assert not list(tmp_path.iterdir())


def _disarmed(cause, reason, feedback_timeout):
    return {**ARMED_REPORT, 'armed': 'False', 'disarm_cause': cause, 'disarm_reason': reason,
            'feedback_timeout': feedback_timeout}


@pytest.mark.parametrize('cause, feedback_timeout, error_at, expected', [
    # The controller's watchdog fired, but this client's record has no silence that long: the
    # controller's own view (its stall or its way from the actuator).
    ('watchdog', 0.05, None, 'watchdog_disarm'),
    # The record has the same silence: the feedback stopped.
    ('watchdog', 1e-3, None, 'driver_silence'),
    ('feedback', 0.05, None, 'watchdog_disarm'),
    ('request', 0.05, None, 'interrupted'),
    # The 0 V after the disarm broke the error limit later: the disarm ended the episode.
    ('watchdog', 0.05, 8, 'watchdog_disarm'),
])
def test_a_realtime_episode_names_the_controllers_disarm(cause, feedback_timeout, error_at,
                                                          expected):
    from ehas_pso_tuner.graph.episode_run import EpisodeRun
    from ehas_pso_tuner.graph.recording import Recording
    period_ns = 1_000_000
    reason = f'the {cause} reason'
    client = _FinishedRealtimeClient(
        [(5 * period_ns, _disarmed(cause, reason, feedback_timeout)),
         (10**12, _disarmed(cause, reason, feedback_timeout))])
    recorder = Recording()
    run = EpisodeRun(client, {'episode': 6, 'control_period': 1e-3, 'start_time_ns': 0,
                              'mode': 'realtime'}, 10e-3, EpisodeLimits(error_limit=1e-3),
                     (1.0, 2.0, 3.0), recorder)
    # Feedback until 3 ms (and at 8 ms, when the limit is broken there).
    for k in [0, 1, 2, 3] + ([error_at] if error_at else []):
        stamp = k * period_ns
        recorder.put(recorder.reference, stamp, (0.05, 0.0))
        recorder.latest_reference = (stamp, 0.05)
        recorder.put(recorder.state, stamp, (0.05 + (0.01 if k == error_at else 0.0), 0.0, 0.0))
        if error_at:
            recorder.unchecked.append(stamp)
    if error_at:
        run._check_limits()
        assert run.abort_status == 'error_limit'
    assert run.poll() is True
    episode = run.result()
    assert episode.ending == episode.status == expected and not episode.ok
    assert math.isinf(episode.itae)
    assert episode.reason == f'{expected}: fuzzy_controller disarmed ({cause}): {reason}'
    # The client aborted at once: the last good gains back, the reference held at the start.
    assert client.gains == (1.0, 2.0, 3.0) and 'load_profile/reset' in client.triggered
    assert episode.latency['sample_to_command'] == {
        'median_s': 4e-4, 'p99_s': 1.2e-3, 'max_s': 2e-3, 'samples': 10, 'negative': 0}
    assert f'({expected})' not in episode.summary() and episode.summary().startswith(
        f'episode 6 {expected}:')


@pytest.mark.parametrize('reason, ending', [('reset', 'interrupted'),
                                            ('shutdown', 'interrupted'),
                                            ('the plant state became non-finite', 'aborted')])
def test_a_plant_abort_is_interrupted_only_when_someone_stopped_it(reason, ending):
    from ehas_pso_tuner.graph.episode_run import EpisodeRun
    from ehas_pso_tuner.graph.recording import Recording

    class _AbortedPlant(_FinishedPlant):
        def latest_status(self, episode=None, states=None):
            latency = {'sample_to_apply': {'median_s': 1e-3, 'p99_s': 2e-3, 'max_s': 3e-3,
                                           'samples': 9, 'negative': 0},
                       'arrival_to_apply': None}
            return {'status': 'aborted', 'episode': episode, 'steps': 2, 'reason': reason,
                    'latency': latency} if 'aborted' in states else None

    client = _FinishedRealtimeClient([(10**12, ARMED_REPORT)])
    client.actuator = _AbortedPlant(client)
    run = EpisodeRun(client, {'episode': 7, 'control_period': 1e-3, 'start_time_ns': 0,
                              'mode': 'realtime'}, 10e-3, EpisodeLimits(), None, Recording())
    assert run.poll() is True
    episode = run.result()
    assert episode.status == 'aborted' and episode.ending == ending
    assert episode.latency['sample_to_apply']['samples'] == 9
    assert episode.latency['arrival_to_apply'] is None
    assert episode.summary().startswith(
        'episode 7 aborted: ' if ending == 'aborted' else f'episode 7 aborted ({ending}): ')


def test_a_disarm_after_the_realtime_window_ends_nothing():
    # The controller stopped (disarm cause 'stopped') after the window, before this client saw
    # the plant's 'completed': the episode completed.
    from ehas_pso_tuner.graph.episode_run import EpisodeRun
    from ehas_pso_tuner.graph.recording import Recording
    client = _FinishedRealtimeClient([(20_000_000, _disarmed('stopped', 'stopped', 0.05)),
                                      (10**12, ARMED_REPORT)])
    recorder = Recording()
    run = EpisodeRun(client, {'episode': 8, 'control_period': 1e-3, 'start_time_ns': 0,
                              'mode': 'realtime'}, 10e-3, EpisodeLimits(), None, recorder)
    for stamp in range(0, 10_000_000, 1_000_000):
        recorder.put(recorder.state, stamp, (0.05, 0.0, 0.0))
        recorder.put(recorder.reference, stamp, (0.05, 0.0))
        recorder.latest_reference = (stamp, 0.05)
    run._check_controller()
    assert run.end_status is None
    assert run.poll() is True
    episode = run.result()
    assert episode.status == episode.ending == 'completed' and episode.ok


def test_a_closed_clients_recorder_takes_nothing_when_a_queued_drain_still_runs(ros_node):
    # The events executor may still run a drain event queued before close() destroyed the
    # timer; it then took from destroyed subscriptions (RCLError in a later test's client).
    client = GraphClient(ros_node, 'closed_client')
    recorder = client._recorder
    assert recorder.poll() == 0
    client.close()
    assert recorder.poll() == 0
