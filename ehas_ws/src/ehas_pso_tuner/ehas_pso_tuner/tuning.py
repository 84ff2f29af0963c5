"""Tuning run of the fuzzy PI gains: settings, the ask/tell loop, checkpoints, outputs, progress.

``run_tuning(settings, evaluator)`` drives a swarm optimiser (:mod:`ehas_pso_tuner.apso`) with
any evaluator that has ``evaluate(particles (n, 3)) -> fitness (n,)``: the ROS-free
:class:`~ehas_pso_tuner.fitness.BatchEvaluator` (:func:`make_batch_evaluator`) or a graph
evaluator that runs episodes on live nodes. After every iteration it writes a checkpoint
atomically; started again with the same checkpoint it continues with the next iteration, so a
crash or Ctrl-C loses nothing and repeats nothing. :func:`write_outputs` writes the results
file and a controller parameter file that loads with ``--params-file``.

Run without ROS: ``python -m ehas_pso_tuner.tuning --config tuning.yaml --output-dir DIR``.
"""
import argparse
import dataclasses
import datetime
import functools
import importlib.metadata
import math
import platform
import sys
import time
from pathlib import Path

import yaml

from ehas_fuzzy_controller.fis import RULE_TABLES
from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.scenario import FILE_EXTENSIONS, SCENARIO_NAMES, load_scenario, sample
from ehas_plant.errors import PlantError
from ehas_plant.model import DEFAULT_SUBSTEPS
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import episode
from ehas_pso_tuner.apso import SwarmOptimizer, SwarmSettings, make_optimizer
from ehas_pso_tuner.checkpoint import atomic_write_text, read_checkpoint, write_checkpoint
from ehas_pso_tuner.errors import TunerError, check_choice, check_integer, check_real
from ehas_pso_tuner.fitness import BatchEvaluator, FitnessSettings

EVALUATORS = ('batch', 'graph')
RECORD_MODES = ('initial_and_best', 'all')
GAIN_NAMES = ('error_gain', 'error_rate_gain', 'output_gain')

#: Half-width of the default search box around the default gains, in decades: the box spans
#: ``[g / 10, g * 10]`` for each gain. ITAE alone keeps improving towards ever stiffer gains
#: until the loop chatters or the valve saturates, so the box, not the optimiser, bounds the
#: answer: one decade either way covers every gain set that is still a sensible retune of the
#: hand-tuned controller while keeping the search away from gains that only a simulation with
#: an ideal sensor would tolerate.
DEFAULT_BOX_DECADES = 1.0

RESULTS_FORMAT = 'ehas_pso_tuner.results'

#: Settings that do not change what a run computes, so a checkpoint stays valid when they change.
_RESUME_INDEPENDENT = ('output_dir', 'record_episodes')


def _default_gains():
    return (float(episode.DEFAULT_GAINS.error_gain), float(episode.DEFAULT_GAINS.error_rate_gain),
            float(episode.DEFAULT_GAINS.output_gain))


def _default_box(index):
    gain = _default_gains()[index]
    factor = 10.0 ** DEFAULT_BOX_DECADES
    return (gain / factor, gain * factor)


def _check_pair(name, value, unit):
    if isinstance(value, (str, bytes)) or not hasattr(value, '__len__') or len(value) != 2:
        raise TunerError(f'{name}={value!r} is not allowed: use [lower, upper] in {unit}')
    lower = check_real(f'{name}[0]', value[0], unit=unit)
    upper = check_real(f'{name}[1]', value[1], unit=unit)
    if not lower < upper:
        raise TunerError(f'{name}={[lower, upper]!r} is not allowed: use lower < upper ({unit})')
    return (lower, upper)


@dataclasses.dataclass(frozen=True)
class TuningSettings:
    """Every setting of a tuning run, validated on construction (raises :class:`TunerError`).

    Optimiser (see :class:`~ehas_pso_tuner.apso.SwarmSettings`): ``algorithm``,
    ``n_particles``, ``n_iterations``, ``beta``, ``alpha0``, ``gamma``, ``inertia``,
    ``cognitive``, ``social``, ``space``, ``boundary``; defaults are the paper's APSO.

    Attributes
    ----------
    error_gain_bounds, error_rate_gain_bounds, output_gain_bounds : tuple of float
        Search box of KI (1/m), KP (s/m) and KU (V); default one decade either side of the
        default gains (:data:`DEFAULT_BOX_DECADES`).
    initial_gains : tuple of float
        ``(KI, KP, KU)`` evaluated as particle 0 of the first swarm; default the default gains.
    include_initial_gains : bool
        Put ``initial_gains`` into the first swarm (default True), so the result is never worse
        than them.
    seed : int
        Seed of the optimiser's random generator (>= 0).
    leakage_openings, aggregate, variation_weight
        Fitness (see :class:`~ehas_pso_tuner.fitness.FitnessSettings`).
    scenario : str
        ``'excavator'`` (the parametric scenario) or the path of a CSV/YAML scenario file.
    duration : float
        Episode length (s); the paper's 20 s.
    control_period : float
        Controller period T (s).
    n_substeps : int
        Plant RK4 substeps per control period.
    rule_table : str
        ``'literal'`` (Table 1 as printed) or ``'odd_symmetric'``.
    output_limit : float
        Controller command saturation (V).
    error_limit : float
        Episode abort threshold on the tracking error (m).
    evaluator : str
        ``'batch'`` (ROS-free episodes) or ``'graph'`` (live nodes; built by the tuner node).
    output_dir : str
        Directory of checkpoint, results and parameter file.
    record_episodes : str
        Graph episodes recorded to MCAP: ``'initial_and_best'`` or ``'all'``.
    """

    # The swarm fields and their defaults are SwarmSettings' (one source for both).
    algorithm: str = SwarmSettings.algorithm
    n_particles: int = SwarmSettings.n_particles
    n_iterations: int = SwarmSettings.n_iterations
    beta: float = SwarmSettings.beta
    alpha0: float = SwarmSettings.alpha0
    gamma: float = SwarmSettings.gamma
    inertia: float = SwarmSettings.inertia
    cognitive: float = SwarmSettings.cognitive
    social: float = SwarmSettings.social
    space: str = SwarmSettings.space
    boundary: str = SwarmSettings.boundary
    error_gain_bounds: tuple = dataclasses.field(default_factory=lambda: _default_box(0))
    error_rate_gain_bounds: tuple = dataclasses.field(default_factory=lambda: _default_box(1))
    output_gain_bounds: tuple = dataclasses.field(default_factory=lambda: _default_box(2))
    initial_gains: tuple = dataclasses.field(default_factory=_default_gains)
    include_initial_gains: bool = True
    seed: int = 0
    leakage_openings: tuple = FitnessSettings().leakage_openings
    aggregate: str = 'mean'
    variation_weight: float = 0.0
    scenario: str = 'excavator'
    duration: float = 20.0
    control_period: float = 1e-3
    n_substeps: int = DEFAULT_SUBSTEPS
    rule_table: str = 'literal'
    output_limit: float = 10.0
    error_limit: float = episode.DEFAULT_ERROR_LIMIT
    evaluator: str = 'batch'
    output_dir: str = 'out/tuning'
    record_episodes: str = 'initial_and_best'

    def __post_init__(self):
        set_ = functools.partial(object.__setattr__, self)
        # The nested settings validate their own fields with the same names.
        swarm = self.swarm_settings()
        for field in dataclasses.fields(SwarmSettings):
            set_(field.name, getattr(swarm, field.name))
        fitness = self.fitness_settings()
        for name in ('leakage_openings', 'aggregate', 'variation_weight'):
            set_(name, getattr(fitness, name))
        units = ('1/m', 's/m', 'V')
        for name, unit in zip(('error_gain_bounds', 'error_rate_gain_bounds',
                               'output_gain_bounds'), units):
            lower, upper = _check_pair(name, getattr(self, name), unit)
            if self.space == 'log' and lower <= 0.0:
                raise TunerError(f"{name}={[lower, upper]!r} is not allowed with space='log': "
                                 "use 0 < lower < upper (or space='linear')")
            set_(name, (lower, upper))
        gains = self.initial_gains
        if isinstance(gains, (str, bytes)) or not hasattr(gains, '__len__') or len(gains) != 3:
            raise TunerError(f'initial_gains={gains!r} is not allowed: use [KI, KP, KU]')
        gains = tuple(check_real(f'initial_gains[{i}]', g, unit=u)
                      for i, (g, u) in enumerate(zip(gains, units)))
        set_('initial_gains', gains)
        if not isinstance(self.include_initial_gains, bool):
            raise TunerError(f'include_initial_gains={self.include_initial_gains!r} is not '
                             'allowed: use true or false')
        if self.include_initial_gains:
            for i, (gain, (lower, upper)) in enumerate(zip(gains, self.bounds)):
                if not lower <= gain <= upper:
                    raise TunerError(f'initial_gains[{i}]={gain!r} is not allowed: it must lie '
                                     f'in {GAIN_NAMES[i]}_bounds={[lower, upper]!r} (or set '
                                     'include_initial_gains false)')
        set_('seed', check_integer('seed', self.seed, 0))
        if not isinstance(self.scenario, str) or not self.scenario:
            raise TunerError(f'scenario={self.scenario!r} is not allowed: use one of '
                             f'{list(SCENARIO_NAMES)} or the path of a .csv/.yaml scenario file')
        if self.scenario not in SCENARIO_NAMES:
            path = Path(self.scenario)
            if path.suffix.lower() not in FILE_EXTENSIONS or not path.is_file():
                raise TunerError(f'scenario={self.scenario!r} is not allowed: use one of '
                                 f'{list(SCENARIO_NAMES)} or the path of an existing scenario '
                                 f'file ending in {list(FILE_EXTENSIONS)}')
        set_('duration', check_real('duration', self.duration, 0.0, 3600.0,
                                    min_inclusive=False, unit='s'))
        set_('control_period', check_real('control_period', self.control_period, 0.0, 0.1,
                                          min_inclusive=False, unit='s'))
        if round(self.duration / self.control_period) < 1:
            raise TunerError(f'duration={self.duration!r} is not allowed with control_period='
                             f'{self.control_period!r}: the episode needs at least one period')
        set_('n_substeps', check_integer('n_substeps', self.n_substeps, 1, 1000))
        check_choice('rule_table', self.rule_table, tuple(RULE_TABLES))
        set_('output_limit', check_real('output_limit', self.output_limit, 0.0, 1000.0,
                                        min_inclusive=False, unit='V'))
        set_('error_limit', check_real('error_limit', self.error_limit, 0.0,
                                       min_inclusive=False, unit='m'))
        check_choice('evaluator', self.evaluator, EVALUATORS)
        if not isinstance(self.output_dir, str) or not self.output_dir:
            raise TunerError(f'output_dir={self.output_dir!r} is not allowed: use a directory '
                             'path')
        check_choice('record_episodes', self.record_episodes, RECORD_MODES)

    def swarm_settings(self):
        """The optimiser part as :class:`~ehas_pso_tuner.apso.SwarmSettings`."""
        return SwarmSettings(**{field.name: getattr(self, field.name)
                                for field in dataclasses.fields(SwarmSettings)})

    def fitness_settings(self):
        """The fitness part as :class:`~ehas_pso_tuner.fitness.FitnessSettings`."""
        return FitnessSettings(leakage_openings=self.leakage_openings, aggregate=self.aggregate,
                               variation_weight=self.variation_weight)

    @property
    def bounds(self):
        """Search box ``[[KI_lo, KI_hi], [KP_lo, KP_hi], [KU_lo, KU_hi]]``."""
        return [list(self.error_gain_bounds), list(self.error_rate_gain_bounds),
                list(self.output_gain_bounds)]

    def replace(self, **changes):
        """Copy with some settings changed (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self):
        """Settings as plain builtins (tuples as lists), ready for YAML/JSON."""
        return {key: list(value) if isinstance(value, tuple) else value
                for key, value in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, mapping, source='settings'):
        """Build settings from a mapping; unknown keys are refused.

        Parameters
        ----------
        mapping : dict
            Setting name -> value; missing settings keep their defaults. Strings given for
            real-valued settings are read as numbers (YAML 1.1 reads ``1e-3`` as a string).
        source : str
            Where the mapping came from, for messages.

        Returns
        -------
        TuningSettings
        """
        if not isinstance(mapping, dict):
            raise TunerError(f'{source}: {mapping!r} is not allowed: use a mapping of setting '
                             'names to values')
        names = [field.name for field in dataclasses.fields(cls)]
        unknown = sorted(set(mapping) - set(names))
        if unknown:
            raise TunerError(f'{source}: setting {unknown[0]!r} is not allowed: use one of '
                             f'{names}')
        real_fields = {field.name for field in dataclasses.fields(cls)
                       if field.type in (float, 'float')}
        values = {}
        for key, value in mapping.items():
            if key in real_fields and isinstance(value, str):
                try:
                    value = float(value)
                except ValueError:
                    pass
            values[key] = tuple(value) if isinstance(value, list) else value
        return cls(**values)

    @classmethod
    def from_yaml(cls, path):
        """Read settings from a YAML file.

        The file is either a plain mapping of settings or a ROS parameter file
        (``<node>: {ros__parameters: {...}}``, e.g. ``config/tuner_node.yaml``).

        Parameters
        ----------
        path : str or pathlib.Path

        Returns
        -------
        TuningSettings
        """
        try:
            with open(path, encoding='utf-8') as stream:
                data = yaml.safe_load(stream)
        except OSError as error:
            raise TunerError(f'settings file {str(path)!r} cannot be read: '
                             f'{error.strerror}') from None
        except yaml.YAMLError as error:
            raise TunerError(f'settings file {str(path)!r} is not valid YAML: {error}') from None
        if data is None:
            data = {}
        if (isinstance(data, dict) and len(data) == 1
                and isinstance(next(iter(data.values())), dict)
                and 'ros__parameters' in next(iter(data.values()))):
            data = next(iter(data.values()))['ros__parameters']
        return cls.from_dict(data, source=f'settings file {str(path)!r}')

    def to_yaml(self, path):
        """Write the settings as a plain YAML mapping (atomically).

        Parameters
        ----------
        path : str or pathlib.Path
        """
        atomic_write_text(path, yaml.safe_dump(self.to_dict(), sort_keys=False))

    def checkpoint_key(self):
        """The settings a checkpoint must match to be resumed (all but output choices)."""
        return {key: value for key, value in self.to_dict().items()
                if key not in _RESUME_INDEPENDENT}


def make_batch_evaluator(settings, plant_params=None):
    """Build the ROS-free batch evaluator described by ``settings``.

    Parameters
    ----------
    settings : TuningSettings
    plant_params : ehas_plant.parameters.PlantParameters, optional
        Base plant (default ``PlantParameters()``, Table 2); each X0 of
        ``settings.leakage_openings`` replaces its ``leakage_opening``.

    Returns
    -------
    ehas_pso_tuner.fitness.BatchEvaluator
    """
    if plant_params is None:
        plant_params = PlantParameters()
    try:
        scenario = load_scenario(settings.scenario)
        _, reference, load = sample(scenario, settings.control_period, settings.duration)
    except ScenarioError as error:
        raise TunerError(f'scenario={settings.scenario!r} is not allowed: {error}') from None
    try:
        return BatchEvaluator(plant_params, reference, load, settings.fitness_settings(),
                              control_period=settings.control_period,
                              n_substeps=settings.n_substeps,
                              rules=RULE_TABLES[settings.rule_table],
                              output_limit=settings.output_limit,
                              error_limit=settings.error_limit)
    except PlantError as error:
        raise TunerError(f'leakage_openings={list(settings.leakage_openings)!r} is not allowed: '
                         f'{error}') from None


@dataclasses.dataclass(frozen=True)
class ProgressInfo:
    """What a progress callback receives after each iteration.

    Attributes
    ----------
    iteration : int
        Completed iterations (1..total).
    total : int
        Iterations of the run.
    best_fitness : float
        Best fitness so far (m s^2 for ITAE), ``inf`` before any finite one.
    best_gains : tuple of float or None
        ``(KI, KP, KU)`` of the best so far.
    iteration_best_fitness : float
        Best fitness of this iteration's swarm.
    n_infinite : int
        Particles of this iteration with ``+inf`` (aborted episodes).
    elapsed_s : float
        Wall time of the run so far (s), resumed sessions included.
    eta_s : float
        Estimated remaining wall time (s), from this session's mean time per iteration.
    """

    iteration: int
    total: int
    best_fitness: float
    best_gains: tuple
    iteration_best_fitness: float
    n_infinite: int
    elapsed_s: float
    eta_s: float


@dataclasses.dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`run_tuning`.

    Attributes
    ----------
    best_gains : tuple of float or None
        ``(KI, KP, KU)`` with the best fitness; None if every episode failed.
    best_fitness : float
        Its fitness (``inf`` if every episode failed).
    history : list of dict
        One record per iteration (see :attr:`~ehas_pso_tuner.apso.SwarmOptimizer.history`).
    iterations : int
        Completed iterations.
    evaluations : int
        Particles evaluated (``iterations * n_particles``).
    elapsed_s : float
        Wall time (s), resumed sessions included.
    resumed_at : int or None
        Iteration the run was resumed at, None for a fresh run.
    settings : TuningSettings
    """

    best_gains: tuple
    best_fitness: float
    history: list
    iterations: int
    evaluations: int
    elapsed_s: float
    resumed_at: object
    settings: TuningSettings

    @property
    def best_fitness_per_iteration(self):
        """Best fitness so far after each iteration (list of float)."""
        return [record['best_fitness'] for record in self.history]


def run_tuning(settings, evaluator, progress=None, checkpoint_path=None):
    """Run (or resume) a tuning run.

    Parameters
    ----------
    settings : TuningSettings
    evaluator : object
        Has ``evaluate(particles) -> fitness``: ``particles`` (n_particles, 3) columns
        ``[KI, KP, KU]``, ``fitness`` (n_particles,) to minimise, ``+inf`` for a failed episode.
    progress : callable, optional
        Called with a :class:`ProgressInfo` after each iteration (e.g. :class:`ProgressBar`).
    checkpoint_path : str or pathlib.Path, optional
        JSON checkpoint written atomically after every iteration. If the file exists the run
        resumes from it (its settings must equal ``settings`` except ``output_dir`` and
        ``record_episodes``); a finished checkpoint returns its result without evaluating.

    Returns
    -------
    TuningResult

    Notes
    -----
    An exception from the evaluator (also ``KeyboardInterrupt``) propagates; the checkpoint
    then holds the last completed iteration, and the interrupted one is evaluated again, in
    full, after resuming.
    """
    if not isinstance(settings, TuningSettings):
        raise TunerError(f'settings={settings!r} is not allowed: use a TuningSettings')
    if not callable(getattr(evaluator, 'evaluate', None)):
        raise TunerError(f'evaluator={evaluator!r} is not allowed: use an object with '
                         'evaluate(particles) -> fitness')
    elapsed_before = 0.0
    resumed_at = None
    if checkpoint_path is not None and Path(checkpoint_path).exists():
        checkpoint = read_checkpoint(checkpoint_path, settings)
        optimizer = SwarmOptimizer.from_state(checkpoint['optimizer'])
        elapsed_before = float(checkpoint['elapsed_s'])
        resumed_at = optimizer.iteration
    else:
        initial = settings.initial_gains if settings.include_initial_gains else None
        optimizer = make_optimizer(settings.bounds, settings.swarm_settings(), settings.seed,
                                   initial)
    total = settings.n_iterations
    session_start = time.perf_counter()
    session_iterations = 0
    while not optimizer.done:
        optimizer.tell(evaluator.evaluate(optimizer.ask()))
        session_iterations += 1
        session_elapsed = time.perf_counter() - session_start
        elapsed = elapsed_before + session_elapsed
        if checkpoint_path is not None:
            write_checkpoint(checkpoint_path, settings, elapsed, optimizer)
        if progress is not None:
            record = optimizer.history[-1]
            best = optimizer.best_position
            progress(ProgressInfo(
                iteration=optimizer.iteration, total=total,
                best_fitness=optimizer.best_fitness,
                best_gains=None if best is None else tuple(best.tolist()),
                iteration_best_fitness=record['iteration_best_fitness'],
                n_infinite=record['n_infinite'], elapsed_s=elapsed,
                eta_s=session_elapsed / session_iterations * (total - optimizer.iteration)))
    best = optimizer.best_position
    elapsed = elapsed_before + (time.perf_counter() - session_start)
    return TuningResult(
        best_gains=None if best is None else tuple(best.tolist()),
        best_fitness=optimizer.best_fitness, history=optimizer.history,
        iterations=optimizer.iteration, evaluations=optimizer.iteration * settings.n_particles,
        elapsed_s=elapsed, resumed_at=resumed_at, settings=settings)


def software_versions():
    """Versions of Python, numpy, scipy, numba and the four project packages (dict of str)."""
    versions = {'python': platform.python_version()}
    for distribution in ('numpy', 'scipy', 'numba', 'ehas_plant', 'ehas_fuzzy_controller',
                         'ehas_load_profile', 'ehas_pso_tuner'):
        try:
            versions[distribution] = importlib.metadata.version(distribution)
        except importlib.metadata.PackageNotFoundError:
            versions[distribution] = 'not installed'
    return versions


def _gain_mapping(gains):
    return None if gains is None else dict(zip(GAIN_NAMES, (float(g) for g in gains)))


def results_document(result):
    """The results file content of ``result`` as plain builtins.

    Parameters
    ----------
    result : TuningResult

    Returns
    -------
    dict
        ``best_gains`` (KI/KP/KU by controller parameter name), ``best_fitness``,
        ``initial_gains``, ``best_fitness_per_iteration``, ``history``, ``iterations``,
        ``evaluations``, ``elapsed_s``, ``seed``, ``settings``, ``software``, ``written``.
    """
    settings = result.settings
    return {
        'format': RESULTS_FORMAT,
        'best_gains': _gain_mapping(result.best_gains),
        'best_fitness': result.best_fitness,
        'fitness': ('ITAE (m s^2)' if settings.variation_weight == 0.0
                    else 'ITAE + variation_weight * command total variation (m s^2)'),
        'initial_gains': _gain_mapping(settings.initial_gains),
        'iterations': result.iterations,
        'evaluations': result.evaluations,
        'elapsed_s': result.elapsed_s,
        'seed': settings.seed,
        'best_fitness_per_iteration': result.best_fitness_per_iteration,
        'history': result.history,
        'settings': settings.to_dict(),
        'software': software_versions(),
        'written': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
    }


def controller_parameters_document(gains, node_name='fuzzy_controller'):
    """A ROS parameter file mapping that sets the controller's gains.

    Parameters
    ----------
    gains : sequence of float
        ``(KI, KP, KU)``.
    node_name : str
        Node the file addresses (``'/**'`` addresses every node).

    Returns
    -------
    dict
        ``{node_name: {'ros__parameters': {'error_gain': KI, 'error_rate_gain': KP,
        'output_gain': KU}}}``.
    """
    if gains is None:
        raise TunerError('gains=None is not allowed: the run found no finite fitness, so there '
                         'are no gains to write')
    return {node_name: {'ros__parameters': _gain_mapping(gains)}}


def write_outputs(result, output_dir=None):
    """Write ``results.yaml`` and ``best_gains.yaml`` (controller ``--params-file``) atomically.

    Parameters
    ----------
    result : TuningResult
    output_dir : str or pathlib.Path, optional
        Default ``result.settings.output_dir``.

    Returns
    -------
    dict
        ``{'results': Path, 'parameters': Path or None}``; no parameter file when no gain set
        had a finite fitness.
    """
    directory = Path(result.settings.output_dir if output_dir is None else output_dir)
    paths = {'results': directory / 'results.yaml', 'parameters': None}
    atomic_write_text(paths['results'], yaml.safe_dump(results_document(result),
                                                       sort_keys=False))
    if result.best_gains is not None:
        paths['parameters'] = directory / 'best_gains.yaml'
        header = (f'# Fuzzy PI gains found by ehas_pso_tuner ({result.settings.algorithm}, '
                  f'seed {result.settings.seed}), fitness {result.best_fitness!r}.\n'
                  '# Use: controller_node --ros-args --params-file best_gains.yaml\n')
        atomic_write_text(paths['parameters'], header + yaml.safe_dump(
            controller_parameters_document(result.best_gains), sort_keys=False))
    return paths


def _format_duration(seconds):
    if not math.isfinite(seconds):
        return '--:--'
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, seconds = divmod(rest, 60)
    return f'{hours}:{minutes:02d}:{seconds:02d}' if hours else f'{minutes:02d}:{seconds:02d}'


class ProgressBar:
    """Terminal progress callback for :func:`run_tuning` (no third-party dependency).

    On a terminal the bar redraws in place; otherwise (a log file, CI) one line is printed per
    tenth of the run, so a log stays short.

    Parameters
    ----------
    stream : file-like, optional
        Default ``sys.stderr``.
    width : int
        Characters of the bar itself.
    """

    def __init__(self, stream=None, width=30):
        self._stream = sys.stderr if stream is None else stream
        self._width = check_integer('width', width, 1, 200)
        self._interactive = bool(getattr(self._stream, 'isatty', lambda: False)())
        self._last_tenth = -1

    def format(self, info):
        """The progress line for ``info`` (str, without line ending)."""
        filled = int(self._width * info.iteration / info.total)
        bar = '#' * filled + '-' * (self._width - filled)
        gains = ('' if info.best_gains is None else
                 ' KI={:.4g} KP={:.4g} KU={:.4g}'.format(*info.best_gains))
        failed = f' inf={info.n_infinite}' if info.n_infinite else ''
        return (f'[{bar}] {info.iteration}/{info.total} best {info.best_fitness:.6g}{gains}'
                f'{failed} elapsed {_format_duration(info.elapsed_s)} '
                f'ETA {_format_duration(info.eta_s)}')

    def __call__(self, info):
        line = self.format(info)
        last = info.iteration >= info.total
        if self._interactive:
            self._stream.write('\r' + line + ('\n' if last else ''))
        else:
            tenth = (10 * info.iteration) // info.total
            if tenth == self._last_tenth and not last:
                return
            self._last_tenth = tenth
            self._stream.write(line + '\n')
        self._stream.flush()


def main(argv=None):
    """Command line: tune with the batch evaluator, resume from the checkpoint, write outputs."""
    parser = argparse.ArgumentParser(
        prog='python -m ehas_pso_tuner.tuning',
        description='Tune KI, KP, KU of the fuzzy PI controller with ROS-free episodes.')
    parser.add_argument('--config', help='settings YAML (plain or ROS parameter file)')
    parser.add_argument('--output-dir', help='override output_dir')
    parser.add_argument('--restart', action='store_true',
                        help='ignore (and replace) an existing checkpoint')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    checkpoint = None
    try:
        settings = TuningSettings.from_yaml(args.config) if args.config else TuningSettings()
        if args.output_dir:
            settings = settings.replace(output_dir=args.output_dir)
        if settings.evaluator != 'batch':
            raise TunerError(f"evaluator={settings.evaluator!r} is not allowed here: this "
                             "command runs evaluator 'batch'; use the tuner node for 'graph'")
        checkpoint = Path(settings.output_dir) / 'checkpoint.json'
        if args.restart:
            checkpoint.unlink(missing_ok=True)
        evaluator = make_batch_evaluator(settings)
        settings.to_yaml(Path(settings.output_dir) / 'settings.yaml')
        result = run_tuning(settings, evaluator, progress=None if args.quiet else ProgressBar(),
                            checkpoint_path=checkpoint)
    except TunerError as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        where = f' from {checkpoint}' if checkpoint is not None else ''
        print(f'\ninterrupted: run the same command again to resume{where}', file=sys.stderr)
        return 130
    paths = write_outputs(result)
    gains = _gain_mapping(result.best_gains)
    print(f'best fitness {result.best_fitness!r} with {gains}; wrote {paths["results"]}'
          + (f' and {paths["parameters"]}' if paths['parameters'] else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
