"""The Dask evaluator against the batch evaluator: ``scripts/bench.sh dask_local_efficiency``.

Both evaluate the same robust iterations (25 particles x 16 sampled variants of 20 s episodes)
one after the other in the same run: the batch evaluator in this process on every core
(numba threads), the Dask evaluator on a 2-worker LocalCluster (one single-threaded worker per
core). The ratio of their episode rates is the efficiency of the local Dask path; the fixed cost
per iteration and per task are measured with episodes too short to cost anything, and the CPU
time per episode is what docs/scale-out.md extrapolates from.
"""
import functools
import statistics
import time

import numpy as np

from ehas_pso_tuner.dask_evaluator import DaskEvaluator, connect
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator

ROBUST = TuningSettings(
    n_variants=16, leakage_openings=(235e-5,), aggregate='cvar',
    uncertainty=('leakage_opening uniform 8e-5 235e-5; supply_pressure uniform 6.3e6 7.7e6; '
                 'mass uniform 18 180; bulk_modulus loguniform 5e8 1.4e9; '
                 'friction_scale uniform 0.7 1.5; peak_load uniform 250 2000; '
                 'peak_load_time uniform 6 10'))
#: Episodes of one control period: what is left of an iteration is the Dask overhead.
EMPTY = ROBUST.replace(duration=1e-3)
N_PARTICLES = 25
WORKERS = 2


def _particles(seed):
    rng = np.random.default_rng(seed)
    centre = np.array(ROBUST.initial_gains)
    return centre * 2.0 ** rng.uniform(-1.0, 1.0, size=(N_PARTICLES, 3))


def _timed(evaluate, iterations):
    wall, cpu = [], []
    for iteration in range(iterations):
        particles = _particles(iteration)
        start, cpu_start = time.perf_counter(), time.process_time()
        evaluate(particles)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - cpu_start)
    return statistics.median(wall), statistics.median(cpu)


def dask_local_efficiency(iterations=3):
    """Figures of the Dask evaluator on this machine (list of ``(figure, value, unit)``).

    ``dask_local_efficiency`` (Dask episodes per second over the batch evaluator's),
    ``dask_episodes_per_s``, ``batch_episodes_per_s``, ``episode_cpu_ms`` (CPU per 20 s
    episode in the batch evaluator), ``dask_overhead_per_iteration_ms`` (an iteration of empty
    episodes in the default chunking), ``dask_overhead_per_task_ms`` (the same with one row per
    task), ``dask_cluster_start_s`` (LocalCluster up) and ``dask_first_iteration_s`` (workers
    build the evaluator and load the numba cache).
    """
    episodes = N_PARTICLES * ROBUST.n_variants
    batch = make_batch_evaluator(ROBUST)
    batch.evaluate(_particles(99)[:2])  # compile or load the numba cache here, not in the timing
    batch_wall, batch_cpu = _timed(batch.evaluate, iterations)
    start = time.perf_counter()
    client, cluster = connect('', timeout=120.0, n_workers=WORKERS)
    try:
        cluster_start = time.perf_counter() - start
        dask = DaskEvaluator(functools.partial(make_batch_evaluator, ROBUST), client=client,
                         numba_threads=1)
        start = time.perf_counter()
        dask.evaluate(_particles(99))
        first = time.perf_counter() - start
        dask_wall, _ = _timed(dask.evaluate, iterations)
        empty = DaskEvaluator(functools.partial(make_batch_evaluator, EMPTY), client=client)
        empty.evaluate(_particles(99))
        overhead, _ = _timed(empty.evaluate, 5)
        per_task = DaskEvaluator(functools.partial(make_batch_evaluator, EMPTY), client=client,
                                 chunk_rows=1)
        per_task_wall, _ = _timed(per_task.evaluate, 3)
    finally:
        client.close()
        cluster.close()
    return [
        ('dask_local_efficiency', round(batch_wall / dask_wall, 3), 'ratio'),
        ('dask_episodes_per_s', round(episodes / dask_wall, 1), '1/s'),
        ('batch_episodes_per_s', round(episodes / batch_wall, 1), '1/s'),
        ('episode_cpu_ms', round(1e3 * batch_cpu / episodes, 2), 'ms'),
        ('dask_overhead_per_iteration_ms', round(1e3 * overhead, 1), 'ms'),
        ('dask_overhead_per_task_ms', round(1e3 * per_task_wall / episodes, 2), 'ms'),
        ('dask_cluster_start_s', round(cluster_start, 2), 's'),
        ('dask_first_iteration_s', round(first, 2), 's'),
    ]
