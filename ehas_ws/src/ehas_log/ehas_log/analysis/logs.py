"""Recorded runs (MCAP logs of the node graph) as time-aligned arrays for the metrics."""
import dataclasses
import json
import math
import os
from dataclasses import dataclass

import numpy as np

from ehas_log.analysis.checks import AnalysisError
from ehas_log.analysis.oscillation import ChatteringSettings
from ehas_log.analysis.summary import metrics

#: Contract topics (architecture.md), relative to the graph's namespace.
STATE_TOPIC = 'actuator/state'
COMMAND_TOPIC = 'actuator/valve_command'
DIAGNOSTICS_TOPIC = 'actuator/diagnostics'
REFERENCE_TOPIC = 'scenario/reference'
LOAD_TOPIC = 'scenario/load'
STATUS_TOPIC = 'episode/status'
DIAGNOSTIC_NAMES = ('chamber1_pressure', 'chamber2_pressure', 'load_pressure',
                    'internal_leakage_flow', 'friction_force', 'spool_position')
#: What the realtime plant's tick before each state integrated (docs/interfaces.md): taken from
#: the diagnostics stamped like the state, never interpolated.
TICK_NAMES = ('tick', 'tick_duration', 'tick_substeps', 'applied_command', 'applied_load')
_NS_PER_S = 1_000_000_000
_NS_PER_S = 1_000_000_000
#: A step between consecutive states longer than this many median steps is a recording gap.
GAP_FACTOR = 1.5


@dataclass(frozen=True, eq=False)
class LogSeries:
    """Time-aligned arrays of one run from a log (SI units, one row per ``actuator/state``).

    ``time`` is from the episode start (``start_time_ns`` of ``episode/status``) or, without a
    status, from the first state. Reference, load and command are the latest sample whose stamp
    is not after the state's stamp (in lockstep logs that is the sample with exactly that stamp);
    diagnostics are interpolated linearly and NaN outside their time range; NaN where no sample
    exists yet. ``gaps`` lists ``(t_before, t_after)`` (s) where consecutive states are more than
    ``GAP_FACTOR`` median periods apart: samples lost in recording (metrics across a gap are
    distorted, e.g. a held command jumps). ``ticks`` holds the :data:`TICK_NAMES` of a realtime
    plant's diagnostics at the state of the same stamp (NaN where none; empty without them).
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
    ticks: dict = dataclasses.field(default_factory=dict)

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


def _ticks(state_stamps, diagnostic_stamps, messages):
    """:data:`TICK_NAMES` at the states of the same stamp (NaN where none), {} without any."""
    with_ticks = [k for k, m in enumerate(messages) if TICK_NAMES[0] in m.message.name]
    if not with_ticks:
        return {}
    stamps = diagnostic_stamps[with_ticks]
    order = np.argsort(stamps, kind='stable')
    stamps = stamps[order]
    index = np.clip(np.searchsorted(stamps, state_stamps), 0, stamps.size - 1)
    found = stamps[index] == state_stamps
    ticks = {}
    for name in TICK_NAMES:
        values = np.array([_joint_value(messages[with_ticks[k]].message, 'position', name)
                           for k in order])
        ticks[name] = np.where(found, values[index], np.nan)
    return ticks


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
        if episode is not None:
            raise AnalysisError(f'{path}: episode {episode!r} asked for, but the log has no '
                                'episode/status messages of a started episode; omit the episode '
                                'to use the whole log')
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


def _default_label(reader):
    # A bag directory's name, a bare file's name without .mcap.
    if reader.source != reader.path:
        return os.path.basename(os.path.normpath(reader.source))
    return os.path.splitext(os.path.basename(reader.path))[0]


def load_log(path, namespace='', episode=None, label=None, recover=False):
    """Load a recorded run into time-aligned arrays.

    Parameters
    ----------
    path : str or os.PathLike
        MCAP file or rosbag2 bag directory with at least ``actuator/state`` (and for metrics
        ``scenario/reference`` and ``actuator/valve_command``).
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
    from ehas_log.bag.reader import BagReader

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
    ticks = _ticks(state_stamps, diagnostic_stamps, diagnostics_messages)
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
        label=label or _default_label(reader),
        time=time, stamp_ns=state_stamps, reference=reference, position=position,
        velocity=velocity, error=reference - position, command=command, load=load,
        diagnostics=diagnostics, settings=settings, gaps=gaps, ticks=ticks)
