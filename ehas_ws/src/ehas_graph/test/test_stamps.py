"""Integer-nanosecond time and the stamp-keyed lockstep buffer (no rclpy)."""
from types import SimpleNamespace

from ehas_graph.stamps import StampBuffer, ns_to_seconds, seconds_to_ns, set_stamp, stamp_to_ns


def test_stamp_buffer_serves_each_stamp_once():
    buffer = StampBuffer()
    assert buffer.put(2000, 'b') is None and buffer.put(1000, 'a') is None
    assert 'duplicate' in buffer.put(1000, 'x')
    assert buffer.oldest() == 1000
    assert buffer.take(1500) is None
    assert buffer.take(1000) == 'a' and buffer.take(1000) is None
    assert 'stale' in buffer.put(1000, 'again') and 'stale' in buffer.put(500, 'old')
    assert buffer.take(2000) == 'b' and len(buffer) == 0
    buffer.clear()
    assert buffer.put(500, 'after reset') is None


def test_stamp_buffer_prunes_samples_older_than_the_served_one():
    buffer = StampBuffer(capacity=3)
    for stamp in (1, 2, 3, 10, 11):
        buffer.put(stamp, stamp)
    assert buffer.take(10) == 10
    assert len(buffer) == 1 and buffer.oldest() == 11


def test_seconds_and_stamps_round_trip_in_whole_nanoseconds():
    assert seconds_to_ns(1e-3) == 1_000_000 and seconds_to_ns(20.0) == 20_000_000_000
    assert ns_to_seconds(2_500_000_000) == 2.5
    stamp = SimpleNamespace(sec=0, nanosec=0)
    set_stamp(stamp, 12_000_000_345)
    assert (stamp.sec, stamp.nanosec) == (12, 345) and stamp_to_ns(stamp) == 12_000_000_345
