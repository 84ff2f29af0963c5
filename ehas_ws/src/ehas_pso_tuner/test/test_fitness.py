"""Fitness aggregation and the batch evaluator (rows = particles x X0, +inf on aborts)."""
import math

import numpy as np
import pytest

from ehas_load_profile.scenario import load_scenario, sample
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import episode
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.fitness import BatchEvaluator, FitnessSettings, combine_fitness
from ehas_pso_tuner.uncertainty import VariantTable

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


@pytest.mark.parametrize('kwargs, match', [
    (dict(cost='iae'), "^cost='iae'"),
    (dict(chattering_limit=0.5), r'^chattering_limit=0.5 .* use 0 \(off\) or >= 1'),
    (dict(chattering_limit=-1.0), '^chattering_limit='),
])
def test_bad_cost_and_chattering_settings(kwargs, match):
    with pytest.raises(TunerError, match=match):
        FitnessSettings(**kwargs)


def test_relative_cost_and_chattering_limit_against_the_reference():
    settings = FitnessSettings(leakage_openings=(8e-5, 235e-5), aggregate='worst',
                               cost='relative_itae', chattering_limit=2.0)
    itae = np.array([[1.0, 3.0], [0.5, 1.0], [0.1, 0.1]])
    variation = np.array([[10.0, 40.0], [20.0, 80.0], [20.0, 81.0]])
    reference = (np.array([2.0, 4.0]), np.array([10.0, 40.0]))
    # Row 1 is at the limit (twice the reference's variation), row 2 just beyond it.
    np.testing.assert_array_equal(combine_fitness(itae, variation, settings, *reference),
                                  [0.75, 0.25, math.inf])
    with pytest.raises(TunerError, match='needs reference_itae'):
        combine_fitness(itae, variation, settings)
    with pytest.raises(TunerError, match=r'reference_itae shape \(3,\)'):
        combine_fitness(itae, variation, settings, np.ones(3), np.ones(2))


def test_the_fitness_rejects_a_chattering_gain_set_that_plain_itae_prefers():
    # The paper-style tuned gains beat the default on plain ITAE over these variants (they win
    # the ideal loop at large X0 by 25x) but chatter with a one-period loop delay at small X0:
    # command total variation about 160x the default's.
    tuned, default = (9929.7, 33.5, 2.566), (2000.0, 10.0, 0.5)
    plant = PlantParameters()
    _, reference, load = sample(load_scenario('excavator'), CONTROL_PERIOD, 20.0)
    vectors = np.array([plant.replace(leakage_opening=235e-5).to_vector(),
                        plant.replace(leakage_opening=300e-5).to_vector(),
                        plant.replace(leakage_opening=8e-5, loop_delay=1e-3).to_vector()])
    variants = VariantTable(plant_vectors=vectors, references=reference[None, :],
                            loads=load[None, :], profile_index=np.zeros(3, dtype=np.int64),
                            names=('variant',), values=np.arange(3.0)[:, None])
    plain = BatchEvaluator(plant, None, None, FitnessSettings(), variants=variants)
    assert plain.evaluate([tuned, default]).argmin() == 0
    guarded = BatchEvaluator(plant, None, None, FitnessSettings(chattering_limit=2.0),
                             variants=variants, reference_gains=default)
    fitness = guarded.evaluate([tuned, default])
    assert fitness[0] == math.inf and math.isfinite(fitness[1])
    assert guarded.last_total_variation[0, 2] > 100 * guarded.reference_total_variation[2]
    with pytest.raises(TunerError, match='needs reference_gains'):
        BatchEvaluator(plant, None, None, FitnessSettings(chattering_limit=2.0),
                       variants=variants)


def test_reference_gains_that_fail_a_variant_are_refused(profile):
    with pytest.raises(TunerError, match=r'the reference gains \(2000.0, 10.0, 0.5\) fail on '
                                         r"variant 0 \{'leakage_opening': 8e-05\} \(error_limit\)"):
        BatchEvaluator(PlantParameters(), *profile,
                       FitnessSettings(leakage_openings=(8e-5,), cost='relative_itae'),
                       error_limit=1e-6, reference_gains=(2000.0, 10.0, 0.5))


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
