"""Tuning runs of the study: PSO-FLC at one X0, robust tuning over X0, and APSO vs standard PSO
vs CMA-ES on the same evaluator and budget."""
import math
import time

import numpy as np

from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import apso
from ehas_pso_tuner.fitness import BatchEvaluator, FitnessSettings
from ehas_pso_tuner.tuning import TuningSettings

ALGORITHMS = ('apso', 'pso', 'cma')
#: CMA-ES needs finite values: an aborted episode scores this (m s^2), far above any ITAE of a
#: completed 20 s episode (about 1e-2 for a loop that chatters at full command).
CMA_FAILURE_FITNESS = 1.0


def evaluator(openings, reference, load, aggregate='mean'):
    """``fitness.BatchEvaluator`` with plain ITAE over ``openings`` (m)."""
    return BatchEvaluator(PlantParameters(), reference, load,
                          FitnessSettings(leakage_openings=list(openings), aggregate=aggregate))


def search_box():
    """The tuner's default log box (one decade around the default gains) and its start point."""
    settings = TuningSettings()
    return settings.bounds, tuple(settings.initial_gains)


def run_optimiser(algorithm, seed, fitness, particles, iterations, progress=None):
    """Minimise ``fitness.evaluate`` with one optimiser, ``particles x iterations`` evaluations.

    APSO and standard PSO are ``apso.make_optimizer`` with the paper's / Clerc-Kennedy settings;
    CMA-ES is ``cma.CMAEvolutionStrategy`` in the same normalised log box ([0, 1]^3, mapped by
    the swarm's own ``to_unit``/``from_unit``), population = ``particles``, initial step 0.2 box
    widths (APSO's alpha0), started at the default gains (the swarms include them as particle 0).

    Returns
    -------
    dict
        ``algorithm``, ``seed``, ``best_gains``, ``best_fitness`` (m s^2), ``curve`` (best so
        far per iteration), ``wall_s``.
    """
    bounds, initial = search_box()
    settings = apso.SwarmSettings(algorithm='pso' if algorithm == 'pso' else 'apso',
                                  n_particles=particles, n_iterations=iterations)
    swarm = apso.make_optimizer(bounds, settings, seed, initial_position=initial)
    start = time.perf_counter()
    curve = []
    if algorithm in ('apso', 'pso'):
        while not swarm.done:
            swarm.tell(fitness.evaluate(swarm.ask()))
            curve.append(swarm.best_fitness)
            if progress:
                progress(len(curve), iterations)
        best_gains, best = swarm.best_position, swarm.best_fitness
    else:
        import cma  # the comparison's only user; a plain study run without it fails here

        strategy = cma.CMAEvolutionStrategy(
            swarm.to_unit(np.asarray(initial)).tolist(), 0.2,
            {'popsize': particles, 'bounds': [0.0, 1.0], 'seed': seed + 1, 'verbose': -9,
             'maxiter': iterations, 'tolfun': 0.0, 'tolx': 0.0, 'tolfunhist': 0.0,
             'tolstagnation': 10 * iterations, 'tolflatfitness': 10 * iterations})
        best, best_gains = math.inf, None
        for _ in range(iterations):
            unit = np.array(strategy.ask())
            gains = swarm.from_unit(unit)
            values = np.asarray(fitness.evaluate(gains), dtype=float)
            index = int(np.argmin(values))
            if values[index] < best:
                best, best_gains = float(values[index]), gains[index]
            strategy.tell(unit.tolist(), np.where(np.isfinite(values), values,
                                                  CMA_FAILURE_FITNESS).tolist())
            curve.append(best)
            if progress:
                progress(len(curve), iterations)
    return {'algorithm': algorithm, 'seed': int(seed),
            'best_gains': None if best_gains is None else [float(g) for g in best_gains],
            'best_fitness': float(best), 'curve': [float(c) for c in curve],
            'wall_s': time.perf_counter() - start}
