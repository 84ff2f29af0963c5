"""Fitness of a gain set from closed-loop episodes, and the batch evaluator of the tuner.

The paper's fitness is the ITAE of one episode (eq 37) at one leakage opening X0. Options, off
by default, make it hold on a real machine (the main job turns them on, docs/rig-tuning.md):

* robust fitness over several X0 values (the leakage grows as the valve wears) or over a sampled
  uncertainty set of plant and scenario variants, loop delay and valve dynamics among them
  (:mod:`ehas_pso_tuner.uncertainty`): the mean, the worst case or the CVaR (mean of the worst
  tail) of the per-variant costs;
* ``cost: relative_itae``: each variant's ITAE divided by the reference gains' ITAE on that
  variant, so that variants of very different difficulty (X0 = 8e-5 m against 300e-5 m) weigh
  alike in the worst case;
* ``chattering_limit``: a chattering constraint. An episode whose command total variation
  ``TV_j = sum_k |u_k - u_{k-1}|`` (V) exceeds ``chattering_limit`` times the reference gains'
  on the same variant is infeasible (cost ``+inf``, as an aborted episode). ITAE alone rewards
  gains at the edge of a limit cycle: they track best in the ideal loop and chatter on a loop
  with delay or valve lag, the paper's very symptom;
* a penalty on the total variation, ``variation_weight * TV_j``.

Per episode ``j`` (one variant) the cost is ``J_j = c_j + variation_weight * TV_j`` with
``c_j = ITAE_j`` or ``ITAE_j / ITAE_ref_j``; the fitness of a particle aggregates ``J_j`` over
the variants. An aborted, diverged or chattering episode has ``J_j = +inf``, so its particle's
fitness is ``+inf`` under every aggregate and the run goes on; the reference gains themselves
are always feasible, so a swarm that contains them always has a finite best.

Exact pruning (:meth:`BatchEvaluator.evaluate` with ``bounds``): ``c_j`` and ``TV_j`` only
grow during an episode, so once one episode's running cost exceeds what the aggregate allows
(:meth:`FitnessSettings.pruning_factor` times the particle's bound) its particle's fitness
exceeds the bound whatever the rest of the episode does, and the episode stops there; an episode
past the chattering limit stops as soon as it gets there. docs/tuner.md, "Exact pruning".
"""
import dataclasses
import math

import numpy as np

from ehas_fuzzy_controller.fis import LITERAL_RULES
from ehas_plant.model import DEFAULT_SUBSTEPS
from ehas_pso_tuner import episode
from ehas_pso_tuner.errors import TunerError, check_choice, check_integer, check_real
from ehas_pso_tuner.uncertainty import VariantTable

AGGREGATES = ('mean', 'worst', 'cvar')
COSTS = ('itae', 'relative_itae')

#: The paper's leakage opening of the tuning run (Fig. 17), m.
PAPER_TUNING_LEAKAGE_OPENING = 235e-5

#: Relative margin of the pruning bounds: an episode stops only once its running cost exceeds
#: its bound by this much, far more than the few roundings by which the kernel's running cost
#: (``ITAE * (1 / ITAE_ref)``) may differ from :func:`combine_fitness`'s (``ITAE / ITAE_ref``),
#: so a pruned particle's reported fitness always stays above its bound.
PRUNING_MARGIN = 1e-9


def cvar_tail_size(cvar_level, n_variants):
    """Costs the CVaR averages: ``ceil((1 - cvar_level) n)`` of ``n`` (int, >= 1)."""
    # Rounded first so that e.g. (1 - 0.9) * 10 = 1.0000000000000002 counts as 1.
    return math.ceil(round((1.0 - cvar_level) * n_variants, 9))


def _check_leakage_openings(values):
    if isinstance(values, (str, bytes)) or not hasattr(values, '__iter__'):
        raise TunerError(f'leakage_openings={values!r} is not allowed: use a non-empty list of '
                         'X0 values in m')
    values = tuple(values)
    if not values:
        raise TunerError('leakage_openings=[] is not allowed: use a non-empty list of X0 values '
                         'in m')
    return tuple(check_real(f'leakage_openings[{i}]', value, 0.0, min_inclusive=False, unit='m')
                 for i, value in enumerate(values))


@dataclasses.dataclass(frozen=True)
class FitnessSettings:
    """How episode results become one fitness value per particle (validated on construction).

    Attributes
    ----------
    leakage_openings : tuple of float
        Leakage openings X0 (m) each particle is evaluated at; default the paper's 235e-5 m.
    aggregate : str
        ``'mean'``, ``'worst'`` (maximum) or ``'cvar'`` of the per-variant costs; irrelevant
        for one variant.
    variation_weight : float
        Weight of the command total variation in the cost (m s^2 / V, ITAE per volt), >= 0;
        0 (default) gives the paper's plain ITAE.
    cvar_level : float
        Level alpha of ``aggregate: cvar``, in [0, 1): the fitness is the mean of the
        ``ceil((1 - alpha) n)`` largest of the ``n`` per-variant costs (0.9: the worst tenth).
    cost : str
        ``'itae'`` (the paper's, m s^2) or ``'relative_itae'`` (ITAE over the reference gains'
        ITAE on the same variant, 1).
    chattering_limit : float
        0 (off, default) or >= 1: an episode whose command total variation exceeds this many
        times the reference gains' on the same variant is infeasible (+inf).
    """

    leakage_openings: tuple = (PAPER_TUNING_LEAKAGE_OPENING,)
    aggregate: str = 'mean'
    variation_weight: float = 0.0
    cvar_level: float = 0.9
    cost: str = 'itae'
    chattering_limit: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, 'leakage_openings', _check_leakage_openings(self.leakage_openings))
        check_choice('aggregate', self.aggregate, AGGREGATES)
        object.__setattr__(self, 'variation_weight', check_real(
            'variation_weight', self.variation_weight, 0.0, unit='m s^2/V'))
        object.__setattr__(self, 'cvar_level', check_real('cvar_level', self.cvar_level, 0.0,
                                                          1.0, max_inclusive=False))
        check_choice('cost', self.cost, COSTS)
        limit = check_real('chattering_limit', self.chattering_limit, 0.0, unit='1')
        if 0.0 < limit < 1.0:
            raise TunerError(f'chattering_limit={limit!r} is not allowed: use 0 (off) or >= 1 '
                             '(a limit below 1 would make the reference gains themselves '
                             'infeasible)')
        object.__setattr__(self, 'chattering_limit', limit)

    def pruning_factor(self, n_variants):
        """Multiple of a particle's bound past which one episode's cost puts its fitness past it.

        If one of the ``n_variants`` costs exceeds ``pruning_factor * bound`` the aggregate
        exceeds ``bound`` (all costs are >= 0): worst 1, mean ``n`` (the sum exceeds
        ``n * bound``), cvar the tail size ``m`` (if that cost is not in the tail, every cost of
        the tail is at least as large, so the tail's sum exceeds ``m * bound`` either way).

        Parameters
        ----------
        n_variants : int
            Episodes per particle, >= 1.

        Returns
        -------
        int
        """
        n_variants = check_integer('n_variants', n_variants, 1)
        if self.aggregate == 'worst':
            return 1
        if self.aggregate == 'cvar':
            return cvar_tail_size(self.cvar_level, n_variants)
        return n_variants

    @property
    def needs_reference(self):
        """True if the cost needs the reference gains' episode on every variant."""
        return self.cost == 'relative_itae' or self.chattering_limit > 0.0

    def describe(self):
        """One line saying what the fitness is, for results files and logs (str)."""
        words = ['ITAE (m s^2)' if self.cost == 'itae' else
                 'ITAE relative to the reference gains on the same variant']
        if self.variation_weight > 0.0:
            words.append(f'+ {self.variation_weight!r} * command total variation')
        if self.chattering_limit > 0.0:
            words.append(f'infeasible where the command total variation exceeds '
                         f'{self.chattering_limit!r} x the reference gains\'')
        return ' '.join(words)


def _per_variant(name, values, n_variants):
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (n_variants,):
        raise TunerError(f'{name} shape {values.shape} is not allowed: use ({n_variants},), '
                         'one value per variant')
    return values


def combine_fitness(itae, total_variation, settings, reference_itae=None,
                    reference_total_variation=None):
    """Fitness per particle from per-episode ITAE and command total variation.

    Parameters
    ----------
    itae : array_like, shape (n_particles, n_variants)
        ITAE of each episode (m s^2), ``+inf`` for an aborted one.
    total_variation : array_like or None, shape (n_particles, n_variants)
        ``sum_k |u_k - u_{k-1}|`` of each episode (V); only read if
        ``settings.variation_weight > 0`` or ``settings.chattering_limit > 0`` (None allowed
        otherwise).
    settings : FitnessSettings
    reference_itae, reference_total_variation : array_like, shape (n_variants,), optional
        The reference gains' ITAE (m s^2) and total variation (V) per variant; required when
        ``settings.needs_reference``.

    Returns
    -------
    numpy.ndarray, shape (n_particles,)
        ``aggregate_j(c_j + variation_weight * TV_j)`` (m s^2, or 1 for ``relative_itae``);
        ``+inf`` if any episode of the particle was aborted or chattered.
    """
    cost = np.array(itae, dtype=np.float64)
    if cost.ndim != 2 or cost.shape[1] < 1:
        raise TunerError(f'itae shape {cost.shape} is not allowed: use (n_particles, '
                         'n_variants), one column per variant')
    if np.any(np.isnan(cost)):
        raise TunerError('itae contains NaN, which is not allowed: an aborted episode must '
                         'report +inf')
    if settings.needs_reference and (reference_itae is None
                                     or reference_total_variation is None):
        raise TunerError(f'cost={settings.cost!r} with chattering_limit='
                         f'{settings.chattering_limit!r} needs reference_itae and '
                         'reference_total_variation (the reference gains\' episodes)')
    variation = None
    if settings.variation_weight > 0.0 or settings.chattering_limit > 0.0:
        variation = np.asarray(total_variation, dtype=np.float64)
        if variation.shape != cost.shape:
            raise TunerError(f'total_variation shape {variation.shape} is not allowed: use '
                             f'{cost.shape}, the shape of itae')
    if settings.chattering_limit > 0.0:
        limit = settings.chattering_limit * _per_variant(
            'reference_total_variation', reference_total_variation, cost.shape[1])
        cost = np.where(variation > limit, math.inf, cost)
    if settings.cost == 'relative_itae':
        cost = cost / _per_variant('reference_itae', reference_itae, cost.shape[1])
    if settings.variation_weight > 0.0:
        # An aborted episode's variation covers only the steps it ran; its cost is +inf anyway.
        cost = cost + settings.variation_weight * np.where(np.isfinite(cost), variation, 0.0)
    if settings.aggregate == 'worst':
        return cost.max(axis=1)
    if settings.aggregate == 'cvar':
        tail = cvar_tail_size(settings.cvar_level, cost.shape[1])
        # Sorting keeps +inf last, so a particle with an aborted episode stays at +inf.
        return np.sort(cost, axis=1)[:, cost.shape[1] - tail:].mean(axis=1)
    return cost.mean(axis=1)


class BatchEvaluator:
    """Evaluate particles ``(KI, KP, KU)`` with ROS-free closed-loop episodes, all at once.

    One call of :meth:`evaluate` runs ``ehas_pso_tuner.episode.run_episode_batch`` once, with
    ``n_particles * n_variants`` rows (row ``i * n_variants + j`` is particle ``i`` on variant
    ``j``), i.e. the same numba kernels as the nodes, parallel over rows. The variants are the
    leakage openings of ``fitness`` on ``plant_params`` or, if given, a
    :class:`~ehas_pso_tuner.uncertainty.VariantTable`.

    Parameters
    ----------
    plant_params : ehas_plant.parameters.PlantParameters
        Plant; its ``leakage_opening`` is replaced by each value of the X0 list. Ignored
        with ``variants``.
    reference, load : array_like, shape (N,)
        Reference position (m) and load force (N) on the control grid ``t_k = k T``
        (``ehas_load_profile.scenario.sample``). Ignored with ``variants``.
    fitness : FitnessSettings
        X0 list, aggregate and variation penalty.
    control_period : float
        T (s).
    n_substeps : int
        Plant RK4 substeps per control period.
    rules : numpy.ndarray
        (7, 7) FIS rule table.
    output_limit : float
        Controller command saturation (V).
    error_limit : float
        Abort threshold on the tracking error (m).
    variants : ehas_pso_tuner.uncertainty.VariantTable, optional
        Plant vectors and profiles of the variants (``uncertainty.variant_table``).
    reference_gains : sequence of float, optional
        ``(KI, KP, KU)`` the relative cost and the chattering limit compare with (the tuner
        passes its ``initial_gains``, the default gains); required when
        ``fitness.needs_reference``. Their episodes run once, here.

    Attributes
    ----------
    variants : ehas_pso_tuner.uncertainty.VariantTable
        The variants in use.
    reference_itae, reference_total_variation : numpy.ndarray or None
        The reference gains' ITAE (m s^2) and command total variation (V) per variant (None
        without ``reference_gains``).
    last_itae, last_status, last_total_variation, last_steps : numpy.ndarray or None
        Per-episode results of the last call, shape (n_particles, n_variants); ``last_steps``
        are the control periods each episode ran.
    last_periods : dict or None
        Control periods of the last call: ``periods_run`` and ``periods_saved`` (those that
        pruned episodes did not run up to the episode's end).

    Raises
    ------
    TunerError
        On invalid arguments, or if the reference gains fail (abort) on a variant: then no
        relative cost exists there.
    """

    #: Exact pruning (:class:`~ehas_pso_tuner.evaluators.Evaluator`): ``evaluate`` takes
    #: ``bounds``.
    prunes = True

    def __init__(self, plant_params, reference, load, fitness=FitnessSettings(),
                 control_period=1e-3, n_substeps=DEFAULT_SUBSTEPS, rules=LITERAL_RULES,
                 output_limit=10.0, error_limit=episode.DEFAULT_ERROR_LIMIT, variants=None,
                 reference_gains=None):
        if not isinstance(fitness, FitnessSettings):
            raise TunerError(f'fitness={fitness!r} is not allowed: use a FitnessSettings')
        self._fitness = fitness
        if variants is None:
            openings = fitness.leakage_openings
            reference = np.ascontiguousarray(reference, dtype=np.float64)
            load = np.ascontiguousarray(load, dtype=np.float64)
            variants = VariantTable(
                plant_vectors=episode.plant_vectors(plant_params, openings),
                references=reference[None, :], loads=load[None, :],
                profile_index=np.zeros(len(openings), dtype=np.int64),
                names=('leakage_opening',), values=np.array(openings)[:, None])
        elif not isinstance(variants, VariantTable):
            raise TunerError(f'variants={variants!r} is not allowed: use a VariantTable '
                             '(ehas_pso_tuner.uncertainty.variant_table)')
        self.variants = variants
        self._options = dict(
            control_period=check_real('control_period', control_period, 0.0,
                                      min_inclusive=False, unit='s'),
            n_substeps=check_integer('n_substeps', n_substeps, 1),
            rules=rules,
            output_limit=check_real('output_limit', output_limit, 0.0, min_inclusive=False,
                                    unit='V'),
            error_limit=check_real('error_limit', error_limit, 0.0, min_inclusive=False,
                                   unit='m'),
        )
        self.last_itae = None
        self.last_status = None
        self.last_total_variation = None
        self.last_steps = None
        self.last_periods = None
        self.reference_itae = self.reference_total_variation = None
        if fitness.needs_reference and reference_gains is None:
            raise TunerError(f'cost={fitness.cost!r} with chattering_limit='
                             f'{fitness.chattering_limit!r} needs reference_gains (KI, KP, KU)')
        if reference_gains is not None:
            self._run_reference(reference_gains)
        n_variants = self.episodes_per_particle
        # Per variant: the running cost is itae_scale * ITAE + variation_weight * TV, the cost
        # of combine_fitness; an episode past variation_limit is infeasible there.
        self._itae_scale = (1.0 / self.reference_itae if fitness.cost == 'relative_itae'
                            else np.ones(n_variants))
        self._variation_limit = (fitness.chattering_limit * self.reference_total_variation
                                 if fitness.chattering_limit > 0.0
                                 else np.full(n_variants, math.inf))

    def _run_reference(self, reference_gains):
        gains = np.asarray(reference_gains, dtype=np.float64)
        if gains.shape != (3,) or not np.all(np.isfinite(gains)):
            raise TunerError(f'reference_gains={reference_gains!r} is not allowed: use finite '
                             '(KI, KP, KU)')
        variant_index, rows = self.rows(gains[None, :])
        itae, status, variation, _ = self.run_rows(variant_index, rows)
        failed = np.flatnonzero(~np.isfinite(itae))
        if failed.size:
            j = int(failed[0])
            raise TunerError(
                f'the reference gains {tuple(float(g) for g in gains)} fail on variant {j} '
                f'{self.variants.records()[j]} ({episode.STATUS_NAMES[status[j]]}): the '
                'relative cost and the chattering limit need them to complete every variant; '
                'narrow the uncertainty set or choose other initial_gains')
        self.reference_itae = itae
        self.reference_total_variation = variation

    @property
    def fitness_settings(self):
        """The :class:`FitnessSettings` in use."""
        return self._fitness

    @property
    def episodes_per_particle(self):
        """Episodes run per particle (the number of variants)."""
        return self.variants.n_variants

    def rows(self, particles):
        """The episode rows of ``particles``: variant number and gains of each row.

        Parameters
        ----------
        particles : array_like, shape (n_particles, 3)
            Columns ``[KI, KP, KU]``.

        Returns
        -------
        variant_index : numpy.ndarray of int64, shape (n_particles * n_variants,)
        gains : numpy.ndarray, shape (n_particles * n_variants, 3)
            Row ``i * n_variants + j`` is particle ``i`` on variant ``j``.
        """
        particles = np.asarray(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != 3 or particles.shape[0] < 1:
            raise TunerError(f'particles shape {particles.shape} is not allowed: use '
                             '(n_particles, 3) columns [KI, KP, KU]')
        n_variants = self.episodes_per_particle
        variant_index = np.tile(np.arange(n_variants, dtype=np.int64), particles.shape[0])
        return variant_index, np.repeat(particles, n_variants, axis=0)

    def row_cost_bounds(self, bounds, n_particles):
        """Running-cost bound of every row of :meth:`rows` from the particles' bounds.

        Parameters
        ----------
        bounds : array_like, shape (n_particles,)
            A fitness above ``bounds[i]`` cannot change the optimiser's state
            (:meth:`~ehas_pso_tuner.apso.SwarmOptimizer.fitness_bounds`); >= 0 or ``+inf``.
        n_particles : int
            Particles of the evaluation.

        Returns
        -------
        numpy.ndarray, shape (n_particles * n_variants,)
            ``pruning_factor * bounds[i] * (1 + PRUNING_MARGIN)`` on the rows of particle i.
        """
        bounds = np.array(bounds, dtype=np.float64)
        if bounds.shape != (n_particles,) or not np.all(bounds >= 0.0):
            raise TunerError(f'bounds {bounds!r:.80} are not allowed: use {n_particles} '
                             'numbers >= 0 or inf, one per particle')
        factor = self._fitness.pruning_factor(self.episodes_per_particle)
        return np.repeat(bounds * factor * (1.0 + PRUNING_MARGIN), self.episodes_per_particle)

    def run_rows(self, variant_index, gains, cost_bound=None):
        """Run the episodes of some rows (one ``run_episode_batch`` call).

        Parameters
        ----------
        variant_index : array_like of int, shape (B,)
            Variant of each row.
        gains : array_like, shape (B, 3)
            ``[KI, KP, KU]`` of each row.
        cost_bound : array_like, shape (B,), optional
            Running-cost bound of each row (:meth:`row_cost_bounds`): the row stops once its
            cost exceeds it, or once it exceeds the chattering limit. None runs every row to
            its end.

        Returns
        -------
        itae : numpy.ndarray, shape (B,)
            ITAE (m s^2), ``+inf`` for a row whose status is neither ok nor pruned (the ITAE
            so far for a pruned row).
        status : numpy.ndarray of int64, shape (B,)
        total_variation : numpy.ndarray, shape (B,)
            Command total variation (V).
        steps : numpy.ndarray of int64, shape (B,)
            Control periods run.
        """
        variant_index = np.asarray(variant_index, dtype=np.int64)
        table = self.variants
        limits = {}
        if cost_bound is not None:
            limits = dict(itae_scale=self._itae_scale[variant_index],
                          variation_weight=self._fitness.variation_weight,
                          variation_limit=self._variation_limit[variant_index],
                          cost_bound=cost_bound)
        itae, status, total_variation, steps = episode.run_episode_batch(
            table.plant_vectors[variant_index], gains, table.references, table.loads,
            profile_index=table.profile_index[variant_index], return_total_variation=True,
            return_steps=True, **limits, **self._options)
        counted = (status == episode.STATUS_OK) | (status == episode.STATUS_PRUNED)
        return np.where(counted, itae, math.inf), status, total_variation, steps

    def combine(self, n_particles, itae, status, total_variation, steps):
        """Fitness per particle from the results of all rows (kept in the ``last_*`` arrays).

        Parameters
        ----------
        n_particles : int
        itae, status, total_variation, steps : numpy.ndarray, shape (n_particles * n_variants,)
            From :meth:`run_rows` over the rows of :meth:`rows`, in that order.

        Returns
        -------
        numpy.ndarray, shape (n_particles,)
        """
        shape = (n_particles, self.episodes_per_particle)
        self.last_itae = np.asarray(itae).reshape(shape)
        self.last_status = np.asarray(status).reshape(shape)
        self.last_total_variation = np.asarray(total_variation).reshape(shape)
        self.last_steps = np.asarray(steps).reshape(shape)
        stopped = ((self.last_status == episode.STATUS_PRUNED)
                   | (self.last_status == episode.STATUS_CHATTERING))
        periods = self.variants.references.shape[1]
        self.last_periods = {
            'periods_run': int(self.last_steps.sum()),
            'periods_saved': int((periods - self.last_steps[stopped]).sum())}
        return combine_fitness(self.last_itae, self.last_total_variation, self._fitness,
                               self.reference_itae, self.reference_total_variation)

    def close(self):
        """Nothing to release: the episodes run in this process (the Evaluator interface)."""

    def evaluate(self, particles, bounds=None):
        """Fitness of each particle.

        Parameters
        ----------
        particles : array_like, shape (n_particles, 3)
            Columns ``[KI, KP, KU]``: error gain (1/m), error-rate gain (s/m), output gain (V).
        bounds : array_like, shape (n_particles,), optional
            Prune: particle i's episodes may stop as soon as its fitness must exceed
            ``bounds[i]`` (>= 0 or ``+inf``), and then report a value above ``bounds[i]``
            that is a lower bound of its fitness (:meth:`row_cost_bounds`); a fitness at or
            below the bound is exact. None (default) runs every episode to its end.

        Returns
        -------
        numpy.ndarray, shape (n_particles,)
            Fitness (m s^2), ``+inf`` for a particle with an aborted episode.
        """
        variant_index, gains = self.rows(particles)
        n_particles = len(gains) // self.episodes_per_particle
        cost_bound = None if bounds is None else self.row_cost_bounds(bounds, n_particles)
        return self.combine(n_particles, *self.run_rows(variant_index, gains, cost_bound))
