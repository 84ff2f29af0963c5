"""Closed-loop metrics and chattering detection, on plain arrays or on MCAP logs.

Every metric takes numpy arrays (time in s, positions in m, command in V), so the tuner calls the
same functions on ROS-free episode results; :func:`load_log` turns a recorded log into those
arrays. Definitions and their reasons are in docs/logging.md.
"""
import dataclasses
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from ehas_pso_tuner.errors import TunerError

#: Contract topics (architecture.md), relative to the graph's namespace.
STATE_TOPIC = 'actuator/state'
COMMAND_TOPIC = 'actuator/valve_command'
DIAGNOSTICS_TOPIC = 'actuator/diagnostics'
REFERENCE_TOPIC = 'scenario/reference'
LOAD_TOPIC = 'scenario/load'
STATUS_TOPIC = 'episode/status'
DIAGNOSTIC_NAMES = ('chamber1_pressure', 'chamber2_pressure', 'load_pressure',
                    'internal_leakage_flow', 'friction_force', 'spool_position')
_NS_PER_S = 1_000_000_000
#: Reversals at the ends of a chattering interval with less than this fraction of the interval's
#: median swing are the moving average's echo of the burst, not chattering.
EDGE_SWING_FRACTION = 0.25
#: A step between consecutive states longer than this many median steps is a recording gap.
GAP_FACTOR = 1.5
#: Smallest reference move (m) into a hold for which overshoot is measured.
MIN_MOVE = 1e-6


class AnalysisError(TunerError):
    """Invalid input to a metric, or a log that lacks what the analysis needs."""


def _series(name, values, length=None):
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise AnalysisError(f'{name} must be a non-empty 1-D array; got shape {array.shape}')
    if length is not None and array.size != length:
        raise AnalysisError(f'{name} has {array.size} samples; allowed: {length}, the length '
                            'of time')
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise AnalysisError(f'{name}[{bad[0]}] = {array[bad[0]]} is not finite; metrics need '
                            'finite samples (cut an aborted episode at its last step)')
    return array


def _time(time):
    t = _series('time', time)
    if t.size > 1 and np.any(np.diff(t) <= 0):
        index = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise AnalysisError(f'time must increase strictly; time[{index + 1}] = {t[index + 1]} s '
                            f'follows time[{index}] = {t[index]} s')
    return t


def _widths(t):
    """Rectangle widths: ``t_{k+1} - t_k``, the last one repeating the previous (s)."""
    if t.size == 1:
        return np.zeros(1)
    widths = np.empty_like(t)
    widths[:-1] = np.diff(t)
    widths[-1] = widths[-2]
    return widths


def itae(time, error):
    """Integral of time-weighted absolute error, eq 37: ``sum_k t_k |e_k| dt_k``.

    Rectangle rule on the samples, ``dt_k = t_{k+1} - t_k`` (the last sample repeats the
    previous width), so on the control grid ``t_k = k T`` it equals the episode's
    ``sum_k t_k |e_k| T``.

    Parameters
    ----------
    time : array_like
        Sample times from the start of the run (s), strictly increasing.
    error : array_like
        Tracking error ``r - y`` (m).

    Returns
    -------
    float
        ITAE (m s^2).
    """
    t = _time(time)
    e = _series('error', error, t.size)
    return float(np.sum(t * np.abs(e) * _widths(t)))


def iae(time, error):
    """Integral of absolute error ``sum_k |e_k| dt_k`` (m s), the rectangle rule of :func:`itae`."""
    t = _time(time)
    e = _series('error', error, t.size)
    return float(np.sum(np.abs(e) * _widths(t)))


def max_abs_error(error):
    """Largest ``|e_k|`` (m)."""
    return float(np.max(np.abs(_series('error', error))))


def total_variation(command, initial=0.0):
    """Control-signal total variation ``sum_k |u_k - u_{k-1}|`` with ``u_{-1} = initial`` (V).

    With ``initial = 0`` this is the episode's ``total_variation`` (the controller starts from
    0 V).
    """
    u = _series('command', command)
    return float(np.abs(np.diff(u, prepend=float(initial))).sum())


@dataclass(frozen=True)
class Hold:
    """A segment where the reference is (nearly) constant, after a move from ``start_value``."""

    start: float
    end: float
    value: float
    start_value: float


def hold_segments(time, reference, rate_tolerance=1e-4, min_duration=0.2):
    """Find the segments where the reference holds still.

    Parameters
    ----------
    time, reference : array_like
        Sample times (s) and reference (m).
    rate_tolerance : float
        ``|dr/dt|`` below which the reference counts as holding (m/s).
    min_duration : float
        Shorter still segments are ignored (s).

    Returns
    -------
    list of Hold
        ``value`` is the median reference over the segment, ``start_value`` the reference
        where the move into the hold began.
    """
    t = _time(time)
    r = _series('reference', reference, t.size)
    if t.size < 2:
        return []
    rate = np.gradient(r, t)
    still = np.abs(rate) <= rate_tolerance
    holds = []
    k = 0
    move_start = 0
    while k < t.size:
        if not still[k]:
            k += 1
            continue
        first = k
        while k < t.size and still[k]:
            k += 1
        last = k - 1
        if t[last] - t[first] >= min_duration:
            # Median: the segment's ends may carry the first/last micrometres of a move.
            holds.append(Hold(float(t[first]), float(t[last]),
                              float(np.median(r[first:last + 1])), float(r[move_start])))
            move_start = last
    return holds


def overshoot(time, reference, position, rate_tolerance=1e-4, min_duration=0.2):
    """Largest overshoot past a held reference, absolute (m) and relative to the move (%).

    For every hold segment (:func:`hold_segments`) reached by a move of size
    ``d = value - start_value`` with ``|d| >= MIN_MOVE``, the overshoot is
    ``max(sign(d) (y - value), 0)`` over the hold; the percentage divides by ``|d|``. A hold
    that no move leads into (the initial rest) cannot be overshot and is skipped: the rate
    threshold also admits the first micrometres of the next minimum-jerk move into a hold, which
    would otherwise read as overshoot. Without any hold segment the run is treated as one step
    from its first to its final reference.

    Returns
    -------
    tuple of float
        ``(overshoot_m, overshoot_percent)``.
    """
    t = _time(time)
    r = _series('reference', reference, t.size)
    y = _series('position', position, t.size)
    holds = hold_segments(t, r, rate_tolerance, min_duration)
    if not holds:
        holds = [Hold(float(t[0]), float(t[-1]), float(r[-1]), float(r[0]))]
    worst_m, worst_percent = 0.0, 0.0
    for hold in holds:
        move = hold.value - hold.start_value
        if abs(move) < MIN_MOVE:
            continue
        inside = (t >= hold.start) & (t <= hold.end)
        direction = 1.0 if move > 0 else -1.0
        past = float(np.max(direction * (y[inside] - hold.value), initial=0.0))
        worst_m = max(worst_m, past)
        worst_percent = max(worst_percent, 100.0 * past / abs(move))
    return worst_m, worst_percent


def steady_state_error(time, reference, position, window=0.5, rate_tolerance=1e-4,
                       min_duration=0.2):
    """Largest ``|mean(e)|`` over the last ``window`` seconds of each hold segment (m).

    Without hold segments, the last ``window`` seconds of the run are used.
    """
    t = _time(time)
    r = _series('reference', reference, t.size)
    y = _series('position', position, t.size)
    if not window > 0:
        raise AnalysisError(f'window {window!r} s is not allowed; use a positive duration')
    holds = hold_segments(t, r, rate_tolerance, min_duration)
    ends = [(h.end, h.start) for h in holds] or [(float(t[-1]), float(t[0]))]
    worst = 0.0
    for end, start in ends:
        inside = (t <= end) & (t >= max(start, end - window))
        worst = max(worst, abs(float(np.mean(r[inside] - y[inside]))))
    return worst


@dataclass(frozen=True)
class ChatteringSettings:
    """Settings of the chattering detector (see :func:`chattering`).

    Attributes
    ----------
    min_amplitude : float or None
        Smallest swing between two turning points of the detrended signal that counts as a
        reversal (signal units; V for the command, m for the error). None: 1 % of the signal's
        peak-to-peak range.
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
                                'positive finite amplitude or None (1 % of peak-to-peak)')
        for name in ('trend_window', 'min_rate', 'window', 'merge_gap', 'min_duration'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value > 0):
                raise AnalysisError(f'{name} {value!r} is not allowed; use a positive finite '
                                    f'number ({"1/s" if name == "min_rate" else "s"})')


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
    x = _series('signal', signal)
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
    t = _time(time)
    x = _series('signal', signal, t.size)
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
    t = _time(time)
    x = _series('signal', signal, t.size)
    amplitude = settings.min_amplitude
    if amplitude is None:
        amplitude = 0.01 * float(np.ptp(x))
        if amplitude == 0.0:
            return ChatteringReport((), np.empty(0), 0.0)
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


def metrics(time, reference, position, command, chattering_settings=ChatteringSettings()):
    """All metrics of one run, on plain arrays (what the tuner calls on episode results).

    Returns
    -------
    dict
        ``itae`` (m s^2), ``iae`` (m s), ``max_error`` (m), ``overshoot`` (m),
        ``overshoot_percent`` (%), ``steady_state_error`` (m), ``total_variation`` (V),
        ``chattering`` (list of ``(start, end)`` s of the command), ``chattering_time`` (s).
    """
    t = _time(time)
    r = _series('reference', reference, t.size)
    y = _series('position', position, t.size)
    u = _series('command', command, t.size)
    error = r - y
    over_m, over_percent = overshoot(t, r, y)
    report = chattering(t, u, chattering_settings)
    return {
        'itae': itae(t, error),
        'iae': iae(t, error),
        'max_error': max_abs_error(error),
        'overshoot': over_m,
        'overshoot_percent': over_percent,
        'steady_state_error': steady_state_error(t, r, y),
        'total_variation': total_variation(u),
        'chattering': report.as_tuples(),
        'chattering_time': report.total_duration,
    }


def episode_metrics(result, chattering_settings=ChatteringSettings()):
    """:func:`metrics` of an ``episode.EpisodeResult`` over its completed steps.

    An aborted episode's arrays are NaN past ``result.steps``; the metrics cover the steps that
    ran (its ITAE stays ``inf`` in the result itself).
    """
    steps = int(result.steps)
    if steps < 1:
        raise AnalysisError(f'episode result has steps={steps}; no step to measure')
    rows = slice(0, steps)
    return metrics(result.time[rows], result.reference[rows], result.position[rows],
                   result.command[rows], chattering_settings)


@dataclass(frozen=True, eq=False)
class LogSeries:
    """Time-aligned arrays of one run from a log (SI units, one row per ``actuator/state``).

    ``time`` is from the episode start (``start_time_ns`` of ``episode/status``) or, without a
    status, from the first state. Reference, load and command are the latest sample whose stamp
    is not after the state's stamp (in lockstep logs that is the sample with exactly that stamp);
    diagnostics are interpolated linearly and NaN outside their time range; NaN where no sample
    exists yet. ``gaps`` lists ``(t_before, t_after)`` (s) where consecutive states are more than
    ``GAP_FACTOR`` median periods apart: samples lost in recording (metrics across a gap are
    distorted, e.g. a held command jumps).
    """

    label: str
    time: np.ndarray
    stamp_ns: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    error: np.ndarray
    command: np.ndarray
    load: np.ndarray
    diagnostics: dict
    settings: dict
    gaps: tuple = ()

    @property
    def chamber1_pressure(self):
        """Chamber 1 pressure (Pa), NaN without diagnostics."""
        return self.diagnostics['chamber1_pressure']

    @property
    def chamber2_pressure(self):
        """Chamber 2 pressure (Pa), NaN without diagnostics."""
        return self.diagnostics['chamber2_pressure']

    def complete(self):
        """The leading rows where reference, position and command are all known."""
        known = np.isfinite(self.reference) & np.isfinite(self.position) & np.isfinite(
            self.command)
        if not known.any():
            raise AnalysisError(f'{self.label}: no sample has reference, position and command')
        first = int(np.argmax(known))
        last = first + int(np.argmin(known[first:])) if not known[first:].all() else known.size
        return slice(first, last)

    def metrics(self, chattering_settings=ChatteringSettings()):
        """:func:`metrics` on the complete rows."""
        rows = self.complete()
        return metrics(self.time[rows], self.reference[rows], self.position[rows],
                       self.command[rows], chattering_settings)


def replace_label(series, label):
    """Return ``series`` with another legend label."""
    return dataclasses.replace(series, label=label)


def _find_topic(topics, relative, namespace):
    wanted = '/' + '/'.join(p for p in (namespace.strip('/'), relative) if p)
    if wanted in topics:
        return wanted
    if namespace:
        return None
    matches = sorted(t for t in topics if t.endswith('/' + relative))
    if len(matches) > 1:
        raise AnalysisError(f'topic {relative} exists in several namespaces {matches}; pass '
                            'namespace=')
    return matches[0] if matches else None


def _stamp_ns(message):
    stamp = message.header.stamp
    return stamp.sec * _NS_PER_S + stamp.nanosec


def _stamps(messages):
    """Header stamps; a log whose stamps are all zero falls back to log times (ns)."""
    stamps = np.array([_stamp_ns(m.message) for m in messages], dtype=np.int64)
    if stamps.size and not stamps.any():
        stamps = np.array([m.log_time_ns for m in messages], dtype=np.int64)
    return stamps


def _hold(stamps_at, stamps, values):
    """Latest value with stamp <= each of ``stamps_at`` (NaN before the first)."""
    out = np.full(stamps_at.shape, np.nan)
    if stamps.size == 0:
        return out
    order = np.argsort(stamps, kind='stable')
    stamps, values = stamps[order], np.asarray(values, dtype=np.float64)[order]
    index = np.searchsorted(stamps, stamps_at, side='right') - 1
    known = index >= 0
    out[known] = values[index[known]]
    return out


def _joint_value(message, field_name, joint=None):
    values = getattr(message, field_name)
    if joint is not None and joint in message.name:
        index = list(message.name).index(joint)
    else:
        index = 0
    return values[index] if len(values) > index else math.nan


def _episode_window(path, status_messages, episode):
    """``(start_ns, end_ns, status)`` of an episode from ``episode/status`` messages, or None."""
    statuses = []
    for message in status_messages:
        try:
            statuses.append(json.loads(message.message.data))
        except (ValueError, AttributeError):
            continue
    started = [s for s in statuses if s.get('status') in ('started', 'completed')
               and s.get('start_time_ns') is not None]
    if not started:
        return None
    numbers = sorted({s['episode'] for s in started})
    chosen = numbers[-1] if episode is None else episode
    if chosen not in numbers:
        raise AnalysisError(f'{path}: episode {episode!r} not in the log; episodes: '
                            f'{numbers}')
    status = [s for s in started if s['episode'] == chosen][-1]
    start = int(status['start_time_ns'])
    duration = status.get('duration')
    end = start + int(round(float(duration) * _NS_PER_S)) if duration else None
    return start, end, status


def load_log(path, namespace='', episode=None, label=None, recover=False):
    """Load a recorded run into time-aligned arrays.

    Parameters
    ----------
    path : str or os.PathLike
        MCAP file with at least ``actuator/state`` (and for metrics ``scenario/reference`` and
        ``actuator/valve_command``).
    namespace : str
        Graph namespace; '' finds the contract topics in whatever namespace they are (error if
        in several).
    episode : int, optional
        Episode number from ``episode/status`` (default the last one that started); without
        status messages the whole log is one run.
    label : str, optional
        Legend label (default the file name).
    recover : bool
        Read what can be read from a damaged file.

    Returns
    -------
    LogSeries
    """
    # Imported here so that the metrics stay usable without rclpy (the reader needs it).
    from ehas_pso_tuner.bag.reader import BagReader

    reader = BagReader(path, recover=recover)
    topics = reader.topics
    names = {relative: _find_topic(topics, relative, namespace) for relative in (
        STATE_TOPIC, COMMAND_TOPIC, DIAGNOSTICS_TOPIC, REFERENCE_TOPIC, LOAD_TOPIC, STATUS_TOPIC)}
    if names[STATE_TOPIC] is None:
        raise AnalysisError(f'{reader.path}: no {STATE_TOPIC} topic (namespace {namespace!r}); '
                            f'topics: {sorted(topics)}')
    present = [topic for topic in names.values() if topic is not None]
    by_topic = {topic: [] for topic in present}
    for message in reader.messages(present):
        by_topic[message.topic].append(message)
    window = _episode_window(reader.path, by_topic.get(names[STATUS_TOPIC], []), episode)

    def read(relative):
        return by_topic.get(names[relative], [])

    states = read(STATE_TOPIC)
    state_stamps = _stamps(states)
    keep = np.ones(state_stamps.size, dtype=bool)
    if window is not None:
        start_ns, end_ns, _ = window
        keep &= state_stamps >= start_ns
        if end_ns is not None:
            keep &= state_stamps < end_ns
    states = [m for m, k in zip(states, keep) if k]
    state_stamps = state_stamps[keep]
    # One row per stamp: a sim-mode plant re-sends a state (same stamp, same values) when its
    # command is late, and a recorder logs both copies.
    state_stamps, first = np.unique(state_stamps, return_index=True)
    states = [states[i] for i in first]
    if not states:
        raise AnalysisError(f'{reader.path}: no {STATE_TOPIC} message in the selected episode')
    origin = window[0] if window is not None else int(state_stamps[0])
    position = np.array([_joint_value(m.message, 'position', 'piston') for m in states])
    velocity = np.array([_joint_value(m.message, 'velocity', 'piston') for m in states])

    references = read(REFERENCE_TOPIC)
    reference = _hold(state_stamps, _stamps(references),
                      [_joint_value(m.message, 'position', 'piston') for m in references])
    commands = read(COMMAND_TOPIC)
    command = _hold(state_stamps, _stamps(commands),
                    [_joint_value(m.message, 'effort', 'servo_valve') for m in commands])
    loads = read(LOAD_TOPIC)
    load = _hold(state_stamps, _stamps(loads), [m.message.wrench.force.x for m in loads])
    diagnostics_messages = read(DIAGNOSTICS_TOPIC)
    diagnostic_stamps = _stamps(diagnostics_messages)
    diagnostics = {}
    for name in DIAGNOSTIC_NAMES:
        values = np.array([_joint_value(m.message, 'position', name)
                           if name in m.message.name else math.nan
                           for m in diagnostics_messages])
        series = np.full(state_stamps.shape, np.nan)
        known = np.isfinite(values)
        if known.any():
            stamps = diagnostic_stamps[known].astype(np.float64)
            inside = (state_stamps >= stamps.min()) & (state_stamps <= stamps.max())
            order = np.argsort(stamps)
            series[inside] = np.interp(state_stamps[inside].astype(np.float64), stamps[order],
                                       values[known][order])
        diagnostics[name] = series
    settings = reader.settings
    if window is not None:
        settings = dict(settings, episode_status=window[2])
    time = (state_stamps - origin) / _NS_PER_S
    steps = np.diff(time)
    gaps = ()
    if steps.size:
        late = np.flatnonzero(steps > GAP_FACTOR * np.median(steps))
        gaps = tuple((float(time[k]), float(time[k + 1])) for k in late)
    return LogSeries(
        label=label or os.path.splitext(os.path.basename(reader.path))[0],
        time=time, stamp_ns=state_stamps, reference=reference, position=position,
        velocity=velocity, error=reference - position, command=command, load=load,
        diagnostics=diagnostics, settings=settings, gaps=gaps)
