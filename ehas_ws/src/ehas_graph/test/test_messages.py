"""The CDR fast path of the contract's messages agrees with rclpy's serializer."""
import math

import pytest

pytest.importorskip('rclpy')

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from ehas_graph.messages import (JointReader, JointStateLayout, WrenchStampedLayout,  # noqa: E402
                                 decode_clock, encode_clock, joint_value, read_force_x)


JOINT_STATE_LAYOUTS = [
    (['piston'], (1, 1, 1), ''), (['servo_valve'], (0, 0, 1), ''),
    (['a', 'bb', 'ccc', 'dddd', 'eeeee', 'f'], (6, 0, 0), ''), (['piston'], (1, 1, 0), 'x'),
    ([], (0, 0, 0), 'abc'), (['p', 'q'], (2, 2, 2), 'frame1')]


def _joint_state(names, counts, frame_id, stamp_ns, values):
    n_position, n_velocity, _ = counts
    msg = JointState(name=names, position=values[:n_position],
                     velocity=values[n_position:n_position + n_velocity],
                     effort=values[n_position + n_velocity:])
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


@pytest.mark.parametrize('names, counts, frame_id', JOINT_STATE_LAYOUTS)
def test_joint_state_cdr_layout_agrees_with_rclpy(names, counts, frame_id):
    layout = JointStateLayout(names, counts, frame_id)
    stamp_ns = 12 * 1_000_000_000 + 345
    values = [math.pi + 0.1 * i for i in range(sum(counts))]
    msg = _joint_state(names, counts, frame_id, stamp_ns, values)
    assert deserialize_message(layout.encode(stamp_ns, *values), JointState) == msg
    assert layout.decode(serialize_message(msg)) == (stamp_ns, tuple(values))
    for other_names, other_counts, other_frame in JOINT_STATE_LAYOUTS:
        if (other_names, other_counts, other_frame) != (names, counts, frame_id):
            other = _joint_state(other_names, other_counts, other_frame, stamp_ns,
                                 [1.0] * sum(other_counts))
            assert layout.decode(serialize_message(other)) is None


def test_joint_reader_reads_any_joint_state_and_wrench_and_clock_codecs():
    reader = JointReader('piston', 'position', (1, 1, 1))
    fast = _joint_state(['piston'], (1, 1, 1), '', 5, [0.25, 1.0, 2.0])
    assert reader.read(serialize_message(fast)) == (5, 0.25)
    other = _joint_state(['rod', 'piston'], (2, 0, 0), 'base', 7, [0.5, 0.125])
    assert reader.read(serialize_message(other)) == (7, 0.125)
    missing = _joint_state(['rod'], (1, 0, 0), '', 9, [0.5])
    stamp, value = reader.read(serialize_message(missing))
    assert stamp == 9 and math.isnan(value)
    with pytest.raises(ValueError, match='effort'):
        JointReader('piston', 'effort', (1, 1, 0))
    # Two fields from one decode, on the fast path and on the general one.
    both = JointReader('piston', 'position', (1, 1, 0), also='velocity')
    reference = _joint_state(['piston'], (1, 1, 0), '', 11, [0.25, -0.5])
    assert both.read_both(serialize_message(reference)) == (11, 0.25, -0.5)
    other = _joint_state(['rod', 'piston'], (2, 2, 0), 'base', 13, [0.5, 0.125, 1.0, 2.0])
    assert both.read_both(serialize_message(other)) == (13, 0.125, 2.0)
    with pytest.raises(ValueError, match='effort'):
        JointReader('piston', 'position', (1, 1, 0), also='effort')

    wrench = WrenchStamped()
    wrench.header.frame_id = 'piston'
    wrench.header.stamp.sec, wrench.header.stamp.nanosec = 3, 7
    wrench.wrench.force.x, wrench.wrench.torque.z = -123.25, 4.0
    layout = WrenchStampedLayout('piston')
    assert layout.decode(serialize_message(wrench)) == (3_000_000_007,
                                                        (-123.25, 0.0, 0.0, 0.0, 0.0, 4.0))
    assert deserialize_message(layout.encode(3_000_000_007, (-123.25, 0.0, 0.0),
                                             (0.0, 0.0, 4.0)), WrenchStamped) == wrench
    other_frame = WrenchStampedLayout('world')
    assert other_frame.decode(serialize_message(wrench)) is None
    assert read_force_x(serialize_message(wrench), other_frame) == (3_000_000_007, -123.25)

    clock = deserialize_message(encode_clock(5_000_000_009), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (5, 9)
    assert decode_clock(encode_clock(5_000_000_009)) == 5_000_000_009
    assert decode_clock(serialize_message(clock)) == 5_000_000_009


def test_joint_value():
    assert joint_value(['piston'], [0.1], 'piston') == 0.1
    assert joint_value(['rod', 'piston'], [1.0, 0.2], 'piston') == 0.2
    assert math.isnan(joint_value(['rod'], [1.0], 'piston'))
    assert math.isnan(joint_value(['piston'], [], 'piston'))


@pytest.mark.parametrize('names, positions, problem', [
    (['piston'], [0.1], None), (['piston'], [math.nan], None),
    (['rod', 'piston'], [1.0, 2.0], None),
    (['rod'], [0.1], "no joint 'piston' (joints ['rod'])"),
    (['piston'], [], "no position entry for joint 'piston' (0 entries for joints ['piston'])")])
def test_joint_reader_says_what_is_missing(names, positions, problem):
    reader = JointReader('piston', 'position', (1, 1, 1))
    data = serialize_message(JointState(name=names, position=positions))
    assert reader.problem(data) == problem
    if problem is not None:
        assert math.isnan(reader.read(data)[1])
