"""Driver swap: the unchanged controller node against an actuator emulator process (real time).

The emulator stands in for a real cylinder driver as docs/driver.md describes it: it subscribes
to ``actuator/valve_command`` (effort[0] in V), integrates a second-order position actuator

    tau dv/dt = velocity_gain u - v,    dx/dt = v

on the wall clock, and publishes ``actuator/state`` (name ``piston``, position m, velocity m/s,
effort N) stamped with the measurement time at 500 Hz (the controller runs at 1 kHz on the
latest sample; the load profile publishes at 250 Hz: both keep this test's CPU share small).
No plant node runs, so the episode is a window of wall time started with
``load_profile/start_episode``. Its ``~/mute`` service (std_srvs/SetBool) stops the feedback to
exercise the controller's watchdog; ``~/corrupt`` makes it publish NaN positions (a failed
sensor).

Gains and bound: velocity_gain 5 mm/s per V and tau 20 ms are a small valve-cylinder (the
project's plant at 10 V moves about 47 mm/s unloaded). KI=30 1/m, KP=3 s/m, KU=0.2 V were chosen
offline (same fuzzy_pi_step, emulator in a loop) for robustness to latency: on the dig cycle
below (50 mm out in 4 s) the peak error is 0.7 mm with one period of feedback delay and 1.1 mm
with 50 ms. On this shared 2-core machine the controller's 1 kHz timer was measured missing
up to half of its periods with gaps of 0.1 s, so the real-time bound is 5 mm (10 % of the
travel) peak and 2 mm over the last 0.5 s: loose for jitter, yet a controller that does not
track (KU = 1e-4 below) misses it by an order of magnitude.
"""
import math
import signal
import sys
import textwrap
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from ehas_pso_tuner import launcher
from ehas_pso_tuner.errors import GraphError
from ehas_pso_tuner.episode import itae_on_grid
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.graph.episode_run import GainRollback
from ehas_pso_tuner.graph.limits import EpisodeLimits

GAINS = (30.0, 3.0, 0.2)
TRACKING_BOUND = 5e-3
FINAL_BOUND = 2e-3
DURATION = 5.5
START_POSITION = 0.05

EMULATOR = textwrap.dedent('''
    import math
    import time
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool

    VELOCITY_GAIN = 0.005   # m/s per V
    TIME_CONSTANT = 0.02    # s
    START = %r              # m
    COMMAND_TIMEOUT = 0.1   # s: a driver holds the valve closed without commands


    class Emulator(Node):
        def __init__(self):
            super().__init__('actuator_emulator')
            self.position, self.velocity, self.command = START, 0.0, 0.0
            self.last_command = time.monotonic()
            self.muted = False
            self.corrupt = False
            self.last = time.monotonic()
            self.state = self.create_publisher(
                JointState, 'actuator/state', QoSProfile(depth=10,
                reliability=ReliabilityPolicy.RELIABLE))
            self.create_subscription(JointState, 'actuator/valve_command', self.on_command,
                                     QoSProfile(depth=1,
                                                reliability=ReliabilityPolicy.BEST_EFFORT))
            self.create_service(SetBool, '~/mute', self.on_mute)
            self.create_service(SetBool, '~/corrupt', self.on_corrupt)
            # No pressure sensors: effort stays empty, as docs/driver.md allows.
            self.msg = JointState(name=['piston'], position=[START], velocity=[0.0])
            self.create_timer(0.002, self.tick)

        def on_command(self, msg):
            if msg.effort and math.isfinite(msg.effort[0]):
                self.command = msg.effort[0]
                self.last_command = time.monotonic()

        def on_mute(self, request, response):
            self.muted = request.data
            response.success = True
            return response

        def on_corrupt(self, request, response):
            self.corrupt = request.data
            response.success = True
            return response

        def tick(self):
            now = time.monotonic()
            dt, self.last = now - self.last, now
            command = self.command if now - self.last_command < COMMAND_TIMEOUT else 0.0
            # Exact zero-order-hold step of the velocity lag: right for any dt, so a late timer
            # (a loaded machine) does not slow the emulated actuator down.
            decay = math.exp(-dt / TIME_CONSTANT)
            target = VELOCITY_GAIN * command
            self.position += target * dt + (self.velocity - target) * TIME_CONSTANT * (1 - decay)
            self.velocity = target + (self.velocity - target) * decay
            if self.muted:
                return
            self.msg.header.stamp = self.get_clock().now().to_msg()
            self.msg.position[0] = math.nan if self.corrupt else self.position
            self.msg.velocity[0] = self.velocity
            self.state.publish(self.msg)


    rclpy.init()
    node = Emulator()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''' % START_POSITION)

# A dig cycle scaled to the test's window: 50 mm out in 4 s, starting after 0.5 s.
SCENARIO = dict(time_mode='realtime', control_rate=250.0, retracted_position=START_POSITION,
                extended_position=0.10, extend_start_time=0.5, extend_end_time=4.5,
                peak_load=0.0)


@pytest.fixture(scope='module')
def driver_graph(ros_env, ros_node, tmp_path_factory):
    """Controller + load profile (real time) + emulator in namespace /rig."""
    folder = tmp_path_factory.mktemp('driver')
    script = folder / 'emulator.py'
    script.write_text(EMULATOR)
    procs = [launcher.start_process([sys.executable, str(script), '--ros-args', '-r',
                                    '__ns:=/rig'], folder / 'emulator.log', env=ros_env,
                                   description='actuator emulator')]
    procs.append(launcher.start_node(
        'ehas_fuzzy_controller.controller_node', namespace='rig', env=ros_env,
        log_path=folder / 'controller.log',
        params=dict(time_mode='realtime', error_gain=GAINS[0], error_rate_gain=GAINS[1],
                    output_gain=GAINS[2], feedback_timeout=0.25)))
    procs.append(launcher.start_node('ehas_load_profile.load_profile_node', namespace='rig',
                                    env=ros_env, log_path=folder / 'load_profile.log',
                                    params=SCENARIO))
    client = GraphClient(ros_node, 'rig', timeout=20.0, with_plant=False)
    try:
        client.wait_for_graph(timeout=30.0)
        yield client, procs
    finally:
        client.close()
        for proc in reversed(procs):
            proc.stop(timeout=5.0)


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


def test_watchdog_and_bad_feedback_give_zero_volts_then_resume(driver_graph):
    client, procs = driver_graph
    node = client.node
    commands = []
    sub = node.create_subscription(JointState, '/rig/actuator/valve_command',
                                   lambda msg: commands.append((time.monotonic(), msg.effort[0])),
                                   10)
    switches = {name: node.create_client(SetBool, f'/rig/actuator_emulator/{name}')
                for name in ('mute', 'corrupt')}

    def spin_for(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            client.executor.spin_once(timeout_sec=0.01)

    def switch(name, on):
        future = switches[name].call_async(SetBool.Request(data=on))
        client.executor.spin_until_future_complete(future, timeout_sec=5.0)
        assert future.done()
        return time.monotonic()

    client.set_parameters('fuzzy_controller', feedback_timeout=0.1)
    try:
        # An episode window longer than the test: only the live commands matter here.
        client.start_episode(duration=30.0)
        launcher.wait_until(lambda: all(c.service_is_ready() for c in switches.values()), 10.0,
                           'the emulator services')
        spin_for(1.5)
        assert any(abs(u) > 0.1 for _, u in commands), 'the controller never moved the valve'
        for fault, message in (('mute', 'no feedback on actuator/state'),
                               ('corrupt', 'is not finite')):
            since = switch(fault, True)
            spin_for(0.8)
            # feedback_timeout is 0.1 s; allow scheduling delay, then every command is 0 V.
            late = [u for t, u in commands if t > since + 0.3]
            assert late and all(u == 0.0 for u in late), fault
            assert message in procs[1].read_log()
            resumed = switch(fault, False)
            spin_for(1.0)
            assert any(u != 0.0 for t, u in commands if t > resumed + 0.2), fault
        assert procs[1].read_log().count('control resumed') >= 2
    finally:
        client.set_parameters('fuzzy_controller', feedback_timeout=0.25)
        node.destroy_subscription(sub)
        for c in switches.values():
            node.destroy_client(c)


def test_sigint_publishes_zero_volts_and_exits_cleanly(driver_graph):
    client, procs = driver_graph
    controller = procs[1]
    node = client.node
    commands = []
    sub = node.create_subscription(JointState, '/rig/actuator/valve_command',
                                   lambda msg: commands.append(msg.effort[0]), 10)
    try:
        # An episode window longer than the test: only the live commands matter here.
        client.start_episode(duration=30.0)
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
