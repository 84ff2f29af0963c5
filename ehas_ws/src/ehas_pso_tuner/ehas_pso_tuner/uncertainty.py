"""Uncertainty sets: plant and scenario variants sampled reproducibly, for robust tuning.

A machine in service differs from the nominal plant: the valve wears (leakage opening X0), the
supply pressure sags, the load mass and the digging force change with the job, air and
temperature change the bulk modulus, seals change the friction. An :class:`UncertaintySet`
names such quantities with a range each and samples ``n_variants`` plant variants from a seed
with a space-filling design (Latin hypercube or scrambled Sobol, ``scipy.stats.qmc``), so every
run with the same set sees the same variants. Every particle of the swarm is then evaluated on
every variant and the robust aggregate of :mod:`ehas_pso_tuner.fitness` (worst case, mean or
CVaR) turns the per-variant costs into its fitness.

Each quantity is written as one line ``"<name> <distribution> <lower> <upper>"``, e.g.::

    uncertainty:
      - leakage_opening uniform 8e-5 235e-5   # m, valve wear
      - supply_pressure uniform 6.3e6 7.7e6   # Pa, +-10 %
      - mass uniform 18 180                   # kg, empty to full bucket
      - bulk_modulus loguniform 5e8 1.4e9     # Pa, air in the oil
      - friction_scale uniform 0.7 1.5        # 1, all friction forces scaled together
      - peak_load uniform 250 2000            # N, digging force (scenario)
      - peak_load_time uniform 6 10           # s, when the digging force peaks (scenario)

``<name>`` is a numeric field of :class:`~ehas_plant.parameters.PlantParameters`, the factor
``friction_scale`` (multiplies ``static_friction``, ``coulomb_friction`` and
``viscous_friction``), or a numeric field of
:class:`~ehas_load_profile.scenario.ExcavatorScenario` (a scenario variant: its own reference and
load samples). ``<distribution>`` is ``uniform`` or ``loguniform`` (uniform in the logarithm,
for quantities known within a factor). A text field of the plant takes ``choice`` and its
values instead of a range, ``"valve_dynamics choice static second_order"``: the design's strata
of that dimension are dealt out to the values in turn, so a Latin hypercube of ``n_variants``
gives each value ``n_variants / len(values)`` variants (rounded); a valve field such as
``valve_natural_frequency`` then acts on the variants whose valve model has it.
"""
import dataclasses
import hashlib
import math

import numpy as np
from scipy.stats import qmc

from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.scenario import ExcavatorScenario, sample
from ehas_plant.errors import PlantError
from ehas_plant.parameters import FRICTION_FIELDS, FRICTION_SCALE, PlantParameters
from ehas_pso_tuner.errors import TunerError, check_choice, check_integer

DISTRIBUTIONS = ('uniform', 'loguniform', 'choice')
SAMPLERS = ('lhs', 'sobol')
_PLANT_FIELDS = tuple(name for name, spec in PlantParameters.specs().items() if not spec.choices)
#: Text fields of the plant and their allowed values (``choice`` entries).
_PLANT_CHOICES = {name: spec.choices for name, spec in PlantParameters.specs().items()
                  if spec.choices}
_SCENARIO_FIELDS = tuple(f.name for f in dataclasses.fields(ExcavatorScenario))
UNCERTAIN_NAMES = _PLANT_FIELDS + tuple(_PLANT_CHOICES) + (FRICTION_SCALE,) + _SCENARIO_FIELDS


@dataclasses.dataclass(frozen=True)
class UncertainParameter:
    """One uncertain quantity and its range (validated on construction).

    Attributes
    ----------
    name : str
        A numeric ``PlantParameters`` field, ``'friction_scale'`` or a numeric
        ``ExcavatorScenario`` field (see :data:`UNCERTAIN_NAMES`).
    distribution : str
        ``'uniform'``, ``'loguniform'`` or ``'choice'`` (a text field of the plant).
    lower, upper : float
        Range in the quantity's SI unit, ``lower < upper`` (``0 < lower`` for loguniform);
        for ``choice`` the first and last value index (set from ``choices``).
    choices : tuple of str
        ``choice`` only: two or more distinct allowed values of the field.
    """

    name: str
    distribution: str
    lower: float = None
    upper: float = None
    choices: tuple = ()

    def __post_init__(self):
        if self.name not in UNCERTAIN_NAMES:
            raise TunerError(f'uncertainty name {self.name!r} is not allowed: use a numeric '
                             f'PlantParameters field, {FRICTION_SCALE!r}, a text '
                             f'PlantParameters field with choice, or an ExcavatorScenario '
                             f'field, one of {list(UNCERTAIN_NAMES)}')
        check_choice(f'{self.name} distribution', self.distribution, DISTRIBUTIONS)
        if (self.distribution == 'choice') != (self.name in _PLANT_CHOICES):
            raise TunerError(f'{self.name} {self.distribution} is not allowed: text fields '
                             f'({list(_PLANT_CHOICES)}) take "choice <value> <value> ...", '
                             'numeric ones uniform or loguniform')
        if self.distribution == 'choice':
            choices = tuple(self.choices)
            allowed = _PLANT_CHOICES[self.name]
            if len(choices) < 2 or len(set(choices)) != len(choices) or not set(
                    choices) <= set(allowed):
                raise TunerError(f'{self.name} choice {list(choices)} is not allowed: name two '
                                 f'or more distinct values of {list(allowed)}')
            object.__setattr__(self, 'choices', choices)
            object.__setattr__(self, 'lower', 0.0)
            object.__setattr__(self, 'upper', float(len(choices) - 1))
            return
        for attribute in ('lower', 'upper'):
            value = getattr(self, attribute)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise TunerError(f'{self.name} {attribute}={value!r} is not allowed: use a '
                                 'finite number')
            object.__setattr__(self, attribute, float(value))
        if not self.lower < self.upper:
            raise TunerError(f'{self.name} range [{self.lower!r}, {self.upper!r}] is not '
                             'allowed: use lower < upper')
        if self.distribution == 'loguniform' and self.lower <= 0.0:
            raise TunerError(f'{self.name} loguniform range [{self.lower!r}, {self.upper!r}] '
                             'is not allowed: use 0 < lower < upper')

    @classmethod
    def parse(cls, text):
        """Read ``"<name> <distribution> <lower> <upper>"`` (raises :class:`TunerError`)."""
        words = text.split() if isinstance(text, str) else None
        if words is not None and len(words) >= 2 and words[1] == 'choice':
            return cls(words[0], 'choice', choices=tuple(words[2:]))
        if words is None or len(words) != 4:
            raise TunerError(f'uncertainty entry {text!r} is not allowed: use "<name> '
                             f'<distribution> <lower> <upper>", e.g. "mass uniform 18 180"')
        try:
            lower, upper = float(words[2]), float(words[3])
        except ValueError:
            raise TunerError(f'uncertainty entry {text!r} is not allowed: lower and upper must '
                             'be numbers') from None
        return cls(words[0], words[1], lower, upper)

    def to_text(self):
        """The one-line form read by :meth:`parse`."""
        if self.distribution == 'choice':
            return f'{self.name} choice {" ".join(self.choices)}'
        return f'{self.name} {self.distribution} {self.lower!r} {self.upper!r}'

    @property
    def is_scenario(self):
        """True for a scenario quantity (the variant gets its own reference and load)."""
        return self.name in _SCENARIO_FIELDS

    def from_unit(self, unit):
        """Map samples of the unit interval to the range (numpy array in, array out)."""
        unit = np.asarray(unit, dtype=np.float64)
        if self.distribution == 'choice':
            # The index of the value (a float, like every other column of the design).
            count = len(self.choices)
            return np.minimum(np.floor(unit * count), count - 1)
        if self.distribution == 'loguniform':
            low, high = math.log(self.lower), math.log(self.upper)
            return np.exp(low + unit * (high - low))
        return self.lower + unit * (self.upper - self.lower)


@dataclasses.dataclass(frozen=True)
class UncertaintySet:
    """Quantities with ranges and how many variants to sample from them, with which design.

    Attributes
    ----------
    parameters : tuple of UncertainParameter
        At least one; each name at most once.
    n_variants : int
        Variants sampled (>= 1; a power of 2 for ``sobol``).
    sampler : str
        ``'lhs'`` (Latin hypercube: every quantity's range cut into ``n_variants`` equal strata,
        one sample in each) or ``'sobol'`` (scrambled Sobol sequence).
    seed : int
        Seed of the design (>= 0): same seed, same variants.
    """

    parameters: tuple
    n_variants: int = 16
    sampler: str = 'lhs'
    seed: int = 0

    def __post_init__(self):
        parameters = tuple(p if isinstance(p, UncertainParameter) else UncertainParameter.parse(p)
                           for p in self.parameters)
        if not parameters:
            raise TunerError('uncertainty=[] is not allowed here: name at least one quantity')
        names = [p.name for p in parameters]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise TunerError(f'uncertainty names {repeated} are not allowed more than once: '
                             'give each quantity one range')
        object.__setattr__(self, 'parameters', parameters)
        object.__setattr__(self, 'n_variants', check_integer('n_variants', self.n_variants, 1,
                                                             10**6))
        check_choice('variant_sampler', self.sampler, SAMPLERS)
        if self.sampler == 'sobol' and self.n_variants & (self.n_variants - 1):
            raise TunerError(f'n_variants={self.n_variants} is not allowed with '
                             "variant_sampler='sobol': use a power of 2 (Sobol points are "
                             "balanced only in blocks of 2^m) or variant_sampler='lhs'")
        object.__setattr__(self, 'seed', check_integer('variant_seed', self.seed, 0))

    @property
    def names(self):
        """Names of the quantities, in order (tuple of str)."""
        return tuple(p.name for p in self.parameters)

    def sample(self):
        """The variants' values, reproducible from ``seed``.

        Returns
        -------
        numpy.ndarray, shape (n_variants, len(parameters))
            Column ``c`` holds the values of ``parameters[c]`` in its SI unit.
        """
        dimension = len(self.parameters)
        if self.sampler == 'lhs':
            unit = qmc.LatinHypercube(d=dimension, seed=self.seed).random(self.n_variants)
        else:
            unit = qmc.Sobol(d=dimension, scramble=True, seed=self.seed).random_base2(
                int(round(math.log2(self.n_variants))))
        return np.column_stack([p.from_unit(unit[:, c]) for c, p in enumerate(self.parameters)])


@dataclasses.dataclass(frozen=True, eq=False)
class VariantTable:
    """The rows a particle is evaluated on: one plant vector and one profile per variant.

    Attributes
    ----------
    plant_vectors : numpy.ndarray, shape (n_variants, N_PARAMS)
        ``PlantParameters.to_vector()`` of each variant.
    references, loads : numpy.ndarray, shape (n_profiles, N)
        Reference (m) and load (N) samples on the control grid of each distinct scenario.
    profile_index : numpy.ndarray of int64, shape (n_variants,)
        Row of ``references``/``loads`` that each variant runs.
    names : tuple of str
        Quantities that vary (``'leakage_opening'`` for a plain X0 list).
    values : numpy.ndarray, shape (n_variants, len(names))
        Their values per variant (SI; the index into ``labels[name]`` for a text field).
    labels : dict of str to tuple
        The values of each text field by index (``choice`` entries); empty without any.
    """

    plant_vectors: np.ndarray
    references: np.ndarray
    loads: np.ndarray
    profile_index: np.ndarray
    names: tuple
    values: np.ndarray
    labels: dict = dataclasses.field(default_factory=dict)

    @property
    def n_variants(self):
        """Number of variants (int)."""
        return self.plant_vectors.shape[0]

    def digest(self):
        """SHA-256 of the arrays (hex str): equal tables on two machines have equal digests."""
        hasher = hashlib.sha256()
        for array in (self.plant_vectors, self.references, self.loads, self.profile_index):
            hasher.update(np.ascontiguousarray(array).tobytes())
        return hasher.hexdigest()

    def records(self):
        """One ``{name: value}`` dict per variant (plain floats; text fields by value), for
        results files."""
        return [{name: self.labels[name][int(v)] if name in self.labels else float(v)
                 for name, v in zip(self.names, row)} for row in self.values]


def _scenario_variant(scenario, changes):
    if not changes:
        return scenario
    if not isinstance(scenario, ExcavatorScenario):
        raise TunerError(f'uncertainty names {sorted(changes)} are not allowed with a file '
                         "scenario: scenario quantities need scenario: 'excavator'")
    try:
        return dataclasses.replace(scenario, **changes)
    except ScenarioError as error:
        raise TunerError(f'the scenario variant {changes} is not allowed: {error}; narrow the '
                         'scenario ranges') from None


def _plant_variant(plant_params, changes):
    if FRICTION_SCALE in changes:
        scale = changes.pop(FRICTION_SCALE)
        for name in FRICTION_FIELDS:
            changes.setdefault(name, getattr(plant_params, name) * scale)
    try:
        return plant_params.replace(**changes)
    except PlantError as error:
        raise TunerError(f'the plant variant {changes} is not allowed: {error}; narrow the '
                         'plant ranges') from None


#: Valve fields that only a valve model with dynamics uses: varying them on another model
#: would vary nothing, silently.
_VALVE_FIELDS = {'valve_time_constant': ('first_order',),
                 'valve_natural_frequency': ('second_order',),
                 'valve_damping_ratio': ('second_order',)}


def _check_valve_fields(plant_params, uncertainty):
    valves = {plant_params.valve_dynamics}
    for parameter in uncertainty.parameters:
        if parameter.name == 'valve_dynamics':
            valves = set(parameter.choices)
    for name in uncertainty.names:
        models = _VALVE_FIELDS.get(name)
        if models and not valves & set(models):
            raise TunerError(f'uncertainty name {name!r} is not allowed with valve_dynamics '
                             f'{" or ".join(sorted(valves))}: it only acts with '
                             f'valve_dynamics {models[0]!r}; set that in the nominal plant '
                             '(tuning setting plant) or drop the entry')


def _nominal_value(name, plant_params, scenario, labels):
    if name == FRICTION_SCALE:
        return 1.0
    value = getattr(scenario if name in _SCENARIO_FIELDS else plant_params, name)
    if name in labels:
        if value not in labels[name]:
            raise TunerError(f'include_nominal_plant is not allowed here: the nominal {name} '
                             f'{value!r} is not one of the choice {list(labels[name])}')
        return float(labels[name].index(value))
    return float(value)


def check_something_moves(variants, scenario, control_period, duration):
    """Refuse a tuning run in which no variant's reference or load ever changes.

    A plant that starts at rest at r_0 stays there while the reference holds and no load acts:
    every gain would score ITAE 0, and the "best" gains would be the first ones evaluated.

    Parameters
    ----------
    variants : VariantTable
        The run's variants (:func:`variant_table`).
    scenario : ExcavatorScenario or FileScenario
        Nominal scenario, for the time at which it first moves (the message).
    control_period, duration : float
        The run's control grid (s).

    Raises
    ------
    TunerError
        Naming the duration and the time at which the scenario first moves.
    """
    for reference, load in zip(variants.references, variants.loads):
        if np.ptp(reference) > 0.0 or np.any(load != 0.0):
            return
    _, reference, load = sample(scenario, control_period)
    moving = np.flatnonzero((reference != reference[0]) | (load != 0.0))
    where = (f'use a duration over {moving[0] * control_period:g} s, where the scenario first '
             f'moves' if moving.size else 'use a scenario whose reference or load changes')
    raise TunerError(f'duration={duration!r} s is not allowed with this scenario: its reference '
                     f'holds {float(reference[0])!r} m and no load acts for the whole episode, '
                     f'so every gain would score ITAE 0 and nothing would be tuned; {where}')


def variant_table(plant_params, scenario, control_period, duration, leakage_openings,
                  uncertainty=None, include_nominal=False):
    """Build the variants of a tuning run.

    Parameters
    ----------
    plant_params : ehas_plant.parameters.PlantParameters
        Nominal plant.
    scenario : ExcavatorScenario or FileScenario
        Nominal scenario.
    control_period, duration : float
        Control grid (s) the profiles are sampled on (``scenario.sample``).
    leakage_openings : sequence of float
        X0 values (m). Without ``uncertainty`` they are the variants (the plain robust fitness
        over X0); with it, each sampled variant runs at each X0 (``len(leakage_openings) *
        n_variants`` variants, X0 outermost), unless the set samples ``leakage_opening``
        itself, which then needs exactly one entry here (or any number with
        ``include_nominal``).
    uncertainty : UncertaintySet, optional
    include_nominal : bool
        With ``uncertainty``: also the nominal plant and scenario themselves at each of
        ``leakage_openings``, as the first variants. A space-filling design of a few variants
        rarely lands in a corner of the set, and the nominal plant (the ideal loop of the
        paper: no delay, static valve) is the corner where the stiffest gains chatter first.

    Returns
    -------
    VariantTable

    Raises
    ------
    TunerError
        For a variant that is not a valid plant or scenario (the message names it).
    """
    openings = tuple(float(x) for x in leakage_openings)
    names, values = ('leakage_opening',), np.array(openings)[:, None]
    labels = {}
    if uncertainty is not None:
        _check_valve_fields(plant_params, uncertainty)
        labels = {p.name: p.choices for p in uncertainty.parameters
                  if p.distribution == 'choice'}
        sampled = uncertainty.sample()
        if 'leakage_opening' in uncertainty.names:
            if len(openings) != 1 and not include_nominal:
                raise TunerError(f'leakage_openings={list(openings)!r} is not allowed with '
                                 'leakage_opening in the uncertainty set: use one entry (the '
                                 'set samples X0), or include_nominal_plant')
            names, values = uncertainty.names, sampled
        else:
            names = ('leakage_opening',) + uncertainty.names
            values = np.array([[x0, *row] for x0 in openings for row in sampled])
        if include_nominal:
            nominal = [[x0 if name == 'leakage_opening' else
                        _nominal_value(name, plant_params, scenario, labels) for name in names]
                       for x0 in openings]
            values = np.concatenate([np.array(nominal, dtype=np.float64), values])
    scenario_names = set(_SCENARIO_FIELDS)
    plants, profiles, profile_index, profile_of = [], [], [], {}
    for row in values:
        changes = {name: labels[name][int(v)] if name in labels else float(v)
                   for name, v in zip(names, row)}
        scenario_changes = {k: v for k, v in changes.items() if k in scenario_names}
        plant_changes = {k: v for k, v in changes.items() if k not in scenario_names}
        plants.append(_plant_variant(plant_params, plant_changes).to_vector())
        key = tuple(sorted(scenario_changes.items()))
        if key not in profile_of:
            profile_of[key] = len(profiles)
            _, reference, load = sample(_scenario_variant(scenario, scenario_changes),
                                        control_period, duration)
            profiles.append((reference, load))
        profile_index.append(profile_of[key])
    return VariantTable(plant_vectors=np.array(plants),
                        references=np.array([p[0] for p in profiles]),
                        loads=np.array([p[1] for p in profiles]),
                        profile_index=np.array(profile_index, dtype=np.int64),
                        names=tuple(names), values=np.asarray(values, dtype=np.float64),
                        labels=labels)
