"""Settings of a tuning run: what is tuned, against which episodes, with which evaluator.

:class:`TuningSettings` is frozen and validated on construction; it reads and writes the YAML
files of the tuner (plain or ROS parameter files) and names the settings a checkpoint depends on.
"""
import dataclasses
import functools
from pathlib import Path

import yaml

from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_fuzzy_controller.fis import RULE_TABLES
from ehas_fuzzy_controller.safety import ControllerSettings
from ehas_graph import parameter_files
from ehas_load_profile.scenario import FILE_EXTENSIONS, SCENARIO_NAMES
from ehas_plant.errors import PlantError
from ehas_plant.model import DEFAULT_SUBSTEPS
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import episode
from ehas_pso_tuner.apso import SwarmSettings
from ehas_pso_tuner.checkpoint import atomic_write_text, read_yaml
from ehas_pso_tuner.errors import TunerError, check_choice, check_integer, check_real
from ehas_pso_tuner.fitness import FitnessSettings
from ehas_pso_tuner.outputs import GAIN_NAMES
from ehas_pso_tuner.uncertainty import UncertainParameter, UncertaintySet

EVALUATORS = ('batch', 'dask', 'graph')
RECORD_MODES = ('initial_and_best', 'all')

#: Half-width of the default search box around the default gains, in decades: the box spans
#: ``[g / 10, g * 10]`` for each gain. ITAE alone keeps improving towards ever stiffer gains
#: until the loop chatters or the valve saturates, so the box, not the optimiser, bounds the
#: answer: one decade either way covers every gain set that is still a sensible retune of the
#: hand-tuned controller while keeping the search away from gains that only a simulation with
#: an ideal sensor would tolerate.
DEFAULT_BOX_DECADES = 1.0

#: Settings that do not change what a run computes, so a checkpoint stays valid when they change
#: (the Dask evaluator's results equal the batch evaluator's bit for bit; pruning leaves the
#: swarms and the best found unchanged).
_RESUME_INDEPENDENT = ('output_dir', 'record_episodes', 'scheduler_address', 'scheduler_timeout',
                       'chunk_rows', 'pruning')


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
    leakage_openings, aggregate, variation_weight, cvar_level, cost, chattering_limit
        Fitness (see :class:`~ehas_pso_tuner.fitness.FitnessSettings`); the reference gains of
        ``cost: relative_itae`` and of the chattering limit are ``initial_gains``.
    plant : str
        The nominal plant as changes to Table 2 (``PlantParameters``), ``""`` for none:
        entries ``"<field> <value>"`` separated by ``;`` or new lines, e.g.
        ``"valve_dynamics second_order; loop_delay 1e-3"``; the uncertainty set varies this
        plant. Stored in a canonical form.
    uncertainty : str
        Uncertainty set, ``""`` for none: entries ``"<name> <distribution> <lower> <upper>"``
        separated by ``;`` or new lines (see :mod:`ehas_pso_tuner.uncertainty`); stored in a
        canonical form.
    include_nominal_plant : bool
        With ``uncertainty``: also evaluate the nominal plant itself (``plant``, the
        nominal scenario) at each of ``leakage_openings``, the corners a small design misses
        (see :func:`~ehas_pso_tuner.uncertainty.variant_table`); default False.
    n_variants, variant_sampler, variant_seed
        Variants sampled from ``uncertainty``, with ``'lhs'`` or ``'sobol'``, from this seed
        (see :class:`~ehas_pso_tuner.uncertainty.UncertaintySet`).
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
    rules_file : str
        Path of a .fis file whose rule table the episodes run instead (``''``: the
        ``rule_table``); read on construction by the controller's own
        ``ControllerSettings``, so the batch runs exactly the table a controller node started
        with the same file runs (:attr:`rules`, :attr:`rule_base`).
    output_limit : float
        Controller command saturation (V).
    error_limit : float
        Episode abort threshold on the tracking error (m).
    evaluator : str
        ``'batch'`` (ROS-free episodes in this process), ``'dask'`` (the same episodes on a
        Dask cluster) or ``'graph'`` (live nodes; built by the tuner node).
    scheduler_address : str
        ``evaluator: dask``: address of a running scheduler (``tcp://host:8786``); ``""``
        starts a LocalCluster with one single-threaded worker per core of this machine.
    scheduler_timeout : float
        Seconds to wait for the scheduler before giving up (s).
    chunk_rows : int
        Episodes (rows) per Dask task; 0 chooses about four tasks per worker thread.
    pruning : bool
        Stop episodes early once their particle cannot change the optimiser's state (default
        True; batch and dask evaluators): the same swarms and best, fewer control periods
        (docs/tuner.md, "Exact pruning").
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
    cvar_level: float = 0.9
    cost: str = 'itae'
    chattering_limit: float = 0.0
    plant: str = ''
    uncertainty: str = ''
    include_nominal_plant: bool = False
    n_variants: int = 16
    variant_sampler: str = 'lhs'
    variant_seed: int = 0
    scenario: str = 'excavator'
    duration: float = 20.0
    control_period: float = 1e-3
    n_substeps: int = DEFAULT_SUBSTEPS
    rule_table: str = 'literal'
    rules_file: str = ''
    output_limit: float = 10.0
    error_limit: float = episode.DEFAULT_ERROR_LIMIT
    evaluator: str = 'batch'
    scheduler_address: str = ''
    scheduler_timeout: float = 10.0
    chunk_rows: int = 0
    pruning: bool = True
    output_dir: str = 'out/tuning'
    record_episodes: str = 'initial_and_best'

    def __post_init__(self):
        set_ = functools.partial(object.__setattr__, self)
        # The nested settings validate their own fields with the same names.
        swarm = self.swarm_settings()
        for field in dataclasses.fields(SwarmSettings):
            set_(field.name, getattr(swarm, field.name))
        fitness = self.fitness_settings()
        for name in ('leakage_openings', 'aggregate', 'variation_weight', 'cvar_level', 'cost',
                     'chattering_limit'):
            set_(name, getattr(fitness, name))
        set_('plant', '; '.join(f'{name} {value!r}' if not isinstance(value, str)
                                else f'{name} {value}'
                                for name, value in self._plant_changes().items()))
        # Also without an uncertainty set: a count that would sample nothing is never ignored.
        set_('n_variants', check_integer('n_variants', self.n_variants, 1, 10**6))
        uncertainty = self.uncertainty_set()
        if uncertainty is not None:
            set_('uncertainty', '; '.join(p.to_text() for p in uncertainty.parameters))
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
        if not isinstance(self.include_nominal_plant, bool):
            raise TunerError(f'include_nominal_plant={self.include_nominal_plant!r} is not '
                             'allowed: use true or false')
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
        try:
            # The table travels with the settings (also pickled to Dask workers, which may not
            # have the file).
            set_('_rule_settings', ControllerSettings(rule_table=self.rule_table,
                                                      rules_file=self.rules_file))
        except FuzzyControllerError as error:
            raise TunerError(str(error)) from None
        set_('output_limit', check_real('output_limit', self.output_limit, 0.0, 1000.0,
                                        min_inclusive=False, unit='V'))
        set_('error_limit', check_real('error_limit', self.error_limit, 0.0,
                                       min_inclusive=False, unit='m'))
        check_choice('evaluator', self.evaluator, EVALUATORS)
        if self.evaluator == 'graph' and self.uncertainty:
            raise TunerError(f'uncertainty={self.uncertainty!r} is not allowed with '
                             "evaluator='graph' (the graph runs the nominal plant): use "
                             "evaluator 'batch' or 'dask'")
        if self.evaluator == 'graph' and self.plant:
            raise TunerError(f'plant={self.plant!r} is not allowed with evaluator=\'graph\' '
                             '(the graph runs its own plant node: set its parameters there); '
                             "use evaluator 'batch' or 'dask'")
        if self.evaluator == 'graph' and fitness.needs_reference:
            raise TunerError(f'cost={self.cost!r} with chattering_limit={self.chattering_limit!r}'
                             " is not allowed with evaluator='graph' (it compares every "
                             "episode with the reference gains' batch episode): use cost "
                             "'itae' and chattering_limit 0, or evaluator 'batch' or 'dask'")
        if not isinstance(self.scheduler_address, str):
            raise TunerError(f'scheduler_address={self.scheduler_address!r} is not allowed: use '
                             'a string such as "tcp://host:8786" ("" for a local cluster)')
        set_('scheduler_timeout', check_real('scheduler_timeout', self.scheduler_timeout, 0.0,
                                             3600.0, min_inclusive=False, unit='s'))
        set_('chunk_rows', check_integer('chunk_rows', self.chunk_rows, 0, 10**6))
        if not isinstance(self.pruning, bool):
            raise TunerError(f'pruning={self.pruning!r} is not allowed: use true or false')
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
                               variation_weight=self.variation_weight,
                               cvar_level=self.cvar_level, cost=self.cost,
                               chattering_limit=self.chattering_limit)

    def _plant_changes(self):
        if not isinstance(self.plant, str):
            raise TunerError(f'plant={self.plant!r} is not allowed: use a string of entries '
                             '"<field> <value>" separated by ";"')
        changes = {}
        for entry in (e.strip() for e in self.plant.replace('\n', ';').split(';')):
            if not entry:
                continue
            words = entry.split()
            if len(words) != 2:
                raise TunerError(f'plant entry {entry!r} is not allowed: use "<field> <value>", '
                                 'e.g. "loop_delay 1e-3"')
            name, text = words
            try:
                value = float(text)
            except ValueError:
                value = text
            if name in changes:
                raise TunerError(f'plant entry {entry!r} is not allowed: {name} is set twice')
            changes[name] = value
        try:
            PlantParameters().replace(**changes)
        except PlantError as error:
            raise TunerError(f'plant={self.plant!r} is not allowed: {error}') from None
        return changes

    def plant_parameters(self):
        """The nominal plant: Table 2 with the changes of ``plant`` (PlantParameters)."""
        return PlantParameters().replace(**self._plant_changes())

    def uncertainty_set(self):
        """The uncertainty part as :class:`~ehas_pso_tuner.uncertainty.UncertaintySet`.

        Returns
        -------
        UncertaintySet or None
            None when ``uncertainty`` is empty (the variants are the leakage openings).
        """
        if not isinstance(self.uncertainty, str):
            raise TunerError(f'uncertainty={self.uncertainty!r} is not allowed: use a string of '
                             'entries "<name> <distribution> <lower> <upper>" separated by ";"')
        entries = [e.strip() for e in self.uncertainty.replace('\n', ';').split(';')]
        entries = [e for e in entries if e]
        if not entries:
            return None
        return UncertaintySet(tuple(UncertainParameter.parse(e) for e in entries),
                              n_variants=self.n_variants, sampler=self.variant_sampler,
                              seed=self.variant_seed)

    @property
    def rules(self):
        """The (7, 7) rule table the episodes run (int64, read-only)."""
        return self._rule_settings.rules

    @property
    def rule_base(self):
        """Which rule table the episodes run, as the controller node names it."""
        return self._rule_settings.rule_base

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
            if key == 'uncertainty' and isinstance(value, list):
                # A YAML list of entries reads as well as the one-string form.
                value = '; '.join(str(entry) for entry in value)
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
        data = read_yaml(path)
        data = {} if data is None else data
        if isinstance(data, dict):
            # A parameter file's sections, in file order, as the tuner node would take them.
            ros_sections = list(parameter_files.sections(data))
            if ros_sections:
                data = {}
                for _, parameters in ros_sections:
                    data.update(parameter_files.flatten(parameters))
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
