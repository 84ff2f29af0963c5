"""Driver swap: the unchanged controller node against the reference driver (real time).

The reference driver (``ehas_plant.reference_driver``) stands in for a real cylinder driver as
docs/driver.md describes it: it subscribes to ``actuator/valve_command`` (effort[0] in V),
integrates an emulated valve-cylinder (``ehas_plant.driver_support.EmulatedCylinder``, a
velocity lag) on the wall clock, and publishes ``actuator/state`` stamped with the sampling time
at 500 Hz (the controller runs at 1 kHz; the load profile publishes at 250 Hz: both keep this
test's CPU share small). No plant node runs, so the episode is a window of wall time started
with ``load_profile/start_episode``. Its ``fault`` parameter injects the feedback faults.

Gains and bound: velocity_gain 5 mm/s per V and tau 20 ms are a small valve-cylinder (the
project's plant at 10 V moves about 47 mm/s unloaded). KI=30 1/m, KP=3 s/m, KU=0.2 V were chosen
offline (same fuzzy_pi_step, emulator in a loop) for robustness to latency: on the dig cycle
below (50 mm out in 4 s) the peak error is 0.7 mm with one period of feedback delay and 1.1 mm
with 50 ms. On this shared 2-core machine the controller's 1 kHz timer was measured missing
up to half of its periods with gaps of 0.1 s, so the real-time bound is 5 mm (10 % of the
travel) peak and 2 mm over the last 0.5 s: loose for jitter, yet a controller that does not
track (KU = 1e-4 below) misses it by an order of magnitude.

The driver starts at 0.20 m, 0.15 m from the scenario's start (0.05 m): the first test arms
the controller there (the issue's bumpless-start case) before any episode.
"""
import math
import signal
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from ehas_plant.driver_support import FAULTS
from ehas_bringup import launcher
from ehas_graph.ros_domain import realtime_transport
from ehas_pso_tuner.errors import GraphError
from ehas_pso_tuner.episode import itae_on_grid
from ehas_pso_tuner.graph.client import GraphClient, arm_may_succeed_later
from ehas_pso_tuner.graph.episode_run import GainRollback
from ehas_pso_tuner.graph.limits import EpisodeLimits
from ehas_pso_tuner.graph.parameters import NodeParameters

# Realtime graphs with timing bounds: run alone (scripts/test.sh, serial phase).
pytestmark = pytest.mark.serial

GAINS = (30.0, 3.0, 0.2)
TRACKING_BOUND = 5e-3
FINAL_BOUND = 2e-3
DURATION = 5.5
START_POSITION = 0.05
#: Where the driver starts: 0.15 m from the scenario's start.
ARMING_POSITION = 0.20
#: |u| bound in the first 100 ms after arming 0.15 m away (V): following the 0.01 m/s ramp
#: takes 2 V on this cylinder (test_realtime_loop.ARMING_BOUND), plus margin for the real-time
#: loop's latency.
ARMING_BOUND = 3.0
#: The controller's feedback_timeout here (s): this shared machine stalls processes for a
#: quarter of a second at times, which must not disarm the controller in the tracking tests.
WATCHDOG = 0.5
#: Faults that must disarm the controller (the others are handled without disarming).
DISARMING_FAULTS = ('silence', 'nan', 'out_of_range', 'stale_stamps')

# A dig cycle scaled to the test's window: 50 mm out in 4 s, starting after 0.5 s.
SCENARIO = dict(time_mode='realtime', control_rate=250.0, retracted_position=START_POSITION,
                extended_position=0.10, extend_start_time=0.5, extend_end_time=4.5,
                peak_load=0.0)


@pytest.fixture(scope='module')
def driver_graph(ros_env, ros_node, tmp_path_factory):
    """Controller + load profile (real time) + reference driver in namespace /rig."""
    folder = tmp_path_factory.mktemp('driver')
    # As a rig on one host runs them: on the realtime nodes' transport (no shared memory).
    env = dict(ros_env, **realtime_transport(ros_env))
    procs = [launcher.start_node('ehas_plant.reference_driver', namespace='rig', env=env,
                                 log_path=folder / 'driver.log',
                                 params=dict(initial_position=ARMING_POSITION,
                                             publish_rate=500.0))]
    procs.append(launcher.start_node(
        'ehas_fuzzy_controller.controller_node', namespace='rig', env=env,
        log_path=folder / 'controller.log',
        params=dict(time_mode='realtime', error_gain=GAINS[0], error_rate_gain=GAINS[1],
                    output_gain=GAINS[2], feedback_timeout=WATCHDOG)))
    procs.append(launcher.start_node('ehas_load_profile.load_profile_node', namespace='rig',
                                    env=env, log_path=folder / 'load_profile.log',
                                    params=SCENARIO))
    client = GraphClient(ros_node, 'rig', timeout=20.0, with_plant=False)
    try:
        client.wait_for_graph(timeout=30.0)
        yield client, procs
    finally:
        client.close()
        for proc in reversed(procs):
            proc.stop(timeout=5.0)


class CommandLog:
    """The controller's commands: (stamp s, value V).

    By stamp (system time, the driver's sampling time or the controller's publishing time),
    not by receipt: a loaded test process takes queued commands late.
    """

    def __init__(self, client):
        self.client = client
        self.commands = []
        self._sub = client.node.create_subscription(
            JointState, '/rig/actuator/valve_command',
            lambda msg: self.commands.append(
                (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, msg.effort[0])), 100)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.client.executor.spin_once(timeout_sec=0.01)

    def since(self, start):
        return np.array([u for t, u in self.commands if t >= start])

    def close(self):
        self.client.node.destroy_subscription(self._sub)


def _arm(client, on=True, timeout=10.0):
    """Call the controller's arm service; a refusal that only waits for the first feedback or
    reference (a fresh graph still matching its endpoints) is asked again, as GraphClient.arm
    does, until ``timeout`` s."""
    client_ = client.node.create_client(SetBool, '/rig/fuzzy_controller/arm')
    deadline = time.monotonic() + timeout
    try:
        assert client_.wait_for_service(timeout_sec=10.0)
        while True:
            future = client_.call_async(SetBool.Request(data=on))
            client.executor.spin_until_future_complete(future, timeout_sec=10.0)
            assert future.done()
            response = future.result()
            if (response.success or not arm_may_succeed_later(response.message)
                    or time.monotonic() > deadline):
                return response
            retry = time.monotonic() + 0.05
            client.spin_until(lambda: time.monotonic() > retry, 1.0, 'an arming retry')
    finally:
        client.node.destroy_client(client_)


def test_disarmed_until_armed_then_bumpless_from_015_m(driver_graph):
    # Runs first, on the fresh graph: the driver sits at 0.20 m, the reference at 0.05 m.
    client, procs = driver_graph
    log = CommandLog(client)
    try:
        log.spin_for(1.0)
        disarmed = log.since(0.0)
        assert disarmed.size > 100 and np.all(disarmed == 0.0)
        armed_at = time.time()
        response = _arm(client)
        assert response.success, response.message
        assert 'armed at position 0.2' in response.message
        log.spin_for(1.0)
        # Without the ramp the first period asks for -10 V (the full-speed start).
        first = log.since(armed_at)
        early = np.array([u for t, u in log.commands if armed_at <= t < armed_at + 0.1])
        assert early.size and np.max(np.abs(early)) <= ARMING_BOUND, np.max(np.abs(early))
        # ... and then it moves toward the reference (retracting: negative volts).
        assert np.min(first) < -0.5
    finally:
        log.close()
    # Faster from here on, so that the next tests find the actuator at the scenario's start.
    client.set_parameters('fuzzy_controller', arming_ramp_rate=0.05)
    client.trigger('fuzzy_controller/reset')
    assert 'armed' in procs[1].read_log()


def test_controller_tracks_emulated_actuator(driver_graph):
    client, procs = driver_graph
    assert client.mode == 'realtime'
    episode = client.run_episode(duration=DURATION, timeout=30.0,
                                 limits=EpisodeLimits(error_limit=0.02))
    assert episode.ok, episode.reason
    error = episode.reference - episode.position
    assert np.all(np.isfinite(error))
    # The reference really moved, and the actuator followed it within the bound.
    assert episode.reference.max() - episode.reference.min() > 0.045
    assert np.max(np.abs(error)) < TRACKING_BOUND, np.max(np.abs(error))
    final = episode.time > DURATION - 0.5
    assert np.max(np.abs(error[final])) < FINAL_BOUND, np.max(np.abs(error[final]))
    # Against standing still at the start position, the ITAE is at least ten times smaller.
    standing = itae_on_grid(episode.reference, np.full_like(episode.reference, START_POSITION),
                            episode.control_period)
    assert 0.0 < episode.itae < 0.1 * standing
    assert np.nanmax(np.abs(episode.command)) > 1.0
    # Honest accounting: the 500 Hz driver's samples, not the 1 kHz grid's points.
    assert 0 < episode.steps == episode.executed_steps['actuator/state'] < 0.75 * DURATION / 1e-3
    assert 0 < episode.executed_steps['fuzzy_controller'] <= DURATION / 1e-3 + 1
    assert episode.degraded == (episode.missed_fraction > 1e-2)
    assert episode.ending == 'completed'
    # The loop's latencies as the controller and the driver measured them (generous bounds:
    # a loaded machine stalls processes for a quarter of a second at times).
    latency = episode.latency
    assert set(latency) == {'sample_to_command', 'sample_to_apply', 'arrival_to_apply'}
    assert latency['sample_to_command']['samples'] > 0.5 * episode.steps
    for name in latency:
        summary = latency[name]
        assert summary['samples'] > 0, name
        assert 0.0 < summary['median_s'] <= summary['p99_s'] <= summary['max_s'] < 5.0, name
    assert all(p.is_running() for p in procs)


def test_tracking_abort_rolls_gains_back(driver_graph):
    client, _ = driver_graph
    client.set_gains(*GAINS)
    guard = GainRollback(client)
    assert guard.last_good == GAINS
    with pytest.raises(GraphError, match='output_gain'):
        guard.evaluate((GAINS[0], GAINS[1], -1.0), duration=DURATION)
    assert client.get_gains() == GAINS
    # A KU this small hardly moves the valve: the error passes 5 mm during the extension,
    # about 1.3 s into the episode (the actuator settled at the start under the good gains).
    bad = (GAINS[0], GAINS[1], 1e-4)
    started = time.monotonic()
    episode = guard.evaluate(bad, duration=DURATION, timeout=30.0,
                             limits=EpisodeLimits(error_limit=0.005))
    assert episode.status == 'error_limit' and math.isinf(episode.itae), episode.reason
    aborted_after = np.count_nonzero(np.isfinite(episode.position)) * episode.control_period
    assert 1.0 < aborted_after < 3.0, (aborted_after, episode.reason)
    assert time.monotonic() - started < DURATION
    assert client.get_gains() == GAINS and guard.last_good == GAINS


@pytest.mark.parametrize('fault', FAULTS)
def test_feedback_faults_give_no_unsafe_command(driver_graph, fault):
    client, procs = driver_graph
    driver = NodeParameters(client.node, '/rig/reference_driver', 10.0, client.executor)
    log = CommandLog(client)
    timeout = 0.1
    try:
        # An episode window longer than the test: only the live commands matter here.
        client.start_episode(duration=30.0)
        log.spin_for(1.2)   # the extension starts 0.5 s into the scenario
        assert any(abs(u) > 0.1 for u in log.since(0.0)), 'the controller never moved the valve'
        if fault in DISARMING_FAULTS:
            client.set_parameters('fuzzy_controller', feedback_timeout=timeout)
        driver.set_atomically({'fault': fault})
        since = time.time()
        log.spin_for(0.6)
        during = log.since(since)
        assert during.size and np.all(np.isfinite(during))
        assert np.max(np.abs(during)) <= 10.0
        driver.set_atomically({'fault': 'none'})
        cleared = time.time()
        log.spin_for(0.6)
        if fault in DISARMING_FAULTS:
            # feedback_timeout is 0.1 s; allow scheduling delay, then every command is 0 V,
            # also after the feedback is good again: re-arming is explicit.
            assert np.all(log.since(since + timeout + 0.3) == 0.0), fault
            assert 'disarmed, 0 V until armed again' in procs[1].read_log()
            # Back to the tolerant watchdog before re-arming: a stall of this loaded machine
            # longer than 0.1 s would disarm the controller again, and the next test's
            # episode would wait for an actuator that cannot settle.
            client.set_parameters('fuzzy_controller', feedback_timeout=WATCHDOG)
            armed = time.time()
            assert _arm(client).success
            log.spin_for(0.5)
            assert np.any(log.since(armed) != 0.0), fault
        else:
            assert np.any(log.since(cleared) != 0.0), fault
    finally:
        driver.set_atomically({'fault': 'none'})
        client.set_parameters('fuzzy_controller', feedback_timeout=WATCHDOG)
        log.close()


#: How each test below makes the controller disarm, and the ending the episode must name.
DISARMS = {'silence': 'driver_silence', 'stroke': 'watchdog_disarm', 'request': 'interrupted'}


@pytest.mark.parametrize('cause', DISARMS)
def test_an_episode_ends_at_the_controllers_disarm_and_names_it(driver_graph, cause):
    client, _ = driver_graph
    driver = NodeParameters(client.node, '/rig/reference_driver', 10.0, client.executor)
    try:
        # An episode window longer than the test: it must end at the disarm.
        run = client.start_episode(duration=30.0, limits=EpisodeLimits(error_limit=0.05))
        running = time.monotonic() + 1.0
        client.spin_until(lambda: time.monotonic() > running, 5.0, 'a second of the episode')
        if cause == 'silence':
            client.set_parameters('fuzzy_controller', feedback_timeout=0.1)
            driver.set_atomically({'fault': 'silence'})
        elif cause == 'stroke':
            # The actuator is now outside the controller's stroke: bad feedback, a fault.
            client.set_parameters('fuzzy_controller', max_position=0.02)
        else:
            assert _arm(client, on=False).success
        disarmed = time.monotonic()
        episode = client.finish_episode(run, timeout=25.0)
        assert episode.ending == episode.status == DISARMS[cause], episode.reason
        assert episode.reason.startswith(f'{DISARMS[cause]}: fuzzy_controller disarmed (')
        assert not episode.ok and math.isinf(episode.itae)
        # Seen at the disarm (plus the wait for the controller's report), not the window's end.
        assert time.monotonic() - disarmed < 10.0
    finally:
        driver.set_atomically({'fault': 'none'})
        client.set_parameters('fuzzy_controller', feedback_timeout=WATCHDOG, max_position=0.3)


def test_sigint_publishes_zero_volts_and_exits_cleanly(driver_graph):
    client, procs = driver_graph
    controller = procs[1]
    node = client.node
    commands = []
    sub = node.create_subscription(JointState, '/rig/actuator/valve_command',
                                   lambda msg: commands.append(msg.effort[0]), 10)
    try:
        # Armed, with the scenario started now: the extension 0.5 s in moves the valve.
        assert _arm(client).success
        client.trigger('load_profile/start_episode')
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            client.executor.spin_once(timeout_sec=0.01)
        assert any(abs(u) > 0.1 for u in commands)
        controller.send_signal(signal.SIGINT)
        controller.popen.wait(10.0)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            client.executor.spin_once(timeout_sec=0.01)
        assert controller.popen.returncode == 0, controller.read_log()
        assert commands[-1] == 0.0
        assert 'shutdown: 0 V published' in controller.read_log()
    finally:
        node.destroy_subscription(sub)
