"""Excavator scenario: piston reference trajectory and external load force (ROS-free core).

Two kinds of scenario share one interface (``reference(t)``, ``reference_rate(t)``, ``load(t)``,
``duration``):

* :class:`ExcavatorScenario`: a parametric dig cycle (extend, hold while digging, retract) with a
  digging force that rises to its peak and falls again. Every segment is a minimum-jerk quintic,
  so reference and load are C2 (continuous position, velocity and acceleration).
* :class:`FileScenario`: a measured duty cycle read from CSV or YAML (time, load and optionally
  reference), linearly interpolated and held constant outside the file's time range.

Sign convention (architecture.md topic contract): positions in metres from the fully retracted
end stop; a positive load force opposes extension.

The design and its reasons are in docs/scenario.md.
"""
import csv
import dataclasses
import math
import numbers
import os
from dataclasses import dataclass, field

import numpy as np
import yaml

from ehas_load_profile.errors import ScenarioError

#: Total stroke of the piston L (m), Table 2 of the paper.
PAPER_STROKE_LENGTH = 0.3

#: Names accepted by :func:`load_scenario` besides file paths.
SCENARIO_NAMES = ('excavator',)

#: File extensions accepted by :meth:`FileScenario.from_file`.
FILE_EXTENSIONS = ('.csv', '.yaml', '.yml')

_COLUMNS_REQUIRED = ('time', 'load')
_COLUMNS_OPTIONAL = ('reference',)


def _check_number(name, value):
    """Raise unless ``value`` is a finite real number (bool excluded); return it as float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ScenarioError(f'{name} = {value!r} is not a real number; allowed: a finite float')
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(f'{name} = {value!r} is not finite; allowed: a finite float')
    return value


def _as_times(t):
    """Return ``(times as float64 array, True if t was a scalar)``; reject non-finite times."""
    try:
        times = np.asarray(t, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioError(f'time t = {t!r} is not a number or array of numbers (s)') from None
    if not np.all(np.isfinite(times)):
        bad = times[~np.isfinite(times)].ravel()[0] if times.ndim else float(times)
        raise ScenarioError(f'time t = {bad!r} s is not finite; allowed: finite times in s')
    return times, times.ndim == 0


def _result(values, scalar):
    return float(values) if scalar else values


def _minimum_jerk(times, start_time, end_time):
    """Minimum-jerk blend from 0 to 1 over ``[start_time, end_time]`` and its time derivative.

    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` with ``tau`` clipped to [0, 1]: zero velocity and zero
    acceleration at both ends, which is what makes every scenario segment join C2.

    Parameters
    ----------
    times : numpy.ndarray
        Evaluation times (s).
    start_time, end_time : float
        Blend interval (s), ``end_time > start_time``.

    Returns
    -------
    blend : numpy.ndarray
        Blend value (1).
    blend_rate : numpy.ndarray
        Its time derivative (1/s).
    """
    span = end_time - start_time
    tau = np.clip((times - start_time) / span, 0.0, 1.0)
    blend = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    blend_rate = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / span
    return blend, blend_rate


@dataclass(frozen=True)
class ExcavatorScenario:
    """Parametric excavator dig cycle: reference trajectory and digging load.

    The reference holds at ``retracted_position``, extends to ``extended_position`` over
    ``[extend_start_time, extend_end_time]`` (bucket driven into the soil), holds while the bucket
    digs, and retracts over ``[retract_start_time, retract_end_time]``. The load rises from
    ``base_load`` to ``peak_load`` over ``[load_rise_start_time, peak_load_time]`` (soil resistance
    building up as the bucket fills) and falls back to ``base_load`` by ``load_fall_end_time``
    (bucket breaks out of the soil). All segments are minimum-jerk quintics.

    Parameters
    ----------
    duration : float
        Episode length (s), > 0; the paper runs about 20 s.
    stroke_length : float
        Total piston stroke L (m), > 0; Table 2: 0.3 m.
    end_stop_margin : float
        Minimum clearance (m) kept between the reference and either end stop, >= 0 and less than
        half the stroke.
    retracted_position : float
        Start, hold and end position (m), within ``[end_stop_margin, stroke_length -
        end_stop_margin]``.
    extended_position : float
        Digging position (m), greater than ``retracted_position`` and within the same range.
    extend_start_time, extend_end_time, retract_start_time, retract_end_time : float
        Segment times (s): ``0 <= extend_start_time < extend_end_time <= retract_start_time <
        retract_end_time <= duration``.
    base_load : float
        Load force outside the digging bump (N), finite (may be negative: a pulling load).
    peak_load : float
        Load force at ``peak_load_time`` (N), finite; the paper: 500 N.
    load_rise_start_time, peak_load_time, load_fall_end_time : float
        Load times (s): ``0 <= load_rise_start_time < peak_load_time < load_fall_end_time <=
        duration``; the paper: maximum at about 8 s.

    Raises
    ------
    ScenarioError
        If a field is not a finite number or breaks the ordering and ranges above; the message
        names the field, its value and what is allowed.
    """

    duration: float = 20.0
    stroke_length: float = PAPER_STROKE_LENGTH
    end_stop_margin: float = 0.02
    retracted_position: float = 0.05
    extended_position: float = 0.15
    extend_start_time: float = 1.0
    extend_end_time: float = 8.0
    retract_start_time: float = 12.0
    retract_end_time: float = 18.0
    base_load: float = 0.0
    peak_load: float = 500.0
    load_rise_start_time: float = 2.0
    peak_load_time: float = 8.0
    load_fall_end_time: float = 14.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _check_number(f.name, getattr(self, f.name)))
        if self.duration <= 0.0:
            raise ScenarioError(f'duration = {self.duration!r} s; allowed: > 0 s')
        if self.stroke_length <= 0.0:
            raise ScenarioError(f'stroke_length = {self.stroke_length!r} m; allowed: > 0 m')
        if not 0.0 <= self.end_stop_margin < 0.5 * self.stroke_length:
            raise ScenarioError(
                f'end_stop_margin = {self.end_stop_margin!r} m; allowed: >= 0 m and < half the '
                f'stroke ({0.5 * self.stroke_length!r} m)')
        low, high = self.end_stop_margin, self.stroke_length - self.end_stop_margin
        for name in ('retracted_position', 'extended_position'):
            value = getattr(self, name)
            if not low <= value <= high:
                raise ScenarioError(
                    f'{name} = {value!r} m; allowed: [{low!r}, {high!r}] m (the stroke '
                    f'[0, {self.stroke_length!r}] m less end_stop_margin at each end)')
        if self.extended_position <= self.retracted_position:
            raise ScenarioError(
                f'extended_position = {self.extended_position!r} m; allowed: greater than '
                f'retracted_position = {self.retracted_position!r} m')
        self._check_order(('extend_start_time', 'extend_end_time', 'retract_start_time',
                           'retract_end_time'), strict=(True, False, True))
        self._check_order(('load_rise_start_time', 'peak_load_time', 'load_fall_end_time'),
                          strict=(True, True))

    def _check_order(self, names, strict):
        """Check ``0 <= t_0 (<|<=) t_1 ... <= duration`` for the named time fields."""
        first = getattr(self, names[0])
        if first < 0.0:
            raise ScenarioError(f'{names[0]} = {first!r} s; allowed: >= 0 s')
        for previous, name, is_strict in zip(names[:-1], names[1:], strict):
            before, value = getattr(self, previous), getattr(self, name)
            if value < before or (is_strict and value == before):
                relation = 'greater than' if is_strict else 'at least'
                raise ScenarioError(
                    f'{name} = {value!r} s; allowed: {relation} {previous} = {before!r} s')
        last = getattr(self, names[-1])
        if last > self.duration:
            raise ScenarioError(
                f'{names[-1]} = {last!r} s; allowed: <= duration = {self.duration!r} s')

    def reference(self, t):
        """Piston position reference.

        Parameters
        ----------
        t : float or array_like
            Time (s), finite; before 0 and after ``duration`` the end values hold.

        Returns
        -------
        float or numpy.ndarray
            Reference position (m), same shape as ``t``.
        """
        times, scalar = _as_times(t)
        extend, _ = _minimum_jerk(times, self.extend_start_time, self.extend_end_time)
        retract, _ = _minimum_jerk(times, self.retract_start_time, self.retract_end_time)
        travel = self.extended_position - self.retracted_position
        return _result(self.retracted_position + travel * (extend - retract), scalar)

    def reference_rate(self, t):
        """Time derivative of :meth:`reference`.

        Parameters
        ----------
        t : float or array_like
            Time (s), finite.

        Returns
        -------
        float or numpy.ndarray
            Reference velocity (m/s), same shape as ``t``.
        """
        times, scalar = _as_times(t)
        _, extend_rate = _minimum_jerk(times, self.extend_start_time, self.extend_end_time)
        _, retract_rate = _minimum_jerk(times, self.retract_start_time, self.retract_end_time)
        travel = self.extended_position - self.retracted_position
        return _result(travel * (extend_rate - retract_rate), scalar)

    def load(self, t):
        """External load force on the rod (positive opposes extension).

        Parameters
        ----------
        t : float or array_like
            Time (s), finite.

        Returns
        -------
        float or numpy.ndarray
            Load force (N), same shape as ``t``.
        """
        times, scalar = _as_times(t)
        rise, _ = _minimum_jerk(times, self.load_rise_start_time, self.peak_load_time)
        fall, _ = _minimum_jerk(times, self.peak_load_time, self.load_fall_end_time)
        return _result(self.base_load + (self.peak_load - self.base_load) * (rise - fall), scalar)


def _validate_profile(time, load, reference, stroke_length, row_label):
    """Check a tabulated profile; ``row_label(i)`` names data row ``i`` (0-based) in messages."""
    columns = {'time': time, 'load': load}
    if reference is not None:
        columns['reference'] = reference
    for name, values in columns.items():
        if values.ndim != 1:
            raise ScenarioError(
                f'{name} has shape {values.shape}; allowed: one value per row (1-D)')
    lengths = {name: values.size for name, values in columns.items()}
    if len(set(lengths.values())) != 1:
        raise ScenarioError(f'columns have different lengths {lengths}; allowed: equal lengths')
    if time.size < 2:
        raise ScenarioError(f'too few rows: {time.size}; allowed: at least 2 rows to interpolate')
    for name, values in columns.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise ScenarioError(
                f'{row_label(bad[0])}: {name} = {float(values[bad[0]])!r} is not finite; '
                f'allowed: finite numbers')
    if time[0] < 0.0:
        raise ScenarioError(f'{row_label(0)}: time = {float(time[0])!r} s; allowed: >= 0 s')
    steps = np.flatnonzero(np.diff(time) <= 0.0)
    if steps.size:
        i = steps[0] + 1
        raise ScenarioError(
            f'{row_label(i)}: time = {float(time[i])!r} s is not greater than the previous row\'s '
            f'{float(time[i - 1])!r} s; allowed: strictly increasing time')
    if reference is not None:
        bad = np.flatnonzero((reference < 0.0) | (reference > stroke_length))
        if bad.size:
            raise ScenarioError(
                f'{row_label(bad[0])}: reference = {float(reference[bad[0]])!r} m is outside '
                f'the stroke; allowed: [0, {stroke_length!r}] m')


def _read_only(values):
    array = np.array(values, dtype=np.float64)
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class FileScenario:
    """Tabulated scenario (e.g. a measured excavator duty cycle), linearly interpolated.

    Between rows the load and the reference are interpolated linearly (so the reference rate is
    piecewise constant: the slope of the segment, right-continuous at rows); before the first row
    and after the last the first and last values hold and the reference rate is zero. Without a
    reference column the reference of ``default_reference`` is used.

    Parameters
    ----------
    time_samples : array_like
        Row times (s), strictly increasing, first >= 0, at least two rows.
    load_samples : array_like
        Load force at each row (N), finite; positive opposes extension.
    reference_samples : array_like or None
        Reference position at each row (m), within ``[0, stroke_length]``; None for the default.
    stroke_length : float
        Piston stroke L (m) that bounds the reference; default 0.3 m (Table 2).
    default_reference : ExcavatorScenario
        Supplies the reference when ``reference_samples`` is None.
    source : str
        Where the rows came from, used in error messages.

    Raises
    ------
    ScenarioError
        On any invalid row or setting; the message names the row and the problem.
    """

    time_samples: np.ndarray
    load_samples: np.ndarray
    reference_samples: np.ndarray | None = None
    stroke_length: float = PAPER_STROKE_LENGTH
    default_reference: ExcavatorScenario = field(default_factory=ExcavatorScenario)
    source: str = 'arrays'

    def __post_init__(self):
        stroke_length = _check_number('stroke_length', self.stroke_length)
        if stroke_length <= 0.0:
            raise ScenarioError(f'stroke_length = {stroke_length!r} m; allowed: > 0 m')
        if not isinstance(self.default_reference, ExcavatorScenario):
            raise ScenarioError(
                f'default_reference = {self.default_reference!r}; allowed: an ExcavatorScenario')
        try:
            time, load = _read_only(self.time_samples), _read_only(self.load_samples)
            reference = (None if self.reference_samples is None
                         else _read_only(self.reference_samples))
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f'{self.source}: columns are not numeric arrays ({exc})') from exc
        _validate_profile(time, load, reference, stroke_length,
                          lambda i: f'{self.source}: row {i + 1}')
        object.__setattr__(self, 'stroke_length', stroke_length)
        object.__setattr__(self, 'time_samples', time)
        object.__setattr__(self, 'load_samples', load)
        object.__setattr__(self, 'reference_samples', reference)
        # Segment slopes of the piecewise-linear reference, precomputed for reference_rate.
        object.__setattr__(self, '_reference_slopes',
                           None if reference is None else np.diff(reference) / np.diff(time))

    @property
    def duration(self):
        """Time of the last row (s)."""
        return float(self.time_samples[-1])

    @classmethod
    def from_file(cls, path, stroke_length=PAPER_STROKE_LENGTH, default_reference=None):
        """Read a scenario from a CSV or YAML file.

        CSV: a header row naming the columns ``time``, ``load`` and optionally ``reference`` (any
        order, case-insensitive), then one row per sample; blank lines and lines starting with
        ``#`` are skipped. YAML: a mapping with the keys ``time``, ``load`` and optionally
        ``reference``, each a list of numbers of equal length (numeric strings such as ``1e-3``,
        which YAML 1.1 does not read as numbers, are accepted).

        Parameters
        ----------
        path : str or os.PathLike
            File ending in .csv, .yaml or .yml.
        stroke_length : float
            Piston stroke L (m) that bounds the reference.
        default_reference : ExcavatorScenario or None
            Reference used when the file has none; None for ``ExcavatorScenario()``.

        Returns
        -------
        FileScenario

        Raises
        ------
        ScenarioError
            Unknown extension, unreadable file, missing or unknown columns, a non-numeric or
            non-finite cell, too few rows, non-increasing time, reference outside the stroke; the
            message names the file, the row (and the CSV line) and the problem.
        """
        path = os.fspath(path)
        extension = os.path.splitext(path)[1].lower()
        if extension not in FILE_EXTENSIONS:
            raise ScenarioError(
                f'scenario file {path!r} has extension {extension!r}; allowed: {FILE_EXTENSIONS}')
        if os.path.exists(path) and not os.path.isfile(path):
            # A FIFO or device would block the open or the read.
            raise ScenarioError(f'scenario file {path!r} is not a regular file; allowed: a '
                                'CSV or YAML file')
        try:
            with open(path, newline='', encoding='utf-8') as stream:
                parse = _parse_csv if extension == '.csv' else _parse_yaml
                columns, row_label = parse(stream, path)
        except OSError as exc:
            raise ScenarioError(f'scenario file {path!r} cannot be read: {exc.strerror}') from exc
        except UnicodeDecodeError:
            raise ScenarioError(f'scenario file {path!r} is not UTF-8 text; allowed: a CSV or '
                                'YAML text file') from None
        time = np.asarray(columns['time'], dtype=np.float64)
        load = np.asarray(columns['load'], dtype=np.float64)
        reference = columns.get('reference')
        reference = None if reference is None else np.asarray(reference, dtype=np.float64)
        _validate_profile(time, load, reference, _check_number('stroke_length', stroke_length),
                          row_label)
        return cls(time_samples=time, load_samples=load, reference_samples=reference,
                   stroke_length=stroke_length,
                   default_reference=(ExcavatorScenario() if default_reference is None
                                      else default_reference),
                   source=path)

    def reference(self, t):
        """Piston position reference: the file's column interpolated linearly, else the default.

        Parameters
        ----------
        t : float or array_like
            Time (s), finite; outside the file's time range the end values hold.

        Returns
        -------
        float or numpy.ndarray
            Reference position (m), same shape as ``t``.
        """
        if self.reference_samples is None:
            return self.default_reference.reference(t)
        times, scalar = _as_times(t)
        return _result(np.interp(times, self.time_samples, self.reference_samples), scalar)

    def reference_rate(self, t):
        """Time derivative of :meth:`reference`.

        For a file reference this is the slope of the linear segment containing ``t`` (the
        right-hand segment at a row time) and zero outside the file's time range.

        Parameters
        ----------
        t : float or array_like
            Time (s), finite.

        Returns
        -------
        float or numpy.ndarray
            Reference velocity (m/s), same shape as ``t``.
        """
        if self.reference_samples is None:
            return self.default_reference.reference_rate(t)
        times, scalar = _as_times(t)
        segment = np.clip(np.searchsorted(self.time_samples, times, side='right') - 1,
                          0, self.time_samples.size - 2)
        inside = (times >= self.time_samples[0]) & (times < self.time_samples[-1])
        return _result(np.where(inside, self._reference_slopes[segment], 0.0), scalar)

    def load(self, t):
        """External load force, interpolated linearly (positive opposes extension).

        Parameters
        ----------
        t : float or array_like
            Time (s), finite; outside the file's time range the end values hold.

        Returns
        -------
        float or numpy.ndarray
            Load force (N), same shape as ``t``.
        """
        times, scalar = _as_times(t)
        return _result(np.interp(times, self.time_samples, self.load_samples), scalar)


def _parse_number(text, where, column):
    try:
        return float(text)
    except (TypeError, ValueError):
        raise ScenarioError(f'{where}: {column} = {text!r} is not a number') from None


def _check_columns(names, where):
    """Check column names: required present, no unknown, no duplicates."""
    allowed = _COLUMNS_REQUIRED + _COLUMNS_OPTIONAL
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise ScenarioError(f'{where}: unknown column(s) {unknown}; allowed: {list(allowed)}')
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise ScenarioError(f'{where}: duplicated column(s) {duplicated}; allowed: each once')
    missing = [n for n in _COLUMNS_REQUIRED if n not in names]
    if missing:
        raise ScenarioError(
            f'{where}: missing column(s) {missing}; required: {list(_COLUMNS_REQUIRED)}, '
            f'optional: {list(_COLUMNS_OPTIONAL)}')


def _parse_csv(stream, path):
    """Return ``(columns, row_label)``; ``row_label(i)`` names data row ``i`` and its file line."""
    reader = csv.reader(stream)
    names = None
    columns = {}
    row_lines = []
    for cells in reader:
        if not cells or all(not c.strip() for c in cells) or cells[0].lstrip().startswith('#'):
            continue
        if names is None:
            names = [c.strip().lower() for c in cells]
            _check_columns(names, f'{path}: header (line {reader.line_num})')
            columns = {n: [] for n in names}
            continue
        where = f'{path}: row {len(row_lines) + 1} (line {reader.line_num})'
        if len(cells) != len(names):
            raise ScenarioError(
                f'{where}: {len(cells)} cells; allowed: {len(names)} cells, one per header '
                f'column {names}')
        for name, cell in zip(names, cells):
            columns[name].append(_parse_number(cell.strip(), where, name))
        row_lines.append(reader.line_num)
    if names is None:
        raise ScenarioError(
            f'{path}: no header row; required: a header naming {list(_COLUMNS_REQUIRED)} '
            f'(optional {list(_COLUMNS_OPTIONAL)})')

    def row_label(i):
        return f'{path}: row {i + 1} (line {row_lines[i]})'

    return columns, row_label


def _parse_yaml(stream, path):
    """Return ``(columns, row_label)``: the columns as lists of floats, rows named by index."""
    try:
        document = yaml.safe_load(stream)
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{path}: not valid YAML ({exc})') from exc
    if not isinstance(document, dict):
        raise ScenarioError(
            f'{path}: top level is {type(document).__name__}; allowed: a mapping with keys '
            f'{list(_COLUMNS_REQUIRED + _COLUMNS_OPTIONAL)}')
    names = [str(k) for k in document]
    _check_columns(names, path)
    columns = {}
    for name, values in document.items():
        if not isinstance(values, list):
            raise ScenarioError(
                f'{path}: {name} is {type(values).__name__}; allowed: a list of numbers')
        parsed = []
        for i, value in enumerate(values):
            if isinstance(value, bool) or not isinstance(value, (numbers.Real, str)):
                raise ScenarioError(f'{path}: row {i + 1}: {name} = {value!r} is not a number')
            parsed.append(_parse_number(value, f'{path}: row {i + 1}', name))
        columns[str(name)] = parsed

    def row_label(i):
        return f'{path}: row {i + 1}'

    return columns, row_label
def sample(scenario, control_period, duration=None):
    """Sample a scenario on the control grid ``t_k = k * control_period``, k = 0..N-1.

    Parameters
    ----------
    scenario : ExcavatorScenario or FileScenario
        Anything with ``reference(t)``, ``load(t)`` and ``duration``.
    control_period : float
        Sampling period T (s), > 0.
    duration : float or None
        Length (s), > 0; None for ``scenario.duration``. ``N = round(duration / T)`` >= 1.

    Returns
    -------
    time : numpy.ndarray
        ``t_k`` (s), shape (N,).
    reference : numpy.ndarray
        ``r(t_k)`` (m), shape (N,).
    load : numpy.ndarray
        ``F(t_k)`` (N), shape (N,).

    Raises
    ------
    ScenarioError
        If ``control_period`` or ``duration`` is not a positive finite number or gives N < 1.
    """
    control_period = _check_number('control_period', control_period)
    if control_period <= 0.0:
        raise ScenarioError(f'control_period = {control_period!r} s; allowed: > 0 s')
    duration = _check_number('duration', scenario.duration if duration is None else duration)
    if duration <= 0.0:
        raise ScenarioError(f'duration = {duration!r} s; allowed: > 0 s')
    steps = round(duration / control_period)
    if steps < 1:
        raise ScenarioError(
            f'duration = {duration!r} s is shorter than half a control_period = '
            f'{control_period!r} s; allowed: at least one sample')
    # k * T (not a cumulative sum) so t_k is exactly what the node graph computes from k.
    time = np.arange(steps, dtype=np.float64) * control_period
    reference = np.asarray(scenario.reference(time), dtype=np.float64)
    load = np.asarray(scenario.load(time), dtype=np.float64)
    return time, reference, load


def load_scenario(name_or_path='excavator', **overrides):
    """Build a scenario from a name or a file path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        ``'excavator'`` for :class:`ExcavatorScenario`, otherwise a path ending in .csv, .yaml
        or .yml for :meth:`FileScenario.from_file`.
    **overrides
        For ``'excavator'``: any :class:`ExcavatorScenario` field. For a file: ``stroke_length``
        and ``default_reference``.

    Returns
    -------
    ExcavatorScenario or FileScenario

    Raises
    ------
    ScenarioError
        Unknown name, unknown override, or any error of the scenario or file.
    """
    if isinstance(name_or_path, str) and name_or_path in SCENARIO_NAMES:
        allowed = [f.name for f in dataclasses.fields(ExcavatorScenario)]
        unknown = sorted(set(overrides) - set(allowed))
        if unknown:
            raise ScenarioError(
                f'unknown excavator scenario setting(s) {unknown}; allowed: {allowed}')
        return ExcavatorScenario(**overrides)
    if not isinstance(name_or_path, (str, os.PathLike)) or not os.fspath(name_or_path):
        raise ScenarioError(
            f'scenario = {name_or_path!r}; allowed: one of {SCENARIO_NAMES} or a path ending in '
            f'{FILE_EXTENSIONS}')
    allowed = ['stroke_length', 'default_reference']
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ScenarioError(f'unknown file scenario setting(s) {unknown}; allowed: {allowed}')
    if os.path.splitext(os.fspath(name_or_path))[1].lower() not in FILE_EXTENSIONS:
        raise ScenarioError(
            f'scenario = {os.fspath(name_or_path)!r} is neither a scenario name {SCENARIO_NAMES} '
            f'nor a path ending in {FILE_EXTENSIONS}')
    return FileScenario.from_file(name_or_path, **overrides)
