"""Lockstep and timing helpers of the controller node (ROS-free, unit-testable without rclpy).

The plant package has its own copy of :class:`StampBuffer` and :func:`spin_lockstep`: the
controller never imports plant code and both packages are independent of each other
(docs/architecture.md).
"""
import math
import os
import time

import numpy as np

#: Stamp-keyed samples kept at most before old ones are pruned (4x the largest lookahead window
#: of the load profile, docs/interfaces.md).
DEFAULT_BUFFER_CAPACITY = 1000


def stamp_to_ns(stamp):
    """Integer nanoseconds of a builtin_interfaces/Time-like ``stamp`` (``sec``, ``nanosec``)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(stamp, nanoseconds):
    """Write integer ``nanoseconds`` into a builtin_interfaces/Time-like ``stamp``."""
    stamp.sec, stamp.nanosec = divmod(nanoseconds, 1_000_000_000)


def joint_value(names, values, joint):
    """Value of ``joint`` in a JointState field (``names`` parallel to ``values``); NaN if absent.

    A missing joint or a field shorter than the name list reads as NaN, which the safety layer
    refuses like any other non-finite feedback.
    """
    if names and names[0] == joint:
        index = 0
    else:
        try:
            index = list(names).index(joint)
        except ValueError:
            return math.nan
    return float(values[index]) if index < len(values) else math.nan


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

    def put(self, stamp, value):
        """Buffer ``value`` for ``stamp``; return None, or why it was refused."""
        if self.last_served is not None and stamp <= self.last_served:
            return (f'stale sample stamped {stamp} ns (already served up to '
                    f'{self.last_served} ns)')
        if stamp in self._samples:
            return f'duplicate sample stamped {stamp} ns'
        self._samples[stamp] = value
        return None

    def take(self, stamp):
        """Remove and return the sample stamped ``stamp``, or None if it has not arrived."""
        value = self._samples.pop(stamp, None)
        if value is None:
            return None
        self.last_served = stamp
        if len(self._samples) > self.capacity:
            self._samples = {s: v for s, v in self._samples.items() if s > stamp}
        return value

    def oldest(self):
        """Smallest buffered stamp, or None if the buffer is empty."""
        return min(self._samples) if self._samples else None

    def clear(self):
        """Forget all samples and the served stamp (a reset)."""
        self._samples.clear()
        self.last_served = None


def spin_lockstep(executor, polled, is_hot, service_interval=0.005, spin_budget=1e-3,
                  idle_timeout=0.1):
    """Spin until interrupted; while lockstep traffic flows, take its messages directly.

    rclpy's executor costs a few hundred microseconds per message (docs/interfaces.md,
    measurements), more than the whole lockstep budget of a control period. While ``is_hot()``
    this loop instead polls ``take_message`` on the lockstep subscriptions for ``spin_budget``
    seconds, yielding the CPU between polls (the peer usually answers within that), and then
    blocks in a wait set on just those subscriptions, so a slow peer costs no CPU. Services,
    parameters and timers are still served through the executor, every ``service_interval``
    seconds while hot and continuously while idle.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    polled : list of (subscription, callback)
        Lockstep subscriptions and the callbacks they were created with (the executor may also
        deliver to the same callbacks).
    is_hot : callable
        Returns True while the node expects lockstep messages.
    service_interval : float
        Wall seconds between executor passes while hot (bounds the delay of a parameter change
        or a service call during an episode).
    spin_budget : float
        Seconds of busy polling before blocking.
    idle_timeout : float
        Executor wait (s) while not hot; bounds the reaction to a signal.
    """
    # The low-level wait set is what rclpy.wait_for_message uses; the executor's would add the
    # node's services and timers to every wait.
    from rclpy.impl.implementation_singleton import rclpy_implementation
    wait_set = rclpy_implementation.WaitSet(len(polled), 0, 0, 0, 0, 0, executor.context.handle)
    handles = [(sub.handle, sub.msg_type, sub.raw, callback) for sub, callback in polled]
    next_service = 0.0
    while executor.context.ok():
        if not is_hot():
            executor.spin_once(timeout_sec=idle_timeout)
            continue
        now = time.monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = time.monotonic() + service_interval
        spin_until = now + spin_budget
        while True:
            took = False
            for handle, msg_type, raw, callback in handles:
                taken = handle.take_message(msg_type, raw)
                if taken is not None:
                    callback(taken[0])
                    took = True
            if took:
                spin_until = time.monotonic() + spin_budget
                continue
            now = time.monotonic()
            if now >= spin_until or now >= next_service or not is_hot():
                break
            # On 2 cores both peers poll; yielding lets the DDS receive threads (and the peer)
            # run instead of waiting for the end of a time slice.
            os.sched_yield()
        if now < next_service and is_hot():
            wait_set.clear_entities()
            for handle, _, _, _ in handles:
                wait_set.add_subscription(handle)
            wait_set.wait(int((next_service - now) * 1e9))

def spin_periodic(executor, period, polled, on_tick, service_interval=0.005):
    """Spin until interrupted, calling ``on_tick()`` every ``period`` seconds (realtime mode).

    A deadline loop on the monotonic clock instead of an executor timer: rclpy's executor costs a
    few hundred microseconds per timer or subscription callback, which at 1 kHz would take most
    of a core per node. Before each tick the lockstep subscriptions are drained with
    ``take_message`` (so the tick sees the newest samples); services, parameters and timers are
    served through the executor every ``service_interval`` seconds. Ticks are scheduled at
    ``t_0 + n period``; after an overrun the missed ticks are skipped, not made up in a burst.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    period : float
        Tick period (s), > 0.
    polled : list of (subscription, callback)
        Subscriptions to drain before each tick and the callbacks they were created with.
    on_tick : callable
        Called once per period.
    service_interval : float
        Wall seconds between executor passes.
    """
    handles = [(sub.handle, sub.msg_type, sub.raw, callback) for sub, callback in polled]
    next_tick = time.monotonic()
    next_service = next_tick
    while executor.context.ok():
        now = time.monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = now + service_interval
            now = time.monotonic()
        if now < next_tick:
            time.sleep(min(next_tick, next_service) - now)
            continue
        for handle, msg_type, raw, callback in handles:
            while True:
                taken = handle.take_message(msg_type, raw)
                if taken is None:
                    break
                callback(taken[0])
        on_tick()
        next_tick += period
        if next_tick < now:
            next_tick += period * math.ceil((now - next_tick) / period)



class PeriodMonitor:
    """Statistics of a periodic loop's activation times (jitter, missed periods).

    Parameters
    ----------
    period : float
        Nominal period T (s), > 0.
    """

    def __init__(self, period):
        self.period_ns = int(round(period * 1e9))
        self.reset()

    def reset(self):
        """Start a new statistics window."""
        self._last = None
        self._intervals = []
        self.missed = 0

    def tick(self, now_ns):
        """Record an activation at ``now_ns`` (monotonic clock, ns)."""
        if self._last is not None:
            interval = now_ns - self._last
            self._intervals.append(interval)
            # An interval of about n periods means n - 1 activations did not happen.
            self.missed += max(0, int(round(interval / self.period_ns)) - 1)
        self._last = now_ns

    @property
    def count(self):
        """Intervals recorded in this window."""
        return len(self._intervals)

    def jitter_us(self, quantile):
        """``quantile`` (0..1) of ``|interval - T|`` in microseconds; NaN without intervals."""
        if not self._intervals:
            return math.nan
        deviation = np.abs(np.asarray(self._intervals, dtype=np.float64) - self.period_ns)
        return float(np.quantile(deviation, quantile)) * 1e-3
