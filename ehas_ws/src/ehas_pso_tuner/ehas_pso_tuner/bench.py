"""Benchmark figures of the tuner (registered in scripts/bench.py)."""
import tempfile
import time
from pathlib import Path

from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator, run_tuning


class _TimedEvaluator:
    """Wraps an evaluator and adds up the wall time spent in it."""

    def __init__(self, evaluator):
        self._evaluator = evaluator
        self.seconds = 0.0

    def evaluate(self, particles):
        start = time.perf_counter()
        try:
            return self._evaluator.evaluate(particles)
        finally:
            self.seconds += time.perf_counter() - start


def pso_paper_scale():
    """Wall time of the paper's full APSO budget with the batch evaluator.

    25 particles x 500 iterations of 20 s episodes at the default control period and plant
    substeps, checkpointing every iteration as a real run does. The numba compilation (or
    cache load) is done by a first evaluation outside the timed run and reported separately.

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
