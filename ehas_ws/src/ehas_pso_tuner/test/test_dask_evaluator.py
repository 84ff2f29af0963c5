"""Dask evaluator on a LocalCluster: equal to the batch evaluator bit for bit, survives a killed
worker, names an unreachable scheduler."""
import functools
import os
import signal
import socket
import threading
import time

import numpy as np
import pytest
import yaml

from ehas_pso_tuner import tuning
from ehas_pso_tuner.dask_evaluator import DaskEvaluator, connect
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator, make_evaluator, run_tuning

#: 16 sampled variants of every kind (plant and scenario) at two leakage openings: 32 per particle.
SETTINGS = TuningSettings(
    n_particles=4, n_iterations=3, duration=2.0, leakage_openings=(8e-5, 235e-5),
    aggregate='cvar', n_variants=16, variant_seed=1,
    uncertainty=('supply_pressure uniform 6.3e6 7.7e6; mass uniform 18 180; '
                 'bulk_modulus loguniform 5e8 1.4e9; friction_scale uniform 0.7 1.5; '
                 'peak_load uniform 250 2000; peak_load_time uniform 6 10'))
PARTICLES = np.array([[2000.0, 10.0, 0.5], [8000.0, 12.0, 1.0], [500.0, 3.0, 0.1],
                      [15000.0, 90.0, 4.0]])


@pytest.fixture(scope='module')
def batch():
    evaluator = make_batch_evaluator(SETTINGS)
    # Compiles the episode kernel here once, so the workers load it from numba's cache.
    evaluator.evaluate(PARTICLES[:1])
    return evaluator


@pytest.fixture(scope='module')
def cluster(batch):
    client, local_cluster = connect('', timeout=60.0, n_workers=2)
    yield client
    client.close()
    local_cluster.close()


def test_robust_tuning_on_dask_equals_the_batch_evaluator(cluster, batch):
    assert batch.episodes_per_particle == 32
    dask = DaskEvaluator(functools.partial(make_batch_evaluator, SETTINGS), client=cluster,
                         chunk_rows=7, numba_threads=1)
    values = dask.evaluate(PARTICLES)
    np.testing.assert_array_equal(values, batch.evaluate(PARTICLES))
    for name in ('last_itae', 'last_status', 'last_total_variation'):
        np.testing.assert_array_equal(getattr(dask, name), getattr(batch, name))
    # Pruned: the bounds travel with the chunks.
    bounds = np.full(len(PARTICLES), float(np.min(values)))
    np.testing.assert_array_equal(dask.evaluate(PARTICLES, bounds),
                                  batch.evaluate(PARTICLES, bounds))
    for name in ('last_itae', 'last_status', 'last_total_variation', 'last_steps'):
        np.testing.assert_array_equal(getattr(dask, name), getattr(batch, name))
    assert dask.last_periods == batch.last_periods and dask.last_periods['periods_saved'] > 0
    expected = run_tuning(SETTINGS, batch)
    result = run_tuning(SETTINGS.replace(evaluator='dask'), dask)
    assert result.best_fitness == expected.best_fitness
    assert result.best_gains == expected.best_gains
    assert result.history == expected.history


def test_command_line_on_an_existing_scheduler(cluster, tmp_path, capsys):
    config = tmp_path / 'tuning.yaml'
    SETTINGS.to_yaml(config)
    output = tmp_path / 'out'
    address = cluster.scheduler_info()['address']
    assert tuning.main(['--config', str(config), '--output-dir', str(output), '--evaluator',
                        'dask', '--scheduler-address', address]) == 0
    results = yaml.safe_load((output / 'results.yaml').read_text())
    expected = run_tuning(SETTINGS, make_batch_evaluator(SETTINGS))
    assert results['best_fitness'] == expected.best_fitness
    assert results['settings']['evaluator'] == 'dask'
    assert results['settings']['scheduler_address'] == address
    assert ' episodes/s ' in capsys.readouterr().err


def test_a_killed_worker_loses_no_result(cluster, batch):
    settings = SETTINGS.replace(duration=4.0)
    reference = make_batch_evaluator(settings)
    expected = reference.evaluate(PARTICLES)
    dask = DaskEvaluator(functools.partial(make_batch_evaluator, settings), client=cluster,
                         chunk_rows=1, numba_threads=1)
    dask.evaluate(PARTICLES[:1])  # both workers hold the evaluator
    pids = cluster.run(os.getpid)
    victim = next(iter(pids))
    outcome = {}
    thread = threading.Thread(target=lambda: outcome.update(values=dask.evaluate(PARTICLES)))
    thread.start()
    deadline = time.monotonic() + 60.0
    while not cluster.processing(workers=[victim])[victim] and time.monotonic() < deadline:
        time.sleep(0.005)
    os.kill(pids[victim], signal.SIGKILL)
    # The iteration was still running when its worker died.
    assert thread.is_alive()
    thread.join(timeout=120.0)
    np.testing.assert_array_equal(outcome['values'], expected)
    np.testing.assert_array_equal(dask.last_itae, reference.last_itae)
    assert pids[victim] not in cluster.run(os.getpid).values()


def test_unreachable_scheduler_is_named():
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        port = probe.getsockname()[1]
    address = f'tcp://127.0.0.1:{port}'
    with pytest.raises(TunerError, match=f"scheduler_address='{address}' cannot be reached "
                                         'within 1 s'):
        make_evaluator(SETTINGS.replace(evaluator='dask', scheduler_address=address,
                                        scheduler_timeout=1.0))
