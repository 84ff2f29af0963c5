"""Honest accounting of a realtime loop (ROS-free): periods, missed periods, late samples and
the loop's latencies.

Every node of a realtime graph counts what its own loop really did, so that an episode result
can state the steps that happened instead of the steps that were due (docs/interfaces.md,
"Realtime accounting"). :func:`diagnostic_level` maps the counts to the OK/WARN/ERROR level of
``/diagnostics``. :class:`LatencyStatistics` keeps the distribution of one latency of the loop
(e.g. sample stamp to command publish) in bounded memory, so a node can report its median and
p99 over hours.
"""
import dataclasses
import math

import numpy as np

from ehas_graph.stamps import seconds_to_ns

#: Missed fraction of a loop's periods above which a realtime episode result is degraded and
#: the node's diagnostics say WARN (the 1 kHz loop's goal under one CPU burner, issue 12).
DEGRADED_MISSED_FRACTION = 1e-2
#: Missed fraction above which the diagnostics say ERROR (the loop runs at a fraction of its
#: rate; tracking cannot be trusted).
ERROR_MISSED_FRACTION = 0.1


def missed_fraction(periods, missed):
    """Missed periods over the periods that were due (``periods + missed``); 0 when none."""
    due = periods + missed
    return missed / due if due else 0.0


def periods_missed(interval_ns, period_ns):
    """Activations of a loop of period ``period_ns`` that an interval of ``interval_ns`` between
    two activations shows missed (an interval of about n periods: n - 1)."""
    return max(0, int(round(interval_ns / period_ns)) - 1)


def diagnostic_level(periods, missed):
    """``'OK'``, ``'WARN'`` or ``'ERROR'`` for a loop that ran ``periods`` and missed ``missed``."""
    fraction = missed_fraction(periods, missed)
    if fraction > ERROR_MISSED_FRACTION:
        return 'ERROR'
    return 'WARN' if fraction > DEGRADED_MISSED_FRACTION else 'OK'


@dataclasses.dataclass
class LoopCount:
    """Cumulative counts of one loop (since start-up, or since :meth:`restart`).

    Attributes
    ----------
    periods : int
        Periods the loop executed.
    missed_periods : int
        Periods that were due but never ran (a late timer skips them).
    late_samples : int
        Executed periods without a new input sample (the sample was late or lost).
    """

    periods: int = 0
    missed_periods: int = 0
    late_samples: int = 0

    def add(self, missed, late):
        """Count one executed period that found ``missed`` periods skipped before it and (if
        ``late``) no new input sample."""
        self.periods += 1
        self.missed_periods += missed
        self.late_samples += bool(late)

    def restart(self):
        """Count from zero (a new episode)."""
        self.periods = self.missed_periods = self.late_samples = 0

    def fields(self):
        """``{'periods', 'missed_periods', 'late_samples', 'missed_fraction'}``."""
        return {'periods': self.periods, 'missed_periods': self.missed_periods,
                'late_samples': self.late_samples,
                'missed_fraction': missed_fraction(self.periods, self.missed_periods)}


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
        """Record an activation at ``now_ns`` (monotonic clock, ns); return the periods it
        shows were missed since the previous one."""
        missed = 0
        if self._last is not None:
            interval = now_ns - self._last
            self._intervals.append(interval)
            missed = periods_missed(interval, self.period_ns)
            self.missed += missed
        self._last = now_ns
        return missed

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


class LoopAccount:
    """What a realtime loop did: counts since start-up (:attr:`total`) and in the current
    episode (:attr:`episode`), and the level of the window since the last :meth:`level`.

    Parameters
    ----------
    period : float
        Nominal period T (s), > 0.
    """

    def __init__(self, period):
        self._period_ns = seconds_to_ns(period)
        self._last = None
        self.total = LoopCount()
        self.episode = LoopCount()
        self._window = LoopCount()

    def tick(self, now_ns, late):
        """Count one executed period at ``now_ns`` (monotonic, ns); ``late``: it found no new
        input sample."""
        missed = 0 if self._last is None else periods_missed(now_ns - self._last, self._period_ns)
        self._last = now_ns
        for count in (self.total, self.episode, self._window):
            count.add(missed, late)

    def level(self):
        """:func:`diagnostic_level` of the periods since the previous call."""
        level = diagnostic_level(self._window.periods, self._window.missed_periods)
        self._window.restart()
        return level


#: Latencies below this (s) fall in the lowest bin of :class:`LatencyStatistics`.
LATENCY_MIN_S = 1e-7
#: Latencies above this (s) fall in the highest bin (their exact maximum is kept apart).
LATENCY_MAX_S = 100.0
#: Bins per decade: neighbouring bin edges differ by 10**(1/100) - 1 = 2.3 %, the relative
#: resolution of the reported quantiles.
LATENCY_BINS_PER_DECADE = 100
_LATENCY_LOG_MIN = math.log10(LATENCY_MIN_S * 1e9)
_LATENCY_BINS = round(math.log10(LATENCY_MAX_S / LATENCY_MIN_S) * LATENCY_BINS_PER_DECADE)


class LatencyStatistics:
    """Distribution of one latency of a loop in constant memory (a log-spaced histogram).

    A node adds one latency per loop activation (thousands per second, for hours), so the
    samples are not kept: each falls in one of :data:`LATENCY_BINS_PER_DECADE` bins per decade
    between :data:`LATENCY_MIN_S` and :data:`LATENCY_MAX_S` (7 kB), and a quantile is the
    geometric centre of its bin (within 1.2 % of the true value). The count, the exact maximum
    and the latencies below zero (a stamp from a clock ahead of this one: another host) are
    kept apart; negative latencies count in the lowest bin.
    """

    def __init__(self):
        self._counts = [0] * _LATENCY_BINS
        self.restart()

    def restart(self):
        """Forget every latency (a new episode or window)."""
        self._counts[:] = [0] * _LATENCY_BINS
        self.count = 0
        self.negative = 0
        self.max_ns = None

    def add(self, latency_ns):
        """Add one latency of ``latency_ns`` (int, ns; may be negative)."""
        self.count += 1
        if self.max_ns is None or latency_ns > self.max_ns:
            self.max_ns = latency_ns
        if latency_ns <= 0:
            self.negative += latency_ns < 0
            index = 0
        else:
            index = min(max(int((math.log10(latency_ns) - _LATENCY_LOG_MIN)
                                * LATENCY_BINS_PER_DECADE), 0), _LATENCY_BINS - 1)
        self._counts[index] += 1

    def quantile(self, q):
        """The ``q`` quantile (0..1) of the latencies in s; NaN without any.

        The bin that holds the ``ceil(q * count)``-th smallest latency (the lowest for q = 0),
        reported at its geometric centre; the maximum (q = 1) is exact.
        """
        if not self.count:
            return math.nan
        if q >= 1.0:
            return self.max_ns / 1e9
        rank = max(1, math.ceil(q * self.count))
        index = int(np.searchsorted(np.cumsum(self._counts), rank))
        return 10.0 ** (_LATENCY_LOG_MIN + (index + 0.5) / LATENCY_BINS_PER_DECADE) * 1e-9

    def summary(self):
        """``{'median_s', 'p99_s', 'max_s', 'samples', 'negative'}``: the quantiles in s (None
        without latencies, so the summary is valid JSON and YAML), the count, the negatives."""
        quantiles = {key: self.quantile(q) if self.count else None
                     for key, q in (('median_s', 0.5), ('p99_s', 0.99), ('max_s', 1.0))}
        return {**quantiles, 'samples': self.count, 'negative': self.negative}

    def fields(self, name):
        """:meth:`summary` with its keys prefixed by ``name_`` (for ``/diagnostics``)."""
        return {f'{name}_{key}': value for key, value in self.summary().items()}


class CommandLatency:
    """The latencies of the commands an actuator applies (the plant's or a driver's account).

    A command's stamp is the stamp of the sample it was computed from (docs/driver.md), so when
    the actuator applies it, ``now - stamp`` is the whole loop (sampling, transport both ways,
    the controller's timer phase) and ``now - arrival`` is the actuator's own part. Only the
    newest command counts: one that is replaced before it is applied was never applied.

    Attributes
    ----------
    sample_to_apply, arrival_to_apply : LatencyStatistics
        Sample stamp -> application (the clock of the stamps, ns) and command arrival ->
        application (a monotonic clock, ns).
    """

    def __init__(self):
        self.sample_to_apply = LatencyStatistics()
        self.arrival_to_apply = LatencyStatistics()
        self._pending = None

    def received(self, stamp_ns, arrival_ns):
        """A command stamped ``stamp_ns`` arrived at ``arrival_ns`` (monotonic, ns)."""
        self._pending = (stamp_ns, arrival_ns)

    def applied(self, clock_ns, monotonic_ns):
        """The newest command received takes effect now (``clock_ns`` on the stamps' clock,
        ``monotonic_ns`` on the arrivals'); nothing when no new command arrived."""
        if self._pending is None:
            return
        stamp_ns, arrival_ns = self._pending
        self._pending = None
        self.sample_to_apply.add(clock_ns - stamp_ns)
        self.arrival_to_apply.add(monotonic_ns - arrival_ns)

    def restart(self):
        """Forget every latency (a new episode)."""
        self.sample_to_apply.restart()
        self.arrival_to_apply.restart()

    def summary(self):
        """``{'sample_to_apply': {...}, 'arrival_to_apply': {...}}`` of
        :meth:`LatencyStatistics.summary` (the episode status field ``latency``)."""
        return {'sample_to_apply': self.sample_to_apply.summary(),
                'arrival_to_apply': self.arrival_to_apply.summary()}

    def fields(self):
        """Flat ``sample_to_apply_*`` and ``arrival_to_apply_*`` values for ``/diagnostics``."""
        return {**self.sample_to_apply.fields('sample_to_apply'),
                **self.arrival_to_apply.fields('arrival_to_apply')}
