"""Tabulated scenario: a measured duty cycle read from CSV or YAML (ROS-free core).

Time, load and optionally reference columns, linearly interpolated and held constant outside the
file's time range; without a reference column the excavator cycle's reference is used. The
design and its reasons are in docs/scenario.md.
"""
import csv
import numbers
import os
from dataclasses import dataclass, field

import numpy as np
import yaml

from ehas_load_profile.checks import as_result, as_times, check_number
from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.excavator import PAPER_STROKE_LENGTH, ExcavatorScenario

#: File extensions accepted by :meth:`FileScenario.from_file`.
FILE_EXTENSIONS = ('.csv', '.yaml', '.yml')

_COLUMNS_REQUIRED = ('time', 'load')
_COLUMNS_OPTIONAL = ('reference',)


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
        stroke_length = check_number('stroke_length', self.stroke_length)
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
        _validate_profile(time, load, reference, check_number('stroke_length', stroke_length),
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
        times, scalar = as_times(t)
        return as_result(np.interp(times, self.time_samples, self.reference_samples), scalar)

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
        times, scalar = as_times(t)
        segment = np.clip(np.searchsorted(self.time_samples, times, side='right') - 1,
                          0, self.time_samples.size - 2)
        inside = (times >= self.time_samples[0]) & (times < self.time_samples[-1])
        return as_result(np.where(inside, self._reference_slopes[segment], 0.0), scalar)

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
        times, scalar = as_times(t)
        return as_result(np.interp(times, self.time_samples, self.load_samples), scalar)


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
