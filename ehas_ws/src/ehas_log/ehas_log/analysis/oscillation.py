"""Chattering detection: reversals of the detrended signal at a high rate, as time intervals."""
import math
from dataclasses import dataclass, field

import numpy as np

from ehas_log.analysis.checks import AnalysisError, series, time_axis

#: Reversals at the ends of a chattering interval with less than this fraction of the interval's
#: median swing are the moving average's echo of the burst, not chattering.
EDGE_SWING_FRACTION = 0.25
#: Default absolute floor of the relative reversal threshold, in signal units (V for the valve
#: command): a servo-valve amplifier input is not resolved below about a millivolt, and a
#: command at rest (rounding noise of 1e-14 V) has a tiny range whose 1 % would count noise.
DEFAULT_AMPLITUDE_FLOOR = 1e-3


@dataclass(frozen=True)
class ChatteringSettings:
    """Settings of the chattering detector (see :func:`chattering`).

    Attributes
    ----------
    min_amplitude : float or None
        Smallest swing between two turning points of the detrended signal that counts as a
        reversal (signal units; V for the command, m for the error), used as given. None: the
        relative threshold, ``relative_amplitude`` times the signal's peak-to-peak range, but
        at least ``amplitude_floor``.
    relative_amplitude : float
        Fraction of the peak-to-peak range used when ``min_amplitude`` is None (default 1 %).
    amplitude_floor : float
        Absolute lower bound of the relative threshold (signal units; default 1 mV for the
        command). Give a smaller one (or ``min_amplitude``) for signals in metres.
    trend_window : float
        Length of the centred moving average subtracted first (s): slower motion (the duty
        cycle) is removed, so chattering riding on a fast ramp still reverses. Chattering slower
        than about ``1 / trend_window`` is treated as motion.
    min_rate : float
        Reversals per second (in the sliding window) from which the signal chatters (1/s).
    window : float
        Sliding window for the reversal rate (s).
    merge_gap : float
        Chattering stretches separated by less than this are one interval (s).
    min_duration : float
        Shorter intervals are dropped (s).
    """

    min_amplitude: float = None
    relative_amplitude: float = 0.01
    amplitude_floor: float = DEFAULT_AMPLITUDE_FLOOR
    trend_window: float = 0.1
    min_rate: float = 10.0
    window: float = 0.2
    merge_gap: float = 0.2
    min_duration: float = 0.1

    def __post_init__(self):
        if self.min_amplitude is not None and not (
                isinstance(self.min_amplitude, (int, float)) and self.min_amplitude > 0
                and math.isfinite(self.min_amplitude)):
            raise AnalysisError(f'min_amplitude {self.min_amplitude!r} is not allowed; use a '
                                'positive finite amplitude or None (relative threshold)')
        for name in ('relative_amplitude', 'amplitude_floor', 'trend_window', 'min_rate',
                     'window', 'merge_gap', 'min_duration'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value > 0):
                unit = {'min_rate': '1/s', 'relative_amplitude': 'fraction of the range',
                        'amplitude_floor': 'signal units'}.get(name, 's')
                raise AnalysisError(f'{name} {value!r} is not allowed; use a positive finite '
                                    f'number ({unit})')


@dataclass(frozen=True)
class ChatteringInterval:
    """One interval where the signal chatters."""

    start: float
    end: float
    reversals: int
    rate: float
    amplitude: float

    @property
    def duration(self):
        """``end - start`` (s)."""
        return self.end - self.start


@dataclass(frozen=True)
class ChatteringReport:
    """Result of :func:`chattering`: intervals and the detector's inputs."""

    intervals: tuple
    reversal_times: np.ndarray = field(repr=False)
    min_amplitude: float = 0.0

    @property
    def total_duration(self):
        """Summed interval durations (s): one number for 'how much it chatters'."""
        return float(sum(i.duration for i in self.intervals))

    def as_tuples(self):
        """Intervals as ``[(start, end), ...]`` (s)."""
        return [(i.start, i.end) for i in self.intervals]


def turning_points(signal, min_amplitude):
    """Indices of the turning points of ``signal`` with hysteresis ``min_amplitude``.

    A running extremum becomes a turning point once the signal has moved back from it by at
    least ``min_amplitude``; smaller wiggles (noise, quantisation) are ignored. The start of the
    signal is not a turning point.
    """
    x = series('signal', signal)
    points = []
    high = low = extreme = 0
    direction = 0
    for k in range(1, x.size):
        value = x[k]
        if direction == 0:
            high = k if value > x[high] else high
            low = k if value < x[low] else low
            if x[high] - x[low] >= min_amplitude:
                direction = 1 if high > low else -1
                extreme = high if direction == 1 else low
        elif direction == 1:
            if value > x[extreme]:
                extreme = k
            elif x[extreme] - value >= min_amplitude:
                points.append(extreme)
                extreme, direction = k, -1
        else:
            if value < x[extreme]:
                extreme = k
            elif value - x[extreme] >= min_amplitude:
                points.append(extreme)
                extreme, direction = k, 1
    return np.asarray(points, dtype=np.int64)


def moving_average(time, signal, window):
    """Centred moving average over ``window`` seconds (sample count from the median step).

    The ends are padded with the edge values, so the average stays defined there.
    """
    t = time_axis(time)
    x = series('signal', signal, t.size)
    if t.size < 2:
        return x.copy()
    half = int(round(window / float(np.median(np.diff(t))) / 2))
    if half < 1:
        return x.copy()
    padded = np.pad(x, half, mode='edge')
    sums = np.cumsum(np.insert(padded, 0, 0.0))
    return (sums[2 * half + 1:] - sums[:-2 * half - 1]) / (2 * half + 1)


def chattering(time, signal, settings=ChatteringSettings()):
    """Detect the time intervals where ``signal`` chatters.

    Metric: the signal minus its centred moving average over ``trend_window`` is the chatter
    candidate; its turning points with hysteresis ``min_amplitude`` are the reversals; a
    reversal is chattering if the reversal rate in the window of length ``window`` centred on it
    is at least ``min_rate``. Consecutive chattering reversals less than
    ``merge_gap`` apart form one interval from the first to the last reversal whose swing is at
    least ``EDGE_SWING_FRACTION`` of the interval's median swing; intervals shorter than
    ``min_duration`` are dropped. A smooth trajectory reverses a few times per cycle (well
    below ``min_rate``); a chattering valve command reverses every few control periods.

    Parameters
    ----------
    time : array_like
        Sample times (s), strictly increasing.
    signal : array_like
        Valve command (V), tracking error (m), ...
    settings : ChatteringSettings

    Returns
    -------
    ChatteringReport
    """
    t = time_axis(time)
    x = series('signal', signal, t.size)
    amplitude = settings.min_amplitude
    if amplitude is None:
        amplitude = max(settings.relative_amplitude * float(np.ptp(x)), settings.amplitude_floor)
    residual = x - moving_average(t, x, settings.trend_window)
    points = turning_points(residual, amplitude)
    times = t[points]
    if times.size == 0:
        return ChatteringReport((), times, amplitude)
    half = settings.window / 2
    counts = (np.searchsorted(times, times + half, side='right')
              - np.searchsorted(times, times - half, side='left'))
    chattering_reversal = counts / settings.window >= settings.min_rate
    swings = np.abs(np.diff(residual[points], prepend=residual[0]))
    intervals = []
    group = []
    for index in np.flatnonzero(chattering_reversal):
        if group and times[index] - times[group[-1]] > settings.merge_gap:
            intervals.append(group)
            group = []
        group.append(index)
    if group:
        intervals.append(group)
    result = []
    for group in intervals:
        group = np.asarray(group)
        # The moving average smears a burst by trend_window / 2 on each side into a weak echo
        # (under 10 % of its swing for bursts faster than 1 / trend_window): trim it.
        strong = group[swings[group] >= EDGE_SWING_FRACTION * np.median(swings[group])]
        start, end = float(times[strong[0]]), float(times[strong[-1]])
        if end - start < settings.min_duration:
            continue
        inside = (times >= start) & (times <= end)
        reversals = int(np.count_nonzero(inside))
        result.append(ChatteringInterval(start, end, reversals, reversals / (end - start),
                                         float(np.median(swings[inside]))))
    return ChatteringReport(tuple(result), times, amplitude)
