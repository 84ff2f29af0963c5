"""The one interface of the tuner's evaluators: what :func:`~ehas_pso_tuner.tuning.run_tuning`
needs of whatever runs the episodes.

Three implement it: :class:`~ehas_pso_tuner.fitness.BatchEvaluator` (ROS-free episodes in this
process), :class:`~ehas_pso_tuner.dask_evaluator.DaskEvaluator` (the same episodes on Dask
workers, bit for bit) and :class:`~ehas_pso_tuner.graph.evaluator.GraphEvaluator` (episodes on
live nodes).
"""
from typing import Optional, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Evaluator(Protocol):
    """Fitness of particles ``(KI, KP, KU)`` for the tuning loop.

    Attributes
    ----------
    episodes_per_particle : int
        Episodes one particle costs (its plant variants or leakage openings); the progress
        counts episodes with it.
    prunes : bool
        Whether :meth:`evaluate` takes the optimiser's ``bounds`` and stops hopeless episodes
        exactly (docs/tuner.md, "Exact pruning"); False: ``bounds`` must be None.
    last_periods : dict or None
        ``periods_run`` and ``periods_saved`` of the last :meth:`evaluate`; None where the
        evaluator does not count control periods (live nodes).
    """

    episodes_per_particle: int
    prunes: bool
    last_periods: Optional[dict]

    def evaluate(self, particles, bounds=None) -> np.ndarray:
        """Fitness per particle (to minimise, ``+inf`` for a failed particle).

        Parameters
        ----------
        particles : array_like, shape (n_particles, 3)
            Columns ``[KI, KP, KU]``: error gain (1/m), error-rate gain (s/m), output gain (V).
        bounds : array_like, shape (n_particles,), optional
            Fitness above which a particle cannot change the optimiser's course
            (:meth:`~ehas_pso_tuner.apso.SwarmOptimizer.fitness_bounds`); only where
            :attr:`prunes`.
        """

    def close(self) -> None:
        """Release what the evaluator started (a Dask cluster); the caller's objects stay."""
