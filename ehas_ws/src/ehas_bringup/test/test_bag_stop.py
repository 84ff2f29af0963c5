"""What a recording keeps when it is stopped (SIGINT), killed (SIGKILL) and then repaired.

One publisher sends four topics at 1 kHz to two recorders; one is stopped with SIGINT and one
killed with SIGKILL during a publishing pause, on an idle machine and with one CPU burner. The
guarantees checked are those of docs/logging.md: every message published more than ``STOP_MARGIN``
before SIGINT is in the finalised file; a killed recording lost at most ``KILL_LOSS_BOUND`` of
data; the repaired killed recording opens in rosbags (strict: type hashes checked, ROS 2 Jazzy
typestore), in the mcap library's indexed reader and in our reader, with every recovered message.

A killed recorder also loses what it had not yet taken. On a loaded machine it can fall behind
by hundreds of ms (389 ms once in CI with the burner, 469 ms once 0.5 s into a pause while other
test suites ran), which says nothing about the writer, so the kill comes during a publishing
pause, once the recorder has taken every sample (it sleeps and uses no CPU), and only
KILL_AFTER_ROUNDS after a pause longer than the heartbeat period (a starved recorder
overflows Fast DDS's shared-memory queue, and what it dropped comes back by a retransmission
seconds later: 1101 ms 'lost' once): the bound then checks the open chunk.
"""
import signal
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from ehas_bringup import launcher
from ehas_log.bag import BagDamagedError, BagReader, repair

# Sets its own machine load (CPU burners): run alone (scripts/test.sh, serial phase).
pytestmark = pytest.mark.serial

STOP_MARGIN_NS = 20_000_000
KILL_LOSS_BOUND_NS = 250_000_000
# Not the contract's names: another test run that picked the same ROS domain must not mix in.
TOPICS = ('/bag_stop/state', '/bag_stop/value_a', '/bag_stop/value_b', '/bag_stop/text')
ROUNDS = 4000
# Long enough for the old recorder, which closed at once, to lose ~100 rounds; short enough
# that Fast DDS's shared-memory port queue (512 samples) does not overflow, which only a
# heartbeat-driven retransmission (seconds) would repair.
LAG = 0.1
#: Round before which the publisher pauses for SETTLE s, longer than Fast DDS's 3 s heartbeat
#: period, so that every sample has been delivered (retransmitted if need be), and rounds it then
#: sends before it pauses again until the test has killed a recorder. The kill then
#: bounds what the open chunk held of these rounds; the recorder's flush timer (every 1 s) may
#: have completed it before the kill, then nothing is lost.
PAUSE_AT = 1500
KILL_AFTER_ROUNDS = 400
SETTLE = 3.5
#: How long a caught-up recorder stays asleep without using CPU before it is killed, s.
QUIET = 0.3

# Publishes ROUNDS rounds at 1 kHz (absolute schedule), one message per topic per round carrying
# the round number, once every topic has two subscriptions; prints progress, pauses before round
# PAUSE_AT for a settling time, pauses again after
# KILL_AFTER_ROUNDS more rounds until the file given as resume exists, and finally saves the
# wall-clock time of each round.
PUBLISHER = textwrap.dedent('''
    import os, sys, time
    import numpy as np
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, String

    rounds, output = int(sys.argv[1]), sys.argv[2]
    pause_at, kill_after, resume = int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
    settle = float(sys.argv[6])
    rclpy.init()
    node = Node('bag_stop_publisher')
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    state = node.create_publisher(JointState, '/bag_stop/state', qos)
    value_a = node.create_publisher(Float64, '/bag_stop/value_a', qos)
    value_b = node.create_publisher(Float64, '/bag_stop/value_b', qos)
    text = node.create_publisher(String, '/bag_stop/text', qos)
    publishers = (state, value_a, value_b, text)
    try:
        deadline = time.monotonic() + 30.0
        while min(p.get_subscription_count() for p in publishers) < 2:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise SystemExit('no subscribers')
        time.sleep(0.5)
        sent = np.zeros(rounds, dtype=np.int64)
        start = time.monotonic()
        for k in range(rounds):
            if k == pause_at:
                print(f'settling at {k}', flush=True)
                time.sleep(settle)
                start += settle
            if k == pause_at + kill_after:
                print(f'paused at {k}', flush=True)
                paused = time.monotonic()
                while not os.path.exists(resume) and time.monotonic() < paused + 60.0:
                    time.sleep(0.01)
                start += time.monotonic() - paused
            delay = start + k * 1e-3 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            sent[k] = time.time_ns()
            message = JointState(name=['piston'], position=[k * 1e-6])
            message.header.stamp.sec = k
            state.publish(message)
            value_a.publish(Float64(data=float(k)))
            value_b.publish(Float64(data=-float(k)))
            text.publish(String(data=str(k)))
            if k % 100 == 0:
                print(f'round {k}', flush=True)
        np.save(output, sent)
        print('done', flush=True)
        for publisher in publishers:
            publisher.wait_for_all_acked(Duration(seconds=2))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


def _rounds(reader, topic):
    """Round numbers recorded on ``topic``, in file order."""
    if topic.endswith('/state'):
        return [m.message.header.stamp.sec for m in reader.messages(topic)]
    if topic.endswith('/text'):
        return [int(m.message.data) for m in reader.messages(topic)]
    return [abs(int(m.message.data)) for m in reader.messages(topic)]


def _cpu_and_state(pid):
    """(user + system CPU time in clock ticks, state letter of the main thread) of ``pid``."""
    with open(f'/proc/{pid}/stat') as stream:
        fields = stream.read().rsplit(')', 1)[1].split()
    return int(fields[11]) + int(fields[12]), fields[0]


def _wait_caught_up(proc, timeout=30.0):
    """Wait until ``proc`` has slept for QUIET s using at most one clock tick of CPU: with
    nothing more arriving, it has taken everything (a starved process would be runnable)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        cpu, _ = _cpu_and_state(proc.pid)
        quiet_until = time.monotonic() + QUIET
        asleep = True
        while asleep and time.monotonic() < quiet_until:
            time.sleep(0.02)
            asleep = _cpu_and_state(proc.pid)[1] == 'S'
        if asleep and _cpu_and_state(proc.pid)[0] - cpu <= 1:
            return
    raise AssertionError(f'{proc.description} did not catch up within {timeout} s')


def _progress(proc):
    lines = [line for line in proc.read_log().splitlines() if line.startswith('round ')]
    return int(lines[-1].split()[1]) if lines else -1


def _check_repaired(path, recovered):
    """The repaired file opens in three independent readers with exactly ``recovered``."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {}
        for connection, _, data in reader.messages():
            reader.deserialize(data, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
        assert reader.message_count == sum(recovered.values())
    assert counts == recovered
    with open(path, 'rb') as stream:
        indexed = make_reader(stream)
        summary = indexed.get_summary()
        assert summary.statistics.message_count == sum(recovered.values())
        assert summary.chunk_indexes
        assert sum(1 for _ in indexed.iter_messages()) == sum(recovered.values())
    ours = BagReader(path)
    assert ours.finalised and not ours.verify()
    assert f'- {path.name}' in ours.rosbag2_metadata
    assert {name: topic.message_count for name, topic in ours.topics.items()} == recovered


@pytest.mark.parametrize('burners', [0, 1], ids=['idle', 'one_cpu_burner'])
def test_sigint_keeps_everything_sigkill_loses_little_and_repair_opens_everywhere(
        tmp_path, ros_env, processes, burners):
    stopped, killed = tmp_path / 'stopped.mcap', tmp_path / 'killed.mcap'
    recorders = {}
    for output in (stopped, killed):
        recorders[output] = launcher.start_process(
            [sys.executable, '-m', 'ehas_log.bag.record', '-o', str(output),
             '--discovery-interval', '0.1', *TOPICS], tmp_path / f'{output.stem}.log',
            env=ros_env, description=f'recorder {output.stem}')
        processes.append(recorders[output])
    for _ in range(burners):
        processes.append(launcher.start_process(
            [sys.executable, '-c', 'while 1: pass'], tmp_path / 'burner.log', env=ros_env,
            description='CPU burner'))
    script = tmp_path / 'publisher.py'
    script.write_text(PUBLISHER)
    sent_path, resume = tmp_path / 'sent.npy', tmp_path / 'resume'
    publisher = launcher.start_process([sys.executable, str(script), str(ROUNDS),
                                       str(sent_path), str(PAUSE_AT), str(KILL_AFTER_ROUNDS),
                                       str(resume), str(SETTLE)],
                                      tmp_path / 'publisher.log', env=ros_env,
                                      description='1 kHz publisher')
    processes.append(publisher)
    # Delivered first: a recorder starved of CPU overflows Fast DDS's shared-memory queue, and the
    # dropped samples come back only by a retransmission (seconds later; 1101 ms 'lost' once).
    launcher.wait_until(lambda: 'paused at' in publisher.read_log(), 60,
                       'the publisher to pause', processes=[publisher, *recorders.values()])
    _wait_caught_up(recorders[killed])
    killed_ns = time.time_ns()
    recorders[killed].send_signal(signal.SIGKILL)
    resume.touch()
    launcher.wait_until(lambda: _progress(publisher) >= 2500, 60, 'more rounds',
                       processes=[publisher])
    # Frozen for a moment, the recorder lags behind as a Python process starved of CPU does: the
    # stop must still write what was published before it.
    recorders[stopped].send_signal(signal.SIGSTOP)
    time.sleep(LAG)
    interrupted_ns = time.time_ns()
    recorders[stopped].send_signal(signal.SIGINT)
    recorders[stopped].send_signal(signal.SIGCONT)
    assert recorders[stopped].popen.wait(30) == 0, recorders[stopped].read_log()
    assert recorders[killed].popen.wait(5) == -signal.SIGKILL
    launcher.wait_until(lambda: 'done' in publisher.read_log(), 60, 'the publisher to finish',
                       processes=[publisher])
    sent = np.load(sent_path)

    reader = BagReader(stopped)
    assert reader.finalised and not reader.verify()
    due = int(np.count_nonzero(sent < interrupted_ns - STOP_MARGIN_NS))
    before_signal = int(np.count_nonzero(sent < interrupted_ns))
    for topic in TOPICS:
        rounds = _rounds(reader, topic)
        assert rounds == list(range(len(rounds))), f'{topic}: not a gap-free prefix'
        assert len(rounds) >= due, (
            f'{topic}: {due - len(rounds)} messages published more than '
            f'{STOP_MARGIN_NS / 1e6} ms before SIGINT are missing')
        print(f'SIGINT {topic}: recorded {len(rounds)} rounds, {before_signal} published '
              f'before the signal, {max(0, before_signal - len(rounds))} of them missing')

    with pytest.raises(BagDamagedError):
        BagReader(killed)
    salvaged = BagReader(killed, recover=True)
    recovered = {name: topic.message_count for name, topic in salvaged.topics.items()}
    for topic in TOPICS:
        rounds = _rounds(salvaged, topic)
        assert rounds == list(range(len(rounds))), f'{topic}: not a gap-free prefix'
        # The data lost: the time span over which the missing rounds published before the kill
        # were sent. Not 1 ms per round: a publisher starved of CPU catches up on its schedule
        # in a burst (488 rounds sent within one 50 ms chunk once, with the burner).
        published = int(np.count_nonzero(sent < killed_ns))
        lost_ns = int(sent[published - 1] - sent[len(rounds)]) + 1_000_000 \
            if published > len(rounds) else 0
        assert lost_ns <= KILL_LOSS_BOUND_NS, (
            f'{topic}: {lost_ns / 1e6:.0f} ms of data lost by SIGKILL, bound '
            f'{KILL_LOSS_BOUND_NS / 1e6:.0f} ms')
        print(f'SIGKILL {topic}: lost {lost_ns / 1e6:.1f} ms of data')

    repaired = tmp_path / 'repaired.mcap'
    assert repair.main([str(killed), str(repaired)]) == 0
    _check_repaired(repaired, recovered)


def test_failed_starts_leave_no_file_and_one_line(tmp_path, ros_env):
    # A bad exclude expression, an unwritable path, broken ROS arguments: the command can be
    # rerun as is once fixed, because nothing is left behind.
    output = tmp_path / 'out.mcap'
    cases = [(['-a', '-x', '(', '-o', str(output)], 'not a valid regular expression'),
             (['-a', '-o', '/proc/x.mcap'], "'/proc/x.mcap' cannot be created"),
             (['-a', '-o', str(tmp_path / 'missing' / 'x.mcap')], 'does not exist'),
             (['-a', '-o', str(output), '--ros-args', '-r', 'bad'], 'ROS arguments')]
    import subprocess
    for argv, expected in cases:
        result = subprocess.run([sys.executable, '-m', 'ehas_log.bag.record', *argv],
                                capture_output=True, text=True, env=ros_env, timeout=60)
        ours = [line for line in result.stderr.splitlines() if line.startswith('record:')]
        assert result.returncode == 2 and len(ours) == 1 and expected in ours[0], result.stderr
        assert 'Traceback' not in result.stderr
        assert sorted(p.name for p in tmp_path.iterdir()) == [], argv
    assert not Path('/proc/x.mcap').exists()
