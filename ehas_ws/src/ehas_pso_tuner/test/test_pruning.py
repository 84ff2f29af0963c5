"""Exact pruning: early-stopped episodes, their bounds, and tuning histories equal to unpruned."""
import dataclasses
import json
import math

import numpy as np
import pytest

from ehas_fuzzy_controller.control_law import FuzzyPIGains
from ehas_load_profile.scenario import ExcavatorScenario, sample
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import episode
from ehas_pso_tuner.apso import SwarmSettings, make_optimizer
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.fitness import PRUNING_MARGIN, FitnessSettings, combine_fitness
from ehas_pso_tuner.outputs import results_document
from ehas_pso_tuner.progress import ProgressBar, ProgressInfo
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator, run_tuning

SCENARIO = ExcavatorScenario()
#: The reference rests for the first second: two seconds hold one move.
DURATION = 2.0
UNCERTAINTY = ('valve_dynamics choice static second_order; valve_natural_frequency loguniform '
               '314 1257; loop_delay uniform 0 2e-3; leakage_opening loguniform 8e-5 300e-5')
#: Per-episode costs: relative ITAE with the chattering limit and a variation penalty (every
#: term of the kernel's running cost), and the paper's plain ITAE.
COSTS = {'relative_itae': dict(cost='relative_itae', chattering_limit=2.0, variation_weight=0.01),
         'itae': dict(cost='itae')}
AGGREGATES = {'worst': dict(aggregate='worst'), 'mean': dict(aggregate='mean'),
              'cvar': dict(aggregate='cvar', cvar_level=0.5)}


def small_settings(**changes):
    values = dict(n_particles=6, n_iterations=5, duration=DURATION, uncertainty=UNCERTAINTY,
                  n_variants=4, seed=3)
    values.update(changes)
    return TuningSettings(**values)


def rows(plants, gains):
    return [p.to_vector() for p in plants], [[g.error_gain, g.error_rate_gain, g.output_gain]
                                             for g in gains]


class RecordingEvaluator:
    """Passes through to a batch evaluator and keeps every swarm it was asked to evaluate."""

    def __init__(self, inner, fail_at_call=None):
        self.inner = inner
        self.swarms = []
        self.fail_at_call = fail_at_call

    prunes = True

    @property
    def last_periods(self):
        return self.inner.last_periods

    @property
    def episodes_per_particle(self):
        return self.inner.episodes_per_particle

    def close(self):
        self.inner.close()

    def evaluate(self, particles, bounds=None):
        if self.fail_at_call is not None and len(self.swarms) + 1 == self.fail_at_call:
            raise KeyboardInterrupt
        self.swarms.append(np.array(particles))
        return self.inner.evaluate(particles, bounds)


def test_infinite_bounds_give_the_unpruned_rows_bit_for_bit():
    plants = [PlantParameters(), PlantParameters(leakage_opening=235e-5, loop_delay=1.5e-3),
              PlantParameters(valve_dynamics='second_order'), PlantParameters()]
    # The weak gains lose the reference: an aborted row is checked too.
    gains = [episode.DEFAULT_GAINS] * 3 + [FuzzyPIGains(error_gain=10.0, error_rate_gain=0.0,
                                                        output_gain=0.01)]
    singles = [episode.run_episode(p, g, SCENARIO, DURATION, error_limit=1e-3)
               for p, g in zip(plants, gains)]
    _, reference, load = sample(SCENARIO, 1e-3, DURATION)
    pvecs, gain_rows = rows(plants, gains)
    plain = episode.run_episode_batch(pvecs, gain_rows, reference, load, error_limit=1e-3,
                                      return_total_variation=True, return_steps=True)
    checked = episode.run_episode_batch(
        pvecs, gain_rows, reference, load, error_limit=1e-3, return_total_variation=True,
        return_steps=True, itae_scale=[1.0, 2e4, 0.5, 3.0], variation_weight=0.7,
        variation_limit=np.full(4, math.inf), cost_bound=math.inf)
    assert [s.status for s in singles][-1] == 'error_limit'
    for got, want in zip(checked, plain):
        np.testing.assert_array_equal(got, want)
    assert list(plain[0]) == [s.itae for s in singles]
    assert list(plain[2]) == [s.total_variation for s in singles]
    assert list(plain[3]) == [s.steps for s in singles]


def test_a_pruned_row_stops_with_the_partial_cost_of_the_periods_it_ran():
    plant = PlantParameters(leakage_opening=235e-5)
    single = episode.run_episode(plant, episode.DEFAULT_GAINS, SCENARIO, DURATION)
    _, reference, load = sample(SCENARIO, 1e-3, DURATION)
    pvecs, gain_rows = rows([plant] * 3, [episode.DEFAULT_GAINS] * 3)
    weight = 1e-6
    full_cost = single.itae + weight * single.total_variation
    bounds = [full_cost / 3.0, full_cost, math.inf]
    itae, status, variation, steps = episode.run_episode_batch(
        pvecs, gain_rows, reference, load, return_total_variation=True, return_steps=True,
        variation_weight=weight, cost_bound=bounds)
    assert list(status) == [episode.STATUS_PRUNED, episode.STATUS_OK, episode.STATUS_OK]
    k = steps[0]
    assert 0 < k < reference.size
    assert itae[0] + weight * variation[0] > bounds[0]
    # The running sums of the periods run, in the kernel's order: a lower bound of the episode.
    assert itae[0] == episode.itae_on_grid(reference[:k], single.position[:k], 1e-3)
    previous, total_variation = 0.0, 0.0
    for command in single.command[:k]:
        total_variation += abs(command - previous)
        previous = command
    assert variation[0] == total_variation
    assert itae[0] <= single.itae and variation[0] <= single.total_variation
    assert (itae[1], variation[1]) == (single.itae, single.total_variation)


def test_a_chattering_row_stops_once_past_its_variation_limit():
    plant = PlantParameters()
    single = episode.run_episode(plant, episode.DEFAULT_GAINS, SCENARIO, DURATION)
    _, reference, load = sample(SCENARIO, 1e-3, DURATION)
    pvecs, gain_rows = rows([plant], [episode.DEFAULT_GAINS])
    limit = single.total_variation / 2.0
    itae, status, variation, steps = episode.run_episode_batch(
        pvecs, gain_rows, reference, load, return_total_variation=True, return_steps=True,
        variation_limit=limit)
    assert status[0] == episode.STATUS_CHATTERING and itae[0] == math.inf
    assert variation[0] > limit and steps[0] < reference.size
    assert episode.STATUS_NAMES[status[0]] == 'chattering'


@pytest.mark.parametrize('aggregate', sorted(AGGREGATES))
def test_one_cost_past_the_factor_times_the_bound_puts_the_aggregate_past_it(aggregate):
    settings = FitnessSettings(**AGGREGATES[aggregate])
    rng = np.random.default_rng(1)
    for n_variants in (1, 2, 5, 16):
        factor = settings.pruning_factor(n_variants)
        bound = 1.0
        costs = rng.uniform(0.0, 0.01, size=(200, n_variants))
        # The smallest cost a pruned episode can have, anywhere in the row.
        costs[np.arange(200), rng.integers(0, n_variants, 200)] = np.nextafter(
            factor * bound * (1.0 + PRUNING_MARGIN), math.inf)
        assert np.all(combine_fitness(costs, None, settings) > bound)
    assert FitnessSettings(aggregate='cvar', cvar_level=0.9).pruning_factor(16) == 2
    assert FitnessSettings(aggregate='mean').pruning_factor(16) == 16


@pytest.mark.parametrize('cost', sorted(COSTS))
def test_pruned_particles_report_a_lower_bound_above_their_bound(cost):
    settings = small_settings(aggregate='worst', **COSTS[cost])
    evaluator = make_batch_evaluator(settings)
    particles = np.array([settings.initial_gains, [8000.0, 12.0, 1.0], [500.0, 3.0, 0.1],
                          [15000.0, 90.0, 4.0], [2500.0, 20.0, 0.3], [1000.0, 5.0, 2.0]])
    full = evaluator.evaluate(particles)
    assert evaluator.last_periods['periods_saved'] == 0
    bounds = np.full(len(particles), float(np.median(full[np.isfinite(full)])))
    pruned = evaluator.evaluate(particles, bounds)
    kept = full <= bounds
    np.testing.assert_array_equal(pruned[kept], full[kept])
    assert np.all(pruned[~kept] > bounds[~kept]) and np.all(pruned[~kept] <= full[~kept])
    stopped = np.isin(evaluator.last_status, [episode.STATUS_PRUNED, episode.STATUS_CHATTERING])
    assert stopped.any() and not stopped[kept].any()
    periods = evaluator.variants.references.shape[1]
    assert evaluator.last_periods == {
        'periods_run': int(evaluator.last_steps.sum()),
        'periods_saved': int((periods - evaluator.last_steps[stopped]).sum())}
    assert evaluator.last_periods['periods_saved'] > 0


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
@pytest.mark.parametrize('aggregate', sorted(AGGREGATES))
@pytest.mark.parametrize('cost', sorted(COSTS))
def test_tuning_history_is_the_same_with_and_without_pruning(algorithm, aggregate, cost):
    settings = small_settings(algorithm=algorithm, **AGGREGATES[aggregate], **COSTS[cost])
    runs = {}
    for pruning in (False, True):
        evaluator = RecordingEvaluator(make_batch_evaluator(settings))
        infos = []
        result = run_tuning(settings.replace(pruning=pruning), evaluator, progress=infos.append)
        runs[pruning] = result, evaluator.swarms, infos
    (unpruned, swarms, _), (pruned, pruned_swarms, infos) = runs[False], runs[True]
    for got, want in zip(pruned_swarms, swarms, strict=True):
        np.testing.assert_array_equal(got, want)
    key = [(r['best_fitness'], r['best_position']) for r in unpruned.history]
    assert [(r['best_fitness'], r['best_position']) for r in pruned.history] == key
    assert (pruned.best_fitness, pruned.best_gains) == (unpruned.best_fitness,
                                                       unpruned.best_gains)
    assert unpruned.periods_saved == 0 and unpruned.pruning_saved_fraction == 0.0
    # Pruning never runs a period the unpruned run skips, and saves what it does not run.
    assert pruned.periods_run + pruned.periods_saved >= unpruned.periods_run
    assert pruned.periods_run < unpruned.periods_run
    assert [i.periods_saved for i in infos] == [r['periods_saved'] for r in pruned.history]
    assert sum(i.periods_saved for i in infos) == pruned.periods_saved > 0
    document = results_document(pruned)
    assert document['pruning_periods_saved'] == pruned.periods_saved
    assert document['pruning_saved_fraction'] == pytest.approx(
        pruned.periods_saved / (pruned.periods_run + pruned.periods_saved))


def test_pruned_run_resumes_from_its_checkpoint_as_if_uninterrupted(tmp_path):
    settings = small_settings(aggregate='worst', **COSTS['relative_itae'], n_iterations=6)
    batch = make_batch_evaluator(settings)
    expected = run_tuning(settings, RecordingEvaluator(batch))
    checkpoint = tmp_path / 'checkpoint.json'
    first = RecordingEvaluator(batch, fail_at_call=4)
    with pytest.raises(KeyboardInterrupt):
        run_tuning(settings, first, checkpoint_path=checkpoint)
    # Pruning may be switched on resume: it does not change the swarms.
    second = RecordingEvaluator(batch)
    resumed = run_tuning(settings.replace(pruning=False), second, checkpoint_path=checkpoint)
    assert resumed.resumed_at == 3 and len(second.swarms) == 3
    key = [(r['best_fitness'], r['best_position']) for r in expected.history]
    assert [(r['best_fitness'], r['best_position']) for r in resumed.history] == key
    assert resumed.history[:3] == expected.history[:3]
    assert [r['periods_saved'] for r in resumed.history[3:]] == [0, 0, 0]
    assert resumed.periods_saved == sum(r['periods_saved'] for r in expected.history[:3])


def test_optimisers_bound_by_what_their_tell_compares_with():
    bounds = [[100.0, 1e4], [1.0, 100.0], [0.05, 5.0]]
    apso = make_optimizer(bounds, SwarmSettings(n_particles=4), seed=0)
    assert apso.fitness_bounds().tolist() == [math.inf] * 4
    apso.tell([3.0, 2.0, math.inf, 5.0])
    assert apso.fitness_bounds().tolist() == [2.0] * 4
    pso = make_optimizer(bounds, SwarmSettings(algorithm='pso', n_particles=4), seed=0)
    pso.tell([3.0, math.inf, 1.0, 5.0])
    assert pso.fitness_bounds().tolist() == [3.0, math.inf, 1.0, 5.0]
    pso.tell([4.0, 2.0, 0.5, 1.0])
    assert pso.fitness_bounds().tolist() == [3.0, 2.0, 0.5, 1.0]
    assert pso.history[-1]['best_fitness'] == 0.5


def test_bad_pruning_inputs_are_refused_naming_them():
    _, reference, load = sample(SCENARIO, 1e-3, 0.01)
    pvecs, gain_rows = rows([PlantParameters()] * 2, [episode.DEFAULT_GAINS] * 2)
    with pytest.raises(TunerError, match=r'cost_bound\[1\]=nan is not allowed'):
        episode.run_episode_batch(pvecs, gain_rows, reference, load, cost_bound=[1.0, math.nan])
    with pytest.raises(TunerError, match=r'itae_scale\[0\]=inf is not allowed'):
        episode.run_episode_batch(pvecs, gain_rows, reference, load, itae_scale=math.inf)
    with pytest.raises(TunerError, match=r'variation_limit shape \(3,\) is not allowed'):
        episode.run_episode_batch(pvecs, gain_rows, reference, load, variation_limit=[1.0] * 3)
    settings = small_settings(duration=0.01)
    evaluator = make_batch_evaluator(settings)
    with pytest.raises(TunerError, match='bounds .* are not allowed: use 2 numbers >= 0'):
        evaluator.evaluate([settings.initial_gains] * 2, bounds=[1.0])
    with pytest.raises(TunerError, match='pruning=1 is not allowed'):
        small_settings(pruning=1)
    optimizer = make_optimizer(small_settings().bounds, SwarmSettings(n_particles=2))
    with pytest.raises(TunerError, match='notes=.* is not allowed'):
        optimizer.tell([1.0, 2.0], notes={'best_fitness': 0.0})


def test_progress_bar_and_topic_show_the_periods_saved():
    from ehas_pso_tuner.tuner_node import progress_message

    info = ProgressInfo(3, 30, 0.5, (2000.0, 10.0, 0.5), 0.6, 0, 4.5, 40.0, 88.0,
                        periods_saved=12345, pruning_saved_fraction=0.375)
    assert ' pruned 38 % ' in ProgressBar().format(info)
    assert ' pruned' not in ProgressBar().format(dataclasses.replace(
        info, periods_saved=0, pruning_saved_fraction=0.0))
    fields = json.loads(progress_message(info))
    assert (fields['periods_saved'], fields['pruning_saved_fraction']) == (12345, 0.375)
