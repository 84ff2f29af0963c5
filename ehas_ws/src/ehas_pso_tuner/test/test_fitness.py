"""Fitness aggregation and the batch evaluator (rows = particles x X0, +inf on aborts)."""
import math

import numpy as np
import pytest

from ehas_load_profile.scenario import load_scenario, sample
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import episode
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.fitness import BatchEvaluator, FitnessSettings, combine_fitness

# Short episodes keep the test fast; the kernels are the same as for 20 s.
DURATION = 2.0
CONTROL_PERIOD = 1e-3
GOOD_GAINS = [1000.0, 100.0, 0.01]


@pytest.fixture(scope='module')
def profile():
    _, reference, load = sample(load_scenario('excavator'), CONTROL_PERIOD, DURATION)
    return reference, load


def test_plain_itae_is_the_default():
    settings = FitnessSettings()
    assert settings.leakage_openings == (235e-5,)
    itae = np.array([[0.5], [math.inf], [2.0]])
    np.testing.assert_array_equal(combine_fitness(itae, None, settings), [0.5, math.inf, 2.0])


def test_robust_mean_worst_and_variation_penalty():
    itae = np.array([[1.0, 3.0], [2.0, math.inf]])
    variation = np.array([[10.0, 20.0], [5.0, 1.0]])
    mean = FitnessSettings(leakage_openings=(8e-5, 235e-5), aggregate='mean')
    worst = FitnessSettings(leakage_openings=(8e-5, 235e-5), aggregate='worst')
    penalised = FitnessSettings(leakage_openings=(8e-5, 235e-5), aggregate='worst',
                                variation_weight=0.1)
    np.testing.assert_array_equal(combine_fitness(itae, variation, mean), [2.0, math.inf])
    np.testing.assert_array_equal(combine_fitness(itae, variation, worst), [3.0, math.inf])
    np.testing.assert_allclose(combine_fitness(itae, variation, penalised), [5.0, math.inf])


@pytest.mark.parametrize('kwargs, match', [
    (dict(leakage_openings=()), r'^leakage_openings=\[\]'),
    (dict(leakage_openings=(1e-4, -1e-4)), r'^leakage_openings\[1\]=-0.0001'),
    (dict(leakage_openings='235e-5'), '^leakage_openings='),
    (dict(aggregate='median'), '^aggregate='),
    (dict(variation_weight=-1.0), '^variation_weight='),
])
def test_bad_fitness_settings(kwargs, match):
    with pytest.raises(TunerError, match=match):
        FitnessSettings(**kwargs)


def test_combine_fitness_refuses_bad_shapes_and_nan():
    settings = FitnessSettings(leakage_openings=(8e-5, 235e-5), variation_weight=1.0)
    with pytest.raises(TunerError, match=r'itae shape \(3,\)'):
        combine_fitness(np.ones(3), np.ones(3), settings)
    with pytest.raises(TunerError, match='NaN'):
        combine_fitness([[1.0, math.nan]], [[1.0, 1.0]], settings)
    with pytest.raises(TunerError, match=r'total_variation shape \(1, 3\)'):
        combine_fitness([[1.0, 1.0]], [[1.0, 1.0, 1.0]], settings)


def test_batch_evaluator_rows_are_particles_times_leakage_openings(profile):
    reference, load = profile
    openings = (8e-5, 235e-5)
    fitness = FitnessSettings(leakage_openings=openings, aggregate='worst',
                              variation_weight=1e-5)
    evaluator = BatchEvaluator(PlantParameters(), reference, load, fitness,
                               control_period=CONTROL_PERIOD)
    particles = np.array([GOOD_GAINS, [500.0, 30.0, 0.02], [2000.0, 300.0, 0.005]])
    values = evaluator.evaluate(particles)
    assert values.shape == (3,) and evaluator.last_itae.shape == (3, 2)
    # Each (particle, X0) cell equals a direct one-row call of the episode batch.
    for i, gains in enumerate(particles):
        for j, x0 in enumerate(openings):
            itae, status, variation = episode.run_episode_batch(
                episode.plant_vectors(PlantParameters(), [x0]), [gains], reference, load,
                CONTROL_PERIOD, return_total_variation=True)
            assert evaluator.last_itae[i, j] == itae[0]
            assert evaluator.last_status[i, j] == status[0]
            assert evaluator.last_total_variation[i, j] == variation[0]
    expected = np.max(evaluator.last_itae + 1e-5 * evaluator.last_total_variation, axis=1)
    np.testing.assert_array_equal(values, expected)
    assert np.all(np.isfinite(values))


def test_aborted_episodes_score_inf_and_the_batch_goes_on(profile):
    reference, load = profile
    evaluator = BatchEvaluator(PlantParameters(), reference, load,
                               control_period=CONTROL_PERIOD, error_limit=1.8e-3)
    # Over these 2 s the good gains stay within 1.24 mm; a controller with almost no output
    # gain cannot follow the start of the stroke: its error passes 1.8 mm (2.3 mm) and aborts.
    values = evaluator.evaluate([GOOD_GAINS, [1000.0, 100.0, 1e-9]])
    assert math.isfinite(values[0]) and values[1] == math.inf
    assert evaluator.last_status[1, 0] == episode.STATUS_ERROR_LIMIT


def test_batch_evaluator_refuses_bad_particles(profile):
    reference, load = profile
    evaluator = BatchEvaluator(PlantParameters(), reference, load, control_period=CONTROL_PERIOD)
    with pytest.raises(TunerError, match=r'particles shape \(3,\)'):
        evaluator.evaluate([1.0, 2.0, 3.0])
    with pytest.raises(TunerError, match='fitness='):
        BatchEvaluator(PlantParameters(), reference, load, fitness={'aggregate': 'mean'})
