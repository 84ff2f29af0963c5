"""Fitness of a gain set from closed-loop episodes, and the batch evaluator of the tuner.

The paper's fitness is the ITAE of one episode (eq 37) at one leakage opening X0. Two options,
off by default, make it more useful on a real machine:

* robust fitness over several X0 values (the leakage grows as the valve wears): the mean or the
  worst case of the per-X0 costs;
* a penalty on the total variation of the valve command, ``sum_k |u_k - u_{k-1}|`` (V), against
  chattering, the very symptom the paper tunes against, which ITAE alone does not see.

Per episode ``j`` (one X0) the cost is ``J_j = ITAE_j + variation_weight * TV_j``; the fitness
of a particle aggregates ``J_j`` over the X0 list. An aborted or diverged episode has
``ITAE = +inf``, so its particle's fitness is ``+inf`` under either aggregate and the run goes
on.
"""
import dataclasses
import math

import numpy as np

from ehas_fuzzy_controller.fis import LITERAL_RULES
from ehas_plant.model import DEFAULT_SUBSTEPS
from ehas_pso_tuner import episode
from ehas_pso_tuner.errors import TunerError, check_choice, check_integer, check_real

AGGREGATES = ('mean', 'worst')

#: The paper's leakage opening of the tuning run (Fig. 17), m.
PAPER_TUNING_LEAKAGE_OPENING = 235e-5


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
        ``'mean'`` or ``'worst'`` (maximum) of the per-X0 costs; irrelevant for one X0.
    variation_weight : float
        Weight of the command total variation in the cost (m s^2 / V, ITAE per volt), >= 0;
        0 (default) gives the paper's plain ITAE.
    """

    leakage_openings: tuple = (PAPER_TUNING_LEAKAGE_OPENING,)
    aggregate: str = 'mean'
    variation_weight: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, 'leakage_openings', _check_leakage_openings(self.leakage_openings))
        check_choice('aggregate', self.aggregate, AGGREGATES)
        object.__setattr__(self, 'variation_weight', check_real(
            'variation_weight', self.variation_weight, 0.0, unit='m s^2/V'))


def combine_fitness(itae, total_variation, settings):
    """Fitness per particle from per-episode ITAE and command total variation.

    Parameters
    ----------
    itae : array_like, shape (n_particles, n_leakage_openings)
        ITAE of each episode (m s^2), ``+inf`` for an aborted one.
    total_variation : array_like or None, shape (n_particles, n_leakage_openings)
        ``sum_k |u_k - u_{k-1}|`` of each episode (V); only read if
        ``settings.variation_weight > 0`` (None allowed otherwise).
    settings : FitnessSettings

    Returns
    -------
    numpy.ndarray, shape (n_particles,)
        ``aggregate_j(ITAE_j + variation_weight * TV_j)`` (m s^2); ``+inf`` if any episode of
        the particle was aborted.
    """
    cost = np.array(itae, dtype=np.float64)
    if cost.ndim != 2 or cost.shape[1] != len(settings.leakage_openings):
        raise TunerError(f'itae shape {cost.shape} is not allowed: use (n_particles, '
                         f'{len(settings.leakage_openings)}), one column per leakage opening')
    if np.any(np.isnan(cost)):
        raise TunerError('itae contains NaN, which is not allowed: an aborted episode must '
                         'report +inf')
    if settings.variation_weight > 0.0:
        variation = np.asarray(total_variation, dtype=np.float64)
        if variation.shape != cost.shape:
            raise TunerError(f'total_variation shape {variation.shape} is not allowed: use '
                             f'{cost.shape}, the shape of itae')
        # An aborted episode's variation covers only the steps it ran; its cost is +inf anyway.
        cost = cost + settings.variation_weight * np.where(np.isfinite(cost), variation, 0.0)
    if settings.aggregate == 'worst':
        return cost.max(axis=1)
    return cost.mean(axis=1)


class BatchEvaluator:
    """Evaluate particles ``(KI, KP, KU)`` with ROS-free closed-loop episodes, all at once.

    One call of :meth:`evaluate` runs ``ehas_pso_tuner.episode.run_episode_batch`` once, with
    ``n_particles * n_leakage_openings`` rows (row ``i * n_leakage_openings + j`` is particle
    ``i`` at X0 number ``j``), i.e. the same numba kernels as the nodes, parallel over rows.

    Parameters
    ----------
    plant_params : ehas_plant.parameters.PlantParameters
        Plant; its ``leakage_opening`` is replaced by each value of the X0 list.
    reference, load : array_like, shape (N,)
        Reference position (m) and load force (N) on the control grid ``t_k = k T``
        (``ehas_load_profile.scenario.sample``).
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

    Attributes
    ----------
    last_itae, last_status, last_total_variation : numpy.ndarray or None
        Per-episode results of the last call, shape (n_particles, n_leakage_openings).
    """

    def __init__(self, plant_params, reference, load, fitness=FitnessSettings(),
                 control_period=1e-3, n_substeps=DEFAULT_SUBSTEPS, rules=LITERAL_RULES,
                 output_limit=10.0,
                 error_limit=episode.DEFAULT_ERROR_LIMIT):
        if not isinstance(fitness, FitnessSettings):
            raise TunerError(f'fitness={fitness!r} is not allowed: use a FitnessSettings')
        self._fitness = fitness
        self._pvecs = episode.plant_vectors(plant_params, fitness.leakage_openings)
        self._reference = np.ascontiguousarray(reference, dtype=np.float64)
        self._load = np.ascontiguousarray(load, dtype=np.float64)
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

    @property
    def fitness_settings(self):
        """The :class:`FitnessSettings` in use."""
        return self._fitness

    @property
    def episodes_per_particle(self):
        """Episodes run per particle (the number of leakage openings)."""
        return len(self._fitness.leakage_openings)

    def evaluate(self, particles):
        """Fitness of each particle.

        Parameters
        ----------
        particles : array_like, shape (n_particles, 3)
            Columns ``[KI, KP, KU]``: error gain (1/m), error-rate gain (s/m), output gain (V).

        Returns
        -------
        numpy.ndarray, shape (n_particles,)
            Fitness (m s^2), ``+inf`` for a particle with an aborted episode.
        """
        particles = np.asarray(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != 3 or particles.shape[0] < 1:
            raise TunerError(f'particles shape {particles.shape} is not allowed: use '
                             '(n_particles, 3) columns [KI, KP, KU]')
        n_particles, n_openings = particles.shape[0], self.episodes_per_particle
        gains = np.repeat(particles, n_openings, axis=0)
        pvecs = np.tile(self._pvecs, (n_particles, 1))
        itae, status, total_variation = episode.run_episode_batch(
            pvecs, gains, self._reference, self._load, return_total_variation=True,
            **self._options)
        shape = (n_particles, n_openings)
        itae = np.where(status == episode.STATUS_OK, itae, math.inf).reshape(shape)
        self.last_itae = itae
        self.last_status = status.reshape(shape)
        self.last_total_variation = total_variation.reshape(shape)
        return combine_fitness(itae, self.last_total_variation, self._fitness)
