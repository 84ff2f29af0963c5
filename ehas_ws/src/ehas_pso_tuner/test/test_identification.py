"""Identification of closed-loop episodes (ROS-free): the accuracy goals of issue 22.

The recordings are the project's own closed-loop episodes (fuzzy PI controller with its default
gains, ``ehas_pso_tuner.episode.run_episode``) on the ``identification`` scenario, shortened to
6 s, against a plant far from Table 2 that the identifier is not told, and the reference
driver's first-order cylinder under the same loop. The identification core on the plant alone
(replay semantics of the plant node, identifiability of a field without effect, bad input) is
tested in ``ehas_plant/test/test_identification.py``.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from ehas_load_profile.identification import IdentificationScenario
from ehas_plant.identification import Experiment, identify, initial_state, simulate_recorded
from ehas_plant.parameters import FRICTION_FIELDS
from ehas_pso_tuner.uncertainty import UncertainParameter

# The recordings are shared with bench/identify_bench.py; pytest's importlib mode does not put
# this folder on the path.
sys.path.insert(0, str(Path(__file__).resolve().parent))
from identification_cases import (FRICTION, PERIOD, TABLE2, TRUE_PLANT,  # noqa: E402
                                  cylinder_experiment, plant_recording, relative_errors)

SCENARIO = IdentificationScenario(duration=6.0, step_hold_time=0.4, chirp_fade_time=0.3)


@pytest.fixture(scope='module')
def recording():
    return plant_recording(SCENARIO)


@pytest.fixture(scope='module')
def experiment(recording):
    return Experiment(PERIOD, recording.command, recording.load, recording.position,
                      name='sim plant')


@pytest.fixture(scope='module')
def identified(experiment):
    return identify(experiment)


def test_replay_with_the_recorded_plant_is_the_episode_bit_for_bit(recording):
    state = initial_state(TRUE_PLANT, recording.position[0])
    replay = simulate_recorded(TRUE_PLANT, PERIOD, recording.command, recording.load, state)
    np.testing.assert_array_equal(replay.position, recording.position)
    np.testing.assert_array_equal(replay.chamber1_pressure, recording.chamber1_pressure)
    np.testing.assert_array_equal(replay.load_pressure, recording.chamber1_pressure
                                  - recording.chamber2_pressure)
    # One substep less of loop delay is another replay: the delay acts on the recorded commands.
    early = simulate_recorded(TRUE_PLANT.replace(loop_delay=1e-3), PERIOD, recording.command,
                              recording.load, state)
    assert np.max(np.abs(early.position - recording.position)) > 1e-6


def test_identify_recovers_the_plant_from_the_position_alone(identified):
    errors = relative_errors(identified.estimates)
    assert abs(errors['leakage_opening']) <= 0.05
    assert abs(errors['bulk_modulus']) <= 0.10
    assert abs(errors['friction_scale']) <= 0.10
    assert abs(errors['loop_delay']) <= 0.5e-3
    assert identified.standard_errors['loop_delay'] == PERIOD / 4
    assert all(identified.identifiable.values()), identified.reasons
    assert identified.fit_percent['position'] > 99.9
    assert identified.converged and identified.n_starts == 4
    assert identified.function_evaluations > identified.iterations > 0
    correlation = identified.correlation
    assert correlation.shape == (4, 4) and np.all(np.diag(correlation) == 1.0)
    assert np.all(np.abs(correlation[:3, :3]) <= 1.0) and np.isnan(correlation[0, 3])


def test_parameter_file_and_uncertainty_set_are_what_the_plant_and_the_tuner_read(identified):
    parameters = identified.parameter_file()['/**']['ros__parameters']
    plant = TABLE2.replace(**parameters)
    assert plant.leakage_opening == identified.estimates['leakage_opening']
    for name in FRICTION_FIELDS:
        assert getattr(plant, name) == pytest.approx(getattr(TRUE_PLANT, name), rel=0.10)
    assert set(parameters) == {'leakage_opening', 'bulk_modulus', 'loop_delay', *FRICTION_FIELDS}
    entries = [UncertainParameter.parse(text) for text in identified.uncertainty_entries()]
    assert [entry.name for entry in entries] == list(identified.parameter_names)
    for entry in entries:
        estimate = 1.0 if entry.name == 'friction_scale' else identified.estimates[entry.name]
        error = identified.standard_errors[entry.name] / (
            identified.estimates[entry.name] if entry.name == 'friction_scale' else 1.0)
        assert entry.lower == pytest.approx(max(estimate - 2 * error, 0.0), rel=1e-9, abs=1e-15)
        assert entry.upper == pytest.approx(estimate + 2 * error, rel=1e-9)


def test_two_experiments_with_pressures_share_the_parameters(recording):
    other = plant_recording(IdentificationScenario(
        duration=2.0, step_positions=(0.05, 0.035, 0.06), step_hold_time=0.4,
        chirp_fade_time=0.2))
    experiments = [
        Experiment(PERIOD, recording.command, recording.load, recording.position,
                   chamber1_pressure=recording.chamber1_pressure,
                   chamber2_pressure=recording.chamber2_pressure, name='with pressures'),
        Experiment(PERIOD, other.command, other.load, other.position, name='position only')]
    result = identify(experiments, parameter_names=('leakage_opening', 'friction_scale'),
                      initial_parameters=TRUE_PLANT.replace(leakage_opening=8e-5,
                                                            **{n: getattr(TABLE2, n)
                                                               for n in FRICTION_FIELDS}),
                      n_starts=2)
    assert result.estimates['leakage_opening'] == pytest.approx(150e-5, rel=1e-3)
    assert result.estimates['friction_scale'] == pytest.approx(FRICTION, rel=1e-3)
    assert set(result.fit_percent) == {'position', 'chamber1_pressure', 'chamber2_pressure'}
    assert [set(fits) for fits in result.experiment_fit_percent] == [
        {'position', 'chamber1_pressure', 'chamber2_pressure'}, {'position'}]
    assert min(result.fit_percent.values()) > 99.0


def test_a_model_of_another_structure_is_a_poor_fit_not_a_confident_estimate(identified):
    result = identify(cylinder_experiment(SCENARIO), n_starts=2)
    assert result.fit_percent['position'] < identified.fit_percent['position'] - 5.0
    assert not any(result.identifiable.values()), result.reasons
    assert all('does not reproduce the measured motion' in reason
               for reason in result.reasons.values())
    assert result.residual_autocorrelation > 0.99
    assert result.uncertainty_entries() == ()
    assert result.parameter_file() == {'/**': {'ros__parameters': {}}}
