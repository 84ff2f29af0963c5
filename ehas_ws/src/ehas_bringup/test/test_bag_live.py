"""Live recording and replay: recorder and publisher processes on an isolated ROS domain."""
import json
import os
import signal
import sys
import textwrap
import time

import numpy as np
import pytest
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ehas_bringup import launcher
from ehas_log.bag import BagDamagedError, BagReader, BagWriter

# Publishes numbered JointState and String messages once the recorder has matched, then a
# latched (transient_local) String before anything else; prints what it sent as JSON lines.
PUBLISHER = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    count, period, wait_for = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    rclpy.init()
    node = Node('bag_test_publisher')
    latched = node.create_publisher(String, 'latched', QoSProfile(
        depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    latched.publish(String(data='published before the recorder'))
    # Deep histories: a recorder starved of CPU on a loaded machine can still get every sample
    # retransmitted (the tests check the file, not DDS under starvation).
    states = node.create_publisher(JointState, 'actuator/state', 1000)
    text = node.create_publisher(String, 'text', 1000)
    try:
        deadline = time.monotonic() + 20.0
        while wait_for and (states.get_subscription_count() < 1
                            or text.get_subscription_count() < 1):
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise SystemExit('no subscriber')
        time.sleep(0.3)
        for k in range(count):
            message = JointState(name=['piston'], position=[k * 1e-3], velocity=[-k * 1e-2])
            message.header.stamp.sec = k
            states.publish(message)
            text.publish(String(data=f'message {k}'))
            print(json.dumps({'k': k, 't': time.time_ns()}), flush=True)
            time.sleep(period)
        states.wait_for_all_acked()
        text.wait_for_all_acked()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


def _start_publisher(tmp_path, env, processes, count, period, wait_for=1):
    script = tmp_path / 'publisher.py'
    script.write_text(PUBLISHER)
    proc = launcher.start_process([sys.executable, str(script), str(count), str(period),
                                  str(wait_for)], tmp_path / 'publisher.log', env=env,
                                 description='test publisher')
    processes.append(proc)
    return proc


def _start_recorder(tmp_path, env, processes, output, *options):
    proc = launcher.start_process(
        [sys.executable, '-m', 'ehas_log.bag.record', '-o', str(output),
         '--discovery-interval', '0.1', *options], tmp_path / f'{output.stem}.log', env=env,
        description='recorder')
    processes.append(proc)
    return proc


def _sent(proc):
    return [json.loads(line) for line in proc.read_log().splitlines() if line.startswith('{')]


def test_live_recording_decodes_to_exactly_what_was_sent(tmp_path, ros_env, processes,
                                                         decode_independently):
    output = tmp_path / 'live.mcap'
    recorder = _start_recorder(tmp_path, ros_env, processes, output, '-a', '--metadata',
                               'seed=11', '--metadata', 'scenario=excavator')
    publisher = _start_publisher(tmp_path, ros_env, processes, count=100, period=0.002)
    launcher.wait_until(lambda: not publisher.is_running(), 30, 'the publisher to finish',
                       processes=[recorder])
    assert publisher.popen.returncode == 0, publisher.read_log()
    assert len(_sent(publisher)) == 100
    recorder.send_signal(signal.SIGTERM)
    assert recorder.popen.wait(15) == 0, recorder.read_log()
    reader = BagReader(output)
    assert reader.finalised and not reader.damage
    assert reader.settings['seed'] == 11 and reader.settings['scenario'] == 'excavator'
    assert decode_independently(output) == reader.message_counts
    topics = reader.topics
    assert topics['/actuator/state'].type == 'sensor_msgs/msg/JointState'
    assert 'transient_local' in topics['/latched'].offered_qos_profiles
    for decoder in ('rclpy', 'mcap_ros2'):
        states = [m.message for m in reader.messages('/actuator/state', decoder=decoder)]
        assert [list(s.position) for s in states] == [[k * 1e-3] for k in range(100)]
        assert [list(s.velocity) for s in states] == [[-k * 1e-2] for k in range(100)]
        assert [s.header.stamp.sec for s in states] == list(range(100))
        assert [m.message.data for m in reader.messages('text', decoder=decoder)] == [
            f'message {k}' for k in range(100)]
    # Matching the publisher's transient_local offer fetched the sample sent before recording.
    assert [m.message.data for m in reader.messages('/latched')] == [
        'published before the recorder']
    messages = list(reader.messages('/actuator/state'))
    assert all(m.publish_time_ns <= m.log_time_ns for m in messages)
    assert np.all(np.diff([m.log_time_ns for m in messages]) >= 0)


def test_recording_a_sim_episode_of_the_graph_keeps_every_step(tmp_path, ros_env, ros_node,
                                                               processes, decode_independently,
                                                               warm_up_until_recorded):
    # The lockstep publishes four lockstep topics at several thousand messages a second each;
    # a recorder that dispatched them through the executor lost a third of them.
    from ehas_log import analysis
    from ehas_pso_tuner.graph.client import GraphClient
    # The default output: a rosbag2 bag directory, as `ros2 bag record -s mcap -o episode`.
    output = tmp_path / 'episode'
    recorder = _start_recorder(tmp_path, ros_env, processes, output, '-a')
    processes.extend(launcher.start_graph(tmp_path / 'graph', 'rec', ros_env))
    client = GraphClient(ros_node, 'rec', timeout=20.0)
    try:
        client.wait_for_graph(timeout=60.0)
        for topic in ('state', 'valve_command', 'reference', 'load'):
            launcher.wait_until(lambda: f'{topic} [' in recorder.read_log(), 30,
                               f'the recorder to subscribe to {topic}', processes=[recorder])
        # A recorder's subscription is matched by each writer at its own pace (DDS discovery);
        # a volatile sample sent before that is not delivered, as with `ros2 bag record`.
        for topic in ('/rec/actuator/state', '/rec/actuator/valve_command'):
            warm_up_until_recorded(client, output, topic, recorder)
        # Long enough for several seconds at the lockstep's full message rate.
        duration = 4.0
        episode = client.run_episode(duration)
    finally:
        client.close()
    recorder.send_signal(signal.SIGINT)
    assert recorder.popen.wait(30) == 0, recorder.read_log()
    series = analysis.load_log(output, namespace='rec', episode=episode.episode)
    steps = round(duration / 1e-3)
    assert series.time.size == steps and not series.gaps
    np.testing.assert_array_equal(series.position, episode.position)
    np.testing.assert_array_equal(series.command, episode.command)
    np.testing.assert_array_equal(series.reference, episode.reference)
    assert series.metrics()['itae'] == pytest.approx(episode.itae, rel=1e-9)
    from rosbags.rosbag2 import Reader
    assert sorted(os.listdir(output)) == ['episode_0.mcap', 'metadata.yaml']
    counts = BagReader(output).message_counts
    with Reader(output) as bag:
        # Topics recorded without a message (parameter events) count 0 there, not here.
        assert {connection.topic: connection.msgcount for connection in bag.connections
                if connection.msgcount} == counts
    assert decode_independently(output) == counts


def test_sigkill_keeps_every_completed_chunk(tmp_path, ros_env, processes):
    output = tmp_path / 'killed.mcap'
    recorder = _start_recorder(tmp_path, ros_env, processes, output, 'actuator/state', 'text',
                               '--chunk-size', '4096', '--max-chunk-interval', '0.2')
    publisher = _start_publisher(tmp_path, ros_env, processes, count=2000, period=0.002)
    launcher.wait_until(lambda: len(_sent(publisher)) > 300, 30, 'messages being published',
                       processes=[recorder, publisher])
    recorder.send_signal(signal.SIGKILL)
    killed_ns = time.time_ns()
    recorder.popen.wait(5)
    publisher.stop()
    with pytest.raises(BagDamagedError, match='killed.mcap') as caught:
        BagReader(output)
    reader = BagReader(output, recover=True)
    states = list(reader.messages('/actuator/state'))
    assert caught.value.recoverable_messages == reader.message_count > 100
    # A gap-free prefix of what was sent, up to a completed chunk shortly before the kill.
    sequence = [m.message.header.stamp.sec for m in states]
    assert sequence == list(range(sequence[0], sequence[0] + len(sequence)))
    newest = max(m.log_time_ns for m in states)
    assert killed_ns - newest < 1.5e9, 'more than max-chunk-interval + margin was lost'


def _bag_to_replay(path):
    with BagWriter(path, {'label': 'duty cycle'}) as bag:
        bag.add_topic('/a', 'sensor_msgs/msg/JointState', QoSProfile(depth=10))
        bag.add_topic('/scenario/reference', 'sensor_msgs/msg/JointState', QoSProfile(depth=10))
        bag.add_topic('/actuator/state', 'sensor_msgs/msg/JointState', QoSProfile(depth=10))
        bag.add_topic('/note', 'std_msgs/msg/String')
        # /a: 100 messages 20 ms apart over 2 s; the scenario topics: 100 messages 10 ms apart.
        for tick in range(200):
            log_time = 7_000_000_000 + tick * 10_000_000
            if tick % 2 == 0:
                bag.write('/a', _numbered(tick // 2), log_time)
            if tick < 100:
                bag.write('/scenario/reference', _numbered(tick), log_time)
                bag.write('/actuator/state', _numbered(tick), log_time)
            if tick < 100 and tick % 10 == 0:
                bag.write('/note', String(data=str(tick)), log_time)


def _numbered(k):
    message = JointState(name=['piston'], position=[k * 1e-3])
    message.header.stamp.sec = k
    return message


def _replay(tmp_path, env, *options, subscribers=1):
    proc = launcher.start_process(
        [sys.executable, '-m', 'ehas_log.bag.replay', *options, '--wait-for-subscribers',
         str(subscribers), '--delay', '0.3'], tmp_path / 'replay.log', env=env,
        description='replay')
    assert proc.popen.wait(60) == 0, proc.read_log()
    return proc


def test_replay_timing_rate_offset_remap_clock_and_scenario_only(tmp_path, ros_env, processes):
    source = tmp_path / 'source.mcap'
    _bag_to_replay(source)
    output = tmp_path / 'replayed.mcap'
    recorder = _start_recorder(tmp_path, ros_env, processes, output, '/b', '/c', '/clock',
                               '/scenario/reference', '/actuator/state', '/note')
    sim_output = tmp_path / 'sim_time.mcap'
    sim_recorder = _start_recorder(tmp_path, ros_env, processes, sim_output, '/b',
                                   '--use-sim-time')
    _replay(tmp_path, ros_env, str(source), '--topics', '/a', '--remap', '/a:=/b', '--rate',
            '2', '--clock', '50', subscribers=2)
    _replay(tmp_path, ros_env, str(source), '--topics', 'a', '--remap', 'a:=c',
            '--start-offset', '0.5')
    started = time.time_ns()
    _replay(tmp_path, ros_env, str(source), '--scenario-only')
    time.sleep(0.5)
    for proc in (recorder, sim_recorder):
        proc.send_signal(signal.SIGINT)
        assert proc.popen.wait(15) == 0, proc.read_log()
    reader = BagReader(output)
    # --use-sim-time: log times follow the replayed /clock (0 only before its first sample).
    sim_times = np.array([m.log_time_ns for m in BagReader(sim_output).messages('/b')])
    assert sim_times.size == 100
    on_clock = sim_times[sim_times > 0]
    assert on_clock.size >= 90 and np.all((on_clock >= 7e9) & (on_clock < 9e9))
    original = [m.message for m in BagReader(source).messages('/a')]
    b = list(reader.messages('/b'))
    assert [m.message for m in b] == original
    # Original spacing 20 ms at rate 2: 10 ms. Due times are absolute, so a player starved of
    # CPU catches up; a message can only arrive late, never early. The arrival minus its due
    # offset, above its minimum, is each message's lateness: its median stays small under
    # a stall shorter than half the 1 s replay (it delays only the messages during it; one of
    # 0.31 s at the start was seen on an idle CI machine) and grows to about 500 ms at rate 1
    # or 250 ms at rate 4. The span alone is not robust: one late last message stretches it.
    arrival_ms = np.array([m.log_time_ns for m in b]) / 1e6
    offset_ms = arrival_ms - np.arange(len(b)) * 10.0
    lateness_ms = offset_ms - offset_ms.min()
    assert np.median(lateness_ms) < 50.0, lateness_ms
    clock = [m.message.clock.sec * 10**9 + m.message.clock.nanosec
             for m in reader.messages('/clock')]
    assert len(clock) >= 10 and np.all(np.diff(clock) >= 0)
    assert 7_000_000_000 <= clock[0] and clock[-1] <= 8_980_000_000
    c = [m.message.header.stamp.sec for m in reader.messages('/c')]
    assert c == list(range(25, 100))
    # Scenario only: the reference, restamped to the player's clock; no state, no note.
    assert '/actuator/state' not in reader.topics and '/note' not in reader.topics
    reference = list(reader.messages('/scenario/reference'))
    assert [list(m.message.position) for m in reference] == [[k * 1e-3] for k in range(100)]
    stamps = np.array([m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec
                       for m in reference])
    assert np.all(stamps >= started) and np.all(np.diff(stamps) > 0)
    # Restamped at publication, so received within the transport's latency; a sample that the
    # reliable writer had to send again arrives late (seen once on an idle machine: > 0.2 s),
    # which says nothing about the stamps, so only the typical latency is bounded.
    latency = np.array([m.log_time_ns for m in reference]) - stamps
    assert np.all(latency >= 0) and np.median(latency) < 0.2e9


def test_replay_loop_until_interrupted(tmp_path, ros_env, ros_node, processes):
    from std_msgs.msg import Float64

    source = tmp_path / 'short.mcap'
    with BagWriter(source) as bag:
        bag.add_topic('/value', 'std_msgs/msg/Float64', QoSProfile(depth=10))
        for k in range(20):
            bag.write('/value', Float64(data=float(k)), 1_000_000_000 + k * 10_000_000)
    received = []
    subscription = ros_node.create_subscription(Float64, '/looped',
                                                lambda m: received.append(m.data), 100)
    executor = ros_node.executor
    try:
        player = launcher.start_process(
            [sys.executable, '-m', 'ehas_log.bag.replay', str(source), '--loop',
             '--remap', '/value:=/looped', '--wait-for-subscribers', '1'],
            tmp_path / 'loop.log', env=ros_env, description='looping replay')
        processes.append(player)

        def enough():
            executor.spin_once(timeout_sec=0.05)
            return len(received) >= 50
        launcher.wait_until(enough, 30, 'three passes of the loop', poll=0.0,
                           processes=[player])
        player.send_signal(signal.SIGINT)
        assert player.popen.wait(10) == 0, player.read_log()
    finally:
        ros_node.destroy_subscription(subscription)
    assert received[:50] == [float(k % 20) for k in range(50)]
