"""Benchmark figures of the tuner: the episode batch, the paper's APSO budget, exact pruning.

``scripts/bench.sh episode_batch_s`` (:func:`episode_batch`), ``pso_paper_scale_s``
(:func:`pso_paper_scale`) and ``pruning_saved_fraction`` (:func:`pruning`).
"""
import tempfile
import time
from pathlib import Path

import numpy as np

from ehas_fuzzy_controller.control_law import DEFAULT_GAINS
from ehas_load_profile.scenario import ExcavatorScenario, sample
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner.episode import run_episode, run_episode_batch
from ehas_pso_tuner.errors import check_integer
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator, run_tuning


def episode_batch(repeats=5):
    """Benchmark figures of the episode (``scripts/bench.sh episode_batch_s``).

    Times one 25-row batch of 20 s episodes of the default scenario at X0 = 8e-5 m (the paper's
    swarm size; gains spread log-uniformly over a factor 2 around ``DEFAULT_GAINS``, seed 0) at
    the default control period and substeps, after a warm-up call that compiles or loads the
    numba cache (both kernels). The median of ``repeats`` runs is reported, since the machine
    is shared.

    Parameters
    ----------
    repeats : int
        Timed batches, >= 1.

    Returns
    -------
    list of (str, float, str)
        ``episode_batch_s`` (wall s per 25-episode batch), ``episode_batch_cpu_s`` (CPU s of
        all threads for it: less sensitive to other jobs), ``episode_cpu_ms`` (CPU ms per 20 s
        episode), ``episode_batch_ms_per_episode`` (ms),
        ``episode_paper_scale_estimate_s`` (500 batches, the paper's APSO budget, s),
        ``episode_single_ms`` (one ``run_episode`` with traces, ms) and
        ``closed_loop_itae_x0_8e-5`` (ITAE with ``DEFAULT_GAINS``, m s^2).
    """
    repeats = check_integer('repeats', repeats, 1)
    scenario = ExcavatorScenario()
    plant = PlantParameters(leakage_opening=8e-5)
    _, reference, load = sample(scenario, DEFAULT_GAINS.control_period)
    rng = np.random.default_rng(0)
    centre = np.array([DEFAULT_GAINS.error_gain, DEFAULT_GAINS.error_rate_gain,
                       DEFAULT_GAINS.output_gain])
    gains = centre * 2.0 ** rng.uniform(-1.0, 1.0, size=(25, 3))
    pvecs = np.tile(plant.to_vector(), (25, 1))
    run_episode_batch(pvecs[:2], gains[:2], reference, load)
    run_episode(plant, DEFAULT_GAINS, scenario, 0.01)
    seconds = []
    cpu_seconds = []
    for _ in range(repeats):
        start, cpu_start = time.perf_counter(), time.process_time()
        run_episode_batch(pvecs, gains, reference, load)
        seconds.append(time.perf_counter() - start)
        cpu_seconds.append(time.process_time() - cpu_start)
    batch = float(np.median(seconds))
    start = time.perf_counter()
    result = run_episode(plant, DEFAULT_GAINS, scenario)
    single = time.perf_counter() - start
    return [
        ('episode_batch_s', round(batch, 4), 's'),
        ('episode_batch_cpu_s', round(float(np.median(cpu_seconds)), 4), 's'),
        ('episode_cpu_ms', round(1e3 * float(np.median(cpu_seconds)) / 25, 3), 'ms'),
        ('episode_batch_ms_per_episode', round(1e3 * batch / 25, 3), 'ms'),
        ('episode_paper_scale_estimate_s', round(500 * batch, 1), 's'),
        ('episode_single_ms', round(1e3 * single, 2), 'ms'),
        ('closed_loop_itae_x0_8e-5', float(f'{result.itae:.6g}'), 'm s^2'),
    ]


class _TimedEvaluator:
    """Wraps an evaluator and adds up the wall time spent in it."""

    def __init__(self, evaluator):
        self._evaluator = evaluator
        self.seconds = 0.0

    prunes = True

    @property
    def last_periods(self):
        return self._evaluator.last_periods

    @property
    def episodes_per_particle(self):
        return self._evaluator.episodes_per_particle

    def close(self):
        self._evaluator.close()

    def evaluate(self, particles, bounds=None):
        start = time.perf_counter()
        try:
            return self._evaluator.evaluate(particles, bounds)
        finally:
            self.seconds += time.perf_counter() - start


def pso_paper_scale():
    """Wall time of the paper's full APSO budget with the batch evaluator.

    25 particles x 500 iterations of 20 s episodes at the default control period and plant
    substeps, checkpointing every iteration as a real run does, with the default settings
    (pruning on: ``pso_episode_ms`` is per episode evaluated, pruned ones included). The numba
    compilation (or cache load) is done by a first evaluation outside the timed run and
    reported separately.

    Returns
    -------
    list of (str, float, str)
        ``pso_paper_scale_s`` (s), ``pso_jit_warmup_s`` (s), ``pso_batch_iteration_s``
        (s per 25-episode batch), ``pso_episode_ms`` (ms of one 20 s episode, both cores) and
        ``pso_loop_overhead_ms`` (optimiser, checkpoint and bookkeeping per iteration, ms) and
        ``pso_paper_scale_best_itae`` (m s^2, the result, to spot behaviour changes).
    """
    settings = TuningSettings()
    evaluator = make_batch_evaluator(settings)
    start = time.perf_counter()
    evaluator.evaluate([settings.initial_gains] * settings.n_particles)
    warmup = time.perf_counter() - start
    timed = _TimedEvaluator(evaluator)
    with tempfile.TemporaryDirectory() as directory:
        start = time.perf_counter()
        result = run_tuning(settings, timed, checkpoint_path=Path(directory) / 'checkpoint.json')
        total = time.perf_counter() - start
    per_batch = timed.seconds / result.iterations
    episodes = result.evaluations * len(settings.leakage_openings)
    return [
        ('pso_paper_scale_s', round(total, 2), 's'),
        ('pso_jit_warmup_s', round(warmup, 2), 's'),
        ('pso_batch_iteration_s', round(per_batch, 4), 's'),
        ('pso_episode_ms', round(1e3 * timed.seconds / episodes, 3), 'ms'),
        ('pso_loop_overhead_ms', round(1e3 * (total - timed.seconds) / result.iterations, 3), 'ms'),
        ('pso_paper_scale_best_itae', result.best_fitness, 'm s^2'),
    ]


#: The robust set of the pruning figure: valve dynamics, loop delay and leakage opening.
PRUNING_UNCERTAINTY = ('valve_dynamics choice static second_order; valve_natural_frequency '
                       'loguniform 314 1257; loop_delay uniform 0 2e-3; leakage_opening '
                       'loguniform 8e-5 300e-5')


def pruning(n_iterations=30):
    """Control periods and time that exact pruning saves on a robust APSO run.

    The default APSO (25 particles) for ``n_iterations`` iterations of 20 s episodes on 16
    variants of :data:`PRUNING_UNCERTAINTY`, aggregate worst, cost relative_itae,
    chattering_limit 2: run once with ``pruning`` off and once on (after a warm-up that
    compiles or loads the kernels), and refused unless both give the same best fitness and gains
    at every iteration.

    Parameters
    ----------
    n_iterations : int
        Iterations of each run, >= 1.

    Returns
    -------
    list of (str, float, str)
        ``pruning_saved_fraction`` (periods saved / periods a run without pruning would run, as
        ``results.yaml`` reports it), ``pruning_saved_fraction_measured`` (1 - periods run with
        pruning / periods run without), ``pruning_tuning_s`` and ``unpruned_tuning_s`` (wall
        s), ``pruning_tuning_cpu_s`` and ``unpruned_tuning_cpu_s`` (CPU s of all threads: less
        sensitive to other jobs on the machine), ``pruning_speedup_cpu`` (unpruned over pruned
        CPU time).
    """
    n_iterations = check_integer('n_iterations', n_iterations, 1)
    settings = TuningSettings(n_iterations=n_iterations, uncertainty=PRUNING_UNCERTAINTY,
                              n_variants=16, aggregate='worst', cost='relative_itae',
                              chattering_limit=2.0)
    evaluator = make_batch_evaluator(settings)
    evaluator.evaluate([settings.initial_gains] * 2, bounds=[0.5, 0.5])
    runs = {}
    for enabled in (False, True):
        start, cpu_start = time.perf_counter(), time.process_time()
        result = run_tuning(settings.replace(pruning=enabled), evaluator)
        runs[enabled] = (result, time.perf_counter() - start, time.process_time() - cpu_start)
    (unpruned, wall_off, cpu_off), (pruned, wall_on, cpu_on) = runs[False], runs[True]
    key = [[(r['best_fitness'], r['best_position']) for r in run.history]
           for run in (unpruned, pruned)]
    if key[0] != key[1]:
        raise RuntimeError('pruning changed the tuning history: the pruning figures are void')
    return [
        ('pruning_saved_fraction', round(pruned.pruning_saved_fraction, 4), '1'),
        ('pruning_saved_fraction_measured',
         round(1.0 - pruned.periods_run / unpruned.periods_run, 4), '1'),
        ('pruning_tuning_s', round(wall_on, 2), 's'),
        ('unpruned_tuning_s', round(wall_off, 2), 's'),
        ('pruning_tuning_cpu_s', round(cpu_on, 2), 's'),
        ('unpruned_tuning_cpu_s', round(cpu_off, 2), 's'),
        ('pruning_speedup_cpu', round(cpu_off / cpu_on, 3), '1'),
    ]
