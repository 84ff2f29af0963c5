"""Uncertainty sets: parsing, reproducible space-filling samples, variant rows, aggregates."""
import math

import numpy as np
import pytest

from ehas_load_profile.scenario import ExcavatorScenario, load_scenario, sample
from ehas_plant import model
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import episode
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.fitness import FitnessSettings, combine_fitness
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator
from ehas_pso_tuner.uncertainty import UncertainParameter, UncertaintySet, variant_table

DURATION = 2.0
CONTROL_PERIOD = 1e-3
#: Every kind of quantity: valve wear, supply, load mass, oil, friction, digging force and timing.
ROBUST_SET = ('leakage_opening uniform 8e-5 235e-5; supply_pressure uniform 6.3e6 7.7e6; '
              'mass uniform 18 180; bulk_modulus loguniform 5e8 1.4e9; '
              'friction_scale uniform 0.7 1.5; peak_load uniform 250 2000; '
              'peak_load_time uniform 6 10')


def test_parse_and_canonical_text():
    parameter = UncertainParameter.parse('bulk_modulus loguniform 5e8 1.4e9')
    assert parameter == UncertainParameter('bulk_modulus', 'loguniform', 5e8, 1.4e9)
    assert UncertainParameter.parse(parameter.to_text()) == parameter
    settings = TuningSettings(uncertainty='mass uniform 18 180\n  peak_load uniform 250 2000;')
    assert settings.uncertainty == 'mass uniform 18.0 180.0; peak_load uniform 250.0 2000.0'
    listed = TuningSettings.from_dict({'uncertainty': ['mass uniform 18 180',
                                                       'peak_load uniform 250 2000']})
    assert listed == settings
    assert TuningSettings().uncertainty_set() is None


@pytest.mark.parametrize('text, match', [
    ('mass uniform 18', 'use "<name> <distribution> <lower> <upper>"'),
    ('piston_mass uniform 1 2', "name 'piston_mass' is not allowed"),
    ('valve_dynamics uniform 1 2', 'valve_dynamics uniform is not allowed: text fields'),
    ('mass normal 1 2', 'mass distribution'),
    ('mass uniform 180 18', r'range \[180.0, 18.0\] is not allowed'),
    ('mass loguniform 0 18', 'use 0 < lower < upper'),
    ('mass uniform a 18', 'must be numbers'),
    ('mass uniform 1 2; mass uniform 3 4', r"names \['mass'\] are not allowed more than once"),
])
def test_bad_entries_are_refused(text, match):
    with pytest.raises(TunerError, match=match):
        TuningSettings(uncertainty=text)


def test_bad_set_options_are_refused():
    with pytest.raises(TunerError,
                       match="n_variants=12 is not allowed with variant_sampler='sobol'"):
        TuningSettings(uncertainty='mass uniform 18 180', n_variants=12, variant_sampler='sobol')
    with pytest.raises(TunerError, match='^variant_sampler='):
        TuningSettings(uncertainty='mass uniform 18 180', variant_sampler='grid')
    with pytest.raises(TunerError, match="not allowed with evaluator='graph'"):
        TuningSettings(uncertainty='mass uniform 18 180', evaluator='graph')
    with pytest.raises(TunerError, match='leakage_openings=.* is not allowed with leakage_opening'):
        make_batch_evaluator(TuningSettings(uncertainty='leakage_opening uniform 8e-5 2e-3',
                                            leakage_openings=(8e-5, 235e-5)))
    with pytest.raises(TunerError, match='not allowed with a file scenario'):
        variant_table(PlantParameters(), FileLike(), CONTROL_PERIOD, DURATION, (235e-5,),
                      UncertaintySet(('peak_load uniform 250 2000',)))


class FileLike:
    """Stands for a file scenario: anything that is not the parametric excavator cycle."""


@pytest.mark.parametrize('sampler, n', [('lhs', 16), ('sobol', 16), ('lhs', 5)])
def test_samples_are_reproducible_and_fill_the_ranges(sampler, n):
    uncertainty = UncertaintySet(('mass uniform 18 180', 'bulk_modulus loguniform 5e8 1.4e9'),
                                 n_variants=n, sampler=sampler, seed=3)
    values = uncertainty.sample()
    assert values.shape == (n, 2)
    np.testing.assert_array_equal(values, uncertainty.sample())
    assert not np.array_equal(values, UncertaintySet(uncertainty.parameters, n, sampler,
                                                     seed=4).sample())
    unit = np.column_stack([(values[:, 0] - 18.0) / 162.0,
                            np.log(values[:, 1] / 5e8) / math.log(1.4e9 / 5e8)])
    assert np.all((unit >= 0.0) & (unit < 1.0))
    # Space filling: each of the n equal strata of every range holds exactly one variant (Latin
    # hypercube by construction, a scrambled Sobol block of 2^m by its balance property).
    for column in unit.T:
        assert sorted(np.floor(column * n).astype(int)) == list(range(n))


def test_variant_table_rows_are_the_named_plants_and_scenarios():
    uncertainty = UncertaintySet(('friction_scale uniform 0.7 1.5', 'peak_load uniform 250 2000',
                                  'peak_load_time uniform 6 10'), n_variants=4)
    plant = PlantParameters()
    table = variant_table(plant, ExcavatorScenario(), CONTROL_PERIOD, DURATION,
                          (8e-5, 235e-5), uncertainty)
    # X0 outermost, then the sampled variants.
    assert table.n_variants == 8 and table.names[0] == 'leakage_opening'
    assert table.references.shape == (4, 2000) and table.profile_index.tolist() == [0, 1, 2, 3] * 2
    for j, record in enumerate(table.records()):
        scale = record['friction_scale']
        expected_plant = plant.replace(
            leakage_opening=record['leakage_opening'], static_friction=300.0 * scale,
            coulomb_friction=230.0 * scale, viscous_friction=70.0 * scale)
        np.testing.assert_array_equal(table.plant_vectors[j], expected_plant.to_vector())
        scenario = ExcavatorScenario(peak_load=record['peak_load'],
                                     peak_load_time=record['peak_load_time'])
        _, reference, load = sample(scenario, CONTROL_PERIOD, DURATION)
        np.testing.assert_array_equal(table.references[table.profile_index[j]], reference)
        np.testing.assert_array_equal(table.loads[table.profile_index[j]], load)
    assert table.digest() == variant_table(plant, ExcavatorScenario(), CONTROL_PERIOD, DURATION,
                                           (8e-5, 235e-5), uncertainty).digest()


def test_robust_evaluator_rows_equal_one_episode_each():
    settings = TuningSettings(duration=DURATION, uncertainty=ROBUST_SET, n_variants=16,
                              leakage_openings=(235e-5,), aggregate='cvar')
    evaluator = make_batch_evaluator(settings)
    table = evaluator.variants
    assert evaluator.episodes_per_particle == 16 and table.references.shape[0] == 16
    particles = np.array([[2000.0, 10.0, 0.5], [8000.0, 12.0, 1.0]])
    fitness = evaluator.evaluate(particles)
    assert evaluator.last_itae.shape == (2, 16)
    for i, gains in enumerate(particles):
        for j in (0, 7, 15):
            reference = table.references[table.profile_index[j]]
            itae, status = episode.run_episode_batch(
                table.plant_vectors[j:j + 1], [gains], reference, table.loads[
                    table.profile_index[j]], CONTROL_PERIOD)
            expected = itae[0] if status[0] == episode.STATUS_OK else math.inf
            assert evaluator.last_itae[i, j] == expected
    # cvar_level 0.9 over 16 variants: the mean of the ceil(1.6) = 2 worst.
    np.testing.assert_array_equal(fitness, np.sort(evaluator.last_itae, axis=1)[:, -2:].mean(1))


def test_cvar_between_mean_and_worst_and_inf_propagates():
    cost = np.array([[1.0, 2.0, 3.0, 10.0], [1.0, 1.0, 1.0, math.inf]])
    values = {aggregate: combine_fitness(cost, None, FitnessSettings(aggregate=aggregate,
                                                                     cvar_level=0.5))
              for aggregate in ('mean', 'cvar', 'worst')}
    np.testing.assert_array_equal(values['cvar'], [6.5, math.inf])
    assert values['mean'][0] < values['cvar'][0] < values['worst'][0]
    np.testing.assert_array_equal(
        combine_fitness(cost[:1], None, FitnessSettings(aggregate='cvar', cvar_level=0.0)),
        values['mean'][:1])
    with pytest.raises(TunerError, match='^cvar_level='):
        FitnessSettings(cvar_level=1.0)


def test_valve_fields_are_refused_on_a_valve_model_that_ignores_them():
    scenario = ExcavatorScenario()
    wide = UncertaintySet(('valve_natural_frequency loguniform 314 1257',), n_variants=2)
    with pytest.raises(TunerError, match="'valve_natural_frequency' is not allowed with "
                                         "valve_dynamics static"):
        variant_table(PlantParameters(), scenario, 1e-3, 0.1, (235e-5,), wide)
    table = variant_table(PlantParameters(valve_dynamics='second_order'), scenario, 1e-3, 0.1,
                          (235e-5,), wide)
    assert table.n_variants == 2
    lag = UncertaintySet(('valve_time_constant uniform 1e-3 3e-3',), n_variants=2)
    with pytest.raises(TunerError, match='only acts with valve_dynamics .first_order.'):
        variant_table(PlantParameters(valve_dynamics='second_order'), scenario, 1e-3, 0.1,
                      (235e-5,), lag)


def test_a_choice_entry_deals_the_values_of_a_text_field_out_to_the_variants():
    uncertainty = UncertaintySet((' valve_dynamics  choice static second_order',
                                  'valve_natural_frequency loguniform 314 1257'), n_variants=6)
    assert uncertainty.parameters[0].to_text() == 'valve_dynamics choice static second_order'
    table = variant_table(PlantParameters(), ExcavatorScenario(), 1e-3, 0.1, (235e-5,),
                          uncertainty)
    modes = table.plant_vectors[:, model.P_VALVE_MODE]
    assert sorted(modes) == [model.VALVE_STATIC] * 3 + [model.VALVE_SECOND_ORDER] * 3
    records = table.records()
    assert {r['valve_dynamics'] for r in records} == {'static', 'second_order'}
    for record, vector in zip(records, table.plant_vectors):
        assert vector[model.P_VALVE_NATURAL_FREQUENCY_SQUARED] == pytest.approx(
            record['valve_natural_frequency'] ** 2)
    settings = TuningSettings(uncertainty='valve_dynamics choice static second_order',
                              n_variants=2)
    assert settings.uncertainty == 'valve_dynamics choice static second_order'


@pytest.mark.parametrize('text, match', [
    ('valve_dynamics choice static', 'name two or more distinct values'),
    ('valve_dynamics choice static static', 'name two or more distinct values'),
    ('valve_dynamics choice static third_order', r"of \['static', 'first_order'"),
    ('valve_dynamics uniform 0 1', 'text fields'),
    ('mass choice 18 180', 'text fields'),
])
def test_bad_choice_entries_are_refused(text, match):
    with pytest.raises(TunerError, match=match):
        UncertainParameter.parse(text)


def test_nominal_plant_variants_come_first_at_each_leakage_opening():
    uncertainty = UncertaintySet(('valve_dynamics choice static second_order',
                                  'loop_delay uniform 1e-3 2e-3',
                                  'leakage_opening uniform 1e-4 2e-4'), n_variants=4)
    plant = PlantParameters()
    table = variant_table(plant, ExcavatorScenario(), 1e-3, 0.1, (8e-5, 3e-3), uncertainty,
                          include_nominal=True)
    assert table.n_variants == 6
    for row, x0 in enumerate((8e-5, 3e-3)):
        np.testing.assert_array_equal(table.plant_vectors[row],
                                      plant.replace(leakage_opening=x0).to_vector())
        assert table.records()[row] == {'valve_dynamics': 'static', 'loop_delay': 0.0,
                                        'leakage_opening': x0}
    assert np.all(table.values[2:, 1] >= 1e-3)
    with pytest.raises(TunerError, match='use one entry .the set samples X0., or '
                                         'include_nominal_plant'):
        variant_table(plant, ExcavatorScenario(), 1e-3, 0.1, (8e-5, 3e-3), uncertainty)
    with pytest.raises(TunerError, match="the nominal valve_dynamics 'static' is not one of"):
        variant_table(plant, ExcavatorScenario(), 1e-3, 0.1, (8e-5,), UncertaintySet(
            ('valve_dynamics choice first_order second_order',), n_variants=2),
            include_nominal=True)


def test_loop_delay_is_an_uncertain_quantity_of_the_plant():
    delays = UncertaintySet(('loop_delay uniform 0 2e-3',), n_variants=4, seed=1)
    table = variant_table(PlantParameters(), ExcavatorScenario(), 1e-3, 0.1, (235e-5,), delays)
    np.testing.assert_array_equal(table.plant_vectors[:, model.P_LOOP_DELAY],
                                  table.values[:, 1])
    assert 0.0 <= table.values[:, 1].min() < table.values[:, 1].max() <= 2e-3


def test_profile_rows_are_checked():
    _, reference, load = sample(load_scenario('excavator'), CONTROL_PERIOD, DURATION)
    pvecs = episode.plant_vectors(PlantParameters(), [235e-5])
    with pytest.raises(TunerError, match='profile_index'):
        episode.run_episode_batch(pvecs, [[2000.0, 10.0, 0.5]], reference[None], load[None],
                                  profile_index=[1])
    with pytest.raises(TunerError, match=r'use two arrays of the same shape \(n_profiles, N\)'):
        episode.run_episode_batch(pvecs, [[2000.0, 10.0, 0.5]], reference, load,
                                  profile_index=[0])
