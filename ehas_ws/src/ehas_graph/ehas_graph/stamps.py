"""Time as integer nanoseconds, stamps, and the stamp-keyed lockstep buffer (no rclpy).

Stamps are exact integers so that the lockstep matches samples by equality: ``s_k = start + k T``
with T a whole number of nanoseconds.
"""
from ehas_graph.contract import DEFAULT_BUFFER_CAPACITY

NANOSECONDS = 1_000_000_000


def seconds_to_ns(seconds):
    """``seconds`` (s) as the nearest integer nanoseconds."""
    return round(seconds * NANOSECONDS)


def ns_to_seconds(nanoseconds):
    """``nanoseconds`` (ns) in seconds (float)."""
    return nanoseconds / NANOSECONDS


def stamp_to_ns(stamp):
    """Integer nanoseconds of a builtin_interfaces/Time-like ``stamp`` (``sec``, ``nanosec``)."""
    return stamp.sec * NANOSECONDS + stamp.nanosec


def set_stamp(stamp, nanoseconds):
    """Write integer ``nanoseconds`` into a builtin_interfaces/Time-like ``stamp``."""
    stamp.sec, stamp.nanosec = divmod(nanoseconds, NANOSECONDS)


class StampBuffer:
    """Samples keyed by their stamp (integer ns), each served exactly once, in stamp order.

    A sample whose stamp is not newer than the last served one is stale (left over from an
    aborted episode) and refused; a second sample with a stamp already buffered is a duplicate
    and refused. Nothing is ever served for a stamp other than its own.

    Parameters
    ----------
    capacity : int
        Buffered samples beyond which those older than the served stamp are pruned.
    """

    def __init__(self, capacity=DEFAULT_BUFFER_CAPACITY):
        self.capacity = capacity
        self._samples = {}
        self.last_served = None

    def __len__(self):
        return len(self._samples)

    def __contains__(self, stamp):
        return stamp in self._samples

    def put(self, stamp, value):
        """Buffer ``value`` for ``stamp`` (ns); return None, or why it was refused."""
        if self.last_served is not None and stamp <= self.last_served:
            return (f'stale sample stamped {stamp} ns (already served up to '
                    f'{self.last_served} ns)')
        if stamp in self._samples:
            return f'duplicate sample stamped {stamp} ns'
        self._samples[stamp] = value
        return None

    def get(self, stamp):
        """The sample buffered for ``stamp`` (ns) without serving it, or None."""
        return self._samples.get(stamp)

    def take(self, stamp):
        """Remove and return the sample stamped ``stamp`` (ns), or None if it has not arrived."""
        value = self._samples.pop(stamp, None)
        if value is None:
            return None
        self.last_served = stamp
        if len(self._samples) > self.capacity:
            self._samples = {s: v for s, v in self._samples.items() if s > stamp}
        return value

    def oldest(self):
        """Smallest buffered stamp (ns), or None if the buffer is empty."""
        return min(self._samples) if self._samples else None

    def clear(self):
        """Forget all samples and the served stamp (a reset)."""
        self._samples.clear()
        self.last_served = None
