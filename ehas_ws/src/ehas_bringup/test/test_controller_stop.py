"""Always a final 0 V: 30 start/stop cycles of an armed realtime controller against the
reference driver, stopped by SIGINT, SIGTERM, an exception in a callback or a shutdown of its
context.

To keep the cost low the cycles run the controller's ``main()`` one after the other in one
process (each cycle is a full ``rclpy.init`` -> node -> spin -> stop -> ``rclpy.try_shutdown``,
the node renamed per cycle so that its services are new); the signals go to that process. A
cycle starts only when this test has created its go file, so the next cycle's disarmed 0 V
cannot be mistaken for the last one's final 0 V.
"""
import signal
import sys
import textwrap
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from ehas_bringup import launcher
from ehas_pso_tuner.graph.parameters import answer

# Realtime: timed stops of a 1 kHz controller; run alone (scripts/test.sh, serial phase).
pytestmark = pytest.mark.serial

#: How each cycle ends; 30 in all.
PLAN = ['sigint', 'sigterm'] * 12 + ['raise', 'context'] * 3
#: References that make the harness's patched reference callback raise or shut the context down.
TRIGGERS = {'raise': -1.0, 'context': -2.0}

HARNESS = textwrap.dedent('''
    import os
    import sys
    import time

    import rclpy
    from ehas_fuzzy_controller import controller_node
    from ehas_graph.messages import JointReader

    folder, plan, ros_args = sys.argv[1], sys.argv[2].split(','), sys.argv[3:]
    reader = JointReader('piston', 'position', (1, 1, 0))
    original = controller_node.RealtimeControl.on_reference


    def on_reference(self, data):
        value = reader.read(data)[1]
        if value == -1.0:
            raise RuntimeError('injected failure in a callback')
        if value == -2.0:
            # Once: the executor may still dispatch queued copies after the shutdown.
            if rclpy.ok():
                rclpy.shutdown()
            return
        original(self, data)


    controller_node.RealtimeControl.on_reference = on_reference
    for cycle, how in enumerate(plan):
        while not os.path.exists(os.path.join(folder, f'go{cycle}')):
            time.sleep(0.01)
        try:
            status = controller_node.main(
                ['controller', '--ros-args', '-r', f'__node:=fuzzy_controller_{cycle}',
                 *ros_args])
        except RuntimeError as exc:
            status = f'exception: {exc}'
        print(f'cycle {cycle} {how} exit {status}', flush=True)
''')


def test_final_zero_volts_in_30_of_30_stops(ros_env, ros_node, processes, tmp_path):
    driver = launcher.start_node('ehas_plant.reference_driver', namespace='stop', env=ros_env,
                                 log_path=tmp_path / 'driver.log',
                                 params=dict(initial_position=0.1, publish_rate=500.0))
    processes.append(driver)
    params = launcher.write_params_file(
        tmp_path / 'controller.yaml', dict(time_mode='realtime', error_gain=30.0,
                                           error_rate_gain=3.0, output_gain=0.2,
                                           feedback_timeout=0.5))
    script = tmp_path / 'harness.py'
    script.write_text(HARNESS)
    harness = launcher.start_process(
        [sys.executable, str(script), str(tmp_path), ','.join(PLAN), '-r', '__ns:=/stop',
         '--params-file', str(params)], tmp_path / 'harness.log', env=ros_env,
        description='controller start/stop harness')
    processes.append(harness)
    executor = ros_node.executor
    commands = []
    sub = ros_node.create_subscription(
        JointState, '/stop/actuator/valve_command',
        lambda msg: commands.append((time.monotonic(), msg.effort[0])), 100)
    reference = ros_node.create_publisher(JointState, '/stop/scenario/reference', 10)
    target = {'value': 0.12}

    def publish_reference():
        reference.publish(JointState(name=['piston'], position=[target['value']],
                                     velocity=[0.0]))
    timer = ros_node.create_timer(0.01, publish_reference)

    def spin_until(predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert harness.is_running(), harness.read_log()[-3000:]
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            executor.spin_once(timeout_sec=0.01)

    latencies, finals = [], []
    started = time.monotonic()
    try:
        for cycle, how in enumerate(PLAN):
            # Alternate the target so that the piston moves and the command is never 0 V.
            target['value'] = 0.12 if cycle % 2 else 0.08
            (tmp_path / f'go{cycle}').touch()
            arm = ros_node.create_client(SetBool, f'/stop/fuzzy_controller_{cycle}/arm')
            spin_until(arm.service_is_ready, 60.0, f'cycle {cycle} arm service')
            armed_at = None
            while armed_at is None:
                # Sent again without an answer (arming is idempotent, graph.parameters.answer):
                # Fast DDS drops the request or response of a client its server has not matched
                # yet (rmw_fastrtps 842), likely for this cycle's new service.
                response = answer(executor, lambda: arm.call_async(SetBool.Request(data=True)),
                                  30.0)
                assert response is not None, f'cycle {cycle}: no arm answer in 30 s'
                if response.success:
                    armed_at = time.monotonic()
                else:   # no feedback yet: the new node is still being discovered
                    retry = time.monotonic() + 0.05
                    spin_until(lambda: time.monotonic() > retry, 1.0, 'a retry')
            spin_until(lambda: any(t > armed_at and abs(u) > 0.05 for t, u in commands), 10.0,
                       f'cycle {cycle} to move the valve')
            ros_node.destroy_client(arm)
            stopped_at = time.monotonic()
            if how in TRIGGERS:
                target['value'] = TRIGGERS[how]
                publish_reference()
            else:
                harness.send_signal(signal.SIGINT if how == 'sigint' else signal.SIGTERM)
            spin_until(lambda: f'cycle {cycle} {how} exit' in harness.read_log(), 30.0,
                       f'cycle {cycle} to stop')
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
            after = [(t, u) for t, u in commands if t >= stopped_at]
            finals.append(after[-1][1] if after else None)
            zero = next((t for t, u in after if u == 0.0), None)
            latencies.append(None if zero is None else zero - stopped_at)
            commands.clear()
    finally:
        ros_node.destroy_timer(timer)
        ros_node.destroy_subscription(sub)
        ros_node.destroy_publisher(reference)
    log = harness.read_log()
    print(f'{len(PLAN)} cycles in {time.monotonic() - started:.1f} s; 0 V latency after the '
          f'stop (s): median {np.median(latencies):.3f}, max {max(latencies):.3f}')
    assert finals == [0.0] * len(PLAN), (finals, log[-3000:])
    assert None not in latencies
    assert log.count('exit 0') == 27 and log.count('exception: injected failure') == 3
    assert log.count('shutdown: 0 V published') == len(PLAN)
    # Measured at this (loaded) receiver, so a bound with margin; the figure is printed.
    assert np.median(latencies) <= 0.1 and max(latencies) <= 1.0, latencies
