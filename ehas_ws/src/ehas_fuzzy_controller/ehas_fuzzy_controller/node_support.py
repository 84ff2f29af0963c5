"""Timing statistics of the controller node (ROS-free, testable without rclpy).

The stamps, the lockstep buffer and the node runtime the three nodes share are in the
``ehas_graph`` package.
"""
import math

import numpy as np

from ehas_graph.stamps import seconds_to_ns


class PeriodMonitor:
    """Statistics of a periodic loop's activation times (jitter, missed periods).

    Parameters
    ----------
    period : float
        Nominal period T (s), > 0.
    """

    def __init__(self, period):
        self.period_ns = seconds_to_ns(period)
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
