"""Scenarios: piston reference trajectory and external load force (ROS-free core).

Three kinds of scenario share one interface (``reference(t)``, ``reference_rate(t)``,
``load(t)``, ``duration``): :class:`~ehas_load_profile.excavator.ExcavatorScenario`, a
parametric dig cycle, :class:`~ehas_load_profile.identification.IdentificationScenario`, the
excitation for identifying the plant, and :class:`~ehas_load_profile.duty_cycle.FileScenario`,
a measured duty cycle from CSV or YAML. This module builds one from a name or a path and samples
it on the control grid.

Sign convention (architecture.md topic contract): positions in metres from the fully retracted
end stop; a positive load force opposes extension. The design and its reasons are in
docs/scenario.md.
"""
import dataclasses
import os

import numpy as np

from ehas_load_profile.checks import check_number
from ehas_load_profile.duty_cycle import FILE_EXTENSIONS, FileScenario
from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.excavator import PAPER_STROKE_LENGTH, ExcavatorScenario
from ehas_load_profile.identification import IdentificationScenario

__all__ = ['ExcavatorScenario', 'FILE_EXTENSIONS', 'FileScenario', 'IdentificationScenario',
           'PAPER_STROKE_LENGTH', 'SCENARIO_NAMES', 'build_scenario', 'load_scenario', 'sample']

#: Scenarios by name (besides file paths), for :func:`load_scenario`.
_NAMED_SCENARIOS = {'excavator': ExcavatorScenario, 'identification': IdentificationScenario}
#: Names accepted by :func:`load_scenario` besides file paths.
SCENARIO_NAMES = tuple(_NAMED_SCENARIOS)
#: Excavator fields an identification scenario takes from the load-profile node's parameters.
_SHARED_FIELDS = ('duration', 'stroke_length', 'end_stop_margin')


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
    control_period = check_number('control_period', control_period)
    if control_period <= 0.0:
        raise ScenarioError(f'control_period = {control_period!r} s; allowed: > 0 s')
    duration = check_number('duration', scenario.duration if duration is None else duration)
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
        ``'excavator'`` for :class:`ExcavatorScenario`, ``'identification'`` for
        :class:`IdentificationScenario`, otherwise a path ending in .csv, .yaml or .yml for
        :meth:`FileScenario.from_file`.
    **overrides
        For a name: any field of its scenario class. For a file: ``stroke_length`` and
        ``default_reference``.

    Returns
    -------
    ExcavatorScenario, IdentificationScenario or FileScenario

    Raises
    ------
    ScenarioError
        Unknown name, unknown override, or any error of the scenario or file.
    """
    if isinstance(name_or_path, str) and name_or_path in SCENARIO_NAMES:
        kind = _NAMED_SCENARIOS[name_or_path]
        allowed = [f.name for f in dataclasses.fields(kind)]
        unknown = sorted(set(overrides) - set(allowed))
        if unknown:
            raise ScenarioError(
                f'unknown {name_or_path} scenario setting(s) {unknown}; allowed: {allowed}')
        return kind(**overrides)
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


def build_scenario(scenario, fields):
    """The scenario a load-profile node runs: its ``scenario`` parameter and the excavator fields.

    Parameters
    ----------
    scenario : str
        ``'excavator'``, ``'identification'`` or a CSV/YAML path.
    fields : dict
        Every :class:`ExcavatorScenario` field (the node's parameters). The excavator uses them
        all; the identification scenario takes ``duration``, ``stroke_length`` and
        ``end_stop_margin`` (its own design fields keep their defaults); a file takes the stroke
        and, when it has no reference column, the excavator's reference.

    Returns
    -------
    ExcavatorScenario, IdentificationScenario or FileScenario

    Raises
    ------
    ScenarioError
        If a field or the file is invalid (the message names it).
    """
    if scenario == 'identification':
        return IdentificationScenario(**{name: fields[name] for name in _SHARED_FIELDS})
    excavator = ExcavatorScenario(**fields)
    if scenario == 'excavator':
        return excavator
    return load_scenario(scenario, stroke_length=excavator.stroke_length,
                         default_reference=excavator)
