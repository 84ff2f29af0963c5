"""Tests of the ROS-free closed-loop episode (scenario -> fuzzy PI -> plant) and its batch."""
import math

import numpy as np
import pytest

from ehas_fuzzy_controller.control_law import FuzzyPIGains, fuzzy_pi_step
from ehas_fuzzy_controller.fis import LITERAL_RULES
from ehas_load_profile.scenario import ExcavatorScenario, sample
from ehas_plant import model
from ehas_plant.loop_delay import loop_delay_split
from ehas_plant.errors import PlantError
from ehas_plant.parameters import PlantParameters
from ehas_log import analysis
from ehas_pso_tuner import episode
from ehas_pso_tuner.errors import TunerError

PERIOD = 1e-3
SCENARIO = ExcavatorScenario()
#: Long enough for the reference to move (it rests for the first second).
MOVING = 1.5
#: Integral-dominated gains, the ITAE optimum at X0 = 8e-5 m of the coarse grid in
#: docs/results.md; they chatter at large X0 (the paper's phenomenon).
AGGRESSIVE = FuzzyPIGains(error_gain=1e4, error_rate_gain=1.0, output_gain=1.0)
#: Closed-loop bounds at X0 = 8e-5 m with DEFAULT_GAINS (figures in docs/results.md).
ITAE_8E5 = 1.3762e-4          # m s^2, asserted to 1 %
OVERSHOOT_BOUND = 0.1e-6      # m (measured 0.044 um past 0.15 m while the load falls)
STEADY_STATE_BOUND = 0.1e-6   # m (measured 0.046 um)
MAX_ERROR_BOUND = 5e-6        # m (measured 1.85 um, during the retraction)


def gains_row(gains):
    return [gains.error_gain, gains.error_rate_gain, gains.output_gain]


def test_batch_equals_single_episodes_bit_for_bit():
    duration = 4.0
    error_limit = 2e-3
    weak = FuzzyPIGains(error_gain=10.0, error_rate_gain=0.0, output_gain=0.01)
    cases = [(PlantParameters(), episode.DEFAULT_GAINS),
             (PlantParameters(leakage_opening=235e-5), AGGRESSIVE),
             (PlantParameters(valve_dynamics='second_order'), episode.DEFAULT_GAINS),
             (PlantParameters(), weak)]
    singles = [episode.run_episode(p, g, SCENARIO, duration, error_limit=error_limit)
               for p, g in cases]
    _, reference, load = sample(SCENARIO, PERIOD, duration)
    itae, status, variation = episode.run_episode_batch(
        [p.to_vector() for p, _ in cases], [gains_row(g) for _, g in cases], reference, load,
        error_limit=error_limit, return_total_variation=True)
    assert [s.status for s in singles] == ['ok', 'ok', 'ok', 'error_limit']
    assert list(status) == [episode.STATUS_OK] * 3 + [episode.STATUS_ERROR_LIMIT]
    # Exact equality on purpose: the node graph and the tuner rely on one definition.
    assert list(itae) == [s.itae for s in singles]
    assert list(variation) == [s.total_variation for s in singles]



def test_the_episode_kernels_compile_once_whatever_the_arrays_flags():
    # Read-only and writeable arrays are distinct numba types: each would be one more
    # compilation of the inlined lane kernel (tens of seconds each in a fresh clone).
    writeable_rules = np.array(LITERAL_RULES)
    _, reference, load = sample(SCENARIO, PERIOD, 0.02)
    reference.setflags(write=False)
    rows = [PlantParameters().to_vector()] * 2
    for rules in (LITERAL_RULES, writeable_rules):
        episode.run_episode(PlantParameters(), episode.DEFAULT_GAINS, SCENARIO, 0.02, rules=rules)
        for bound in (math.inf, np.full(2, math.inf)):
            episode.run_episode_batch(rows, [gains_row(episode.DEFAULT_GAINS)] * 2, reference,
                                      load, rules=rules, cost_bound=bound)
    assert len(episode._lane_kernel.signatures) == 1, episode._lane_kernel.signatures
    assert len(episode._batch_kernel.signatures) == 1, episode._batch_kernel.signatures


@pytest.mark.parametrize('n_rows', [1, 2, 3, 7, 13, 25])
def test_rows_sharing_lanes_equal_single_episodes_bit_for_bit(n_rows):
    # Rows of one plant run in lanes: 7 rows pad one vector with a copy of lane 0, 13 and 25
    # rows split into several tasks; rows that abort at different steps leave the lanes while
    # the others go on (the weak gains reach the error limit, the strong ones the stroke).
    duration = 3.0
    error_limit = 2e-3
    plant = PlantParameters(loop_delay=1.25e-3)
    rng = np.random.default_rng(n_rows)
    rows = np.array(gains_row(episode.DEFAULT_GAINS)) * 3.0 ** rng.uniform(-1.0, 1.0, (n_rows, 3))
    rows[::5] = [10.0, 0.0, 0.01]
    rows[3::6] = [2e5, 100.0, 8.0]
    _, reference, load = sample(SCENARIO, PERIOD, duration)
    itae, status, variation, steps = episode.run_episode_batch(
        np.tile(plant.to_vector(), (n_rows, 1)), rows, reference, load, error_limit=error_limit,
        return_total_variation=True, return_steps=True)
    for b, row in enumerate(rows):
        single = episode.run_episode(plant, FuzzyPIGains(*row), SCENARIO, duration,
                                     error_limit=error_limit)
        assert (itae[b], variation[b], steps[b]) == (single.itae, single.total_variation,
                                                     single.steps)
        assert episode.STATUS_NAMES[status[b]] == single.status

def test_episode_is_the_documented_step_order_of_the_public_kernels():
    # Spelled out in Python with the plant and controller kernels as their modules export them;
    # also catches an episode kernel left stale in the numba cache after those modules changed.
    plant = PlantParameters(leakage_opening=235e-5)
    gains = episode.DEFAULT_GAINS
    result = episode.run_episode(plant, gains, SCENARIO, 2.0)
    _, reference, load = sample(SCENARIO, PERIOD, 2.0)
    pvec = plant.to_vector()
    state = model.initial_state(pvec, reference[0])
    previous_error, previous_command, itae = None, 0.0, 0.0
    for k in range(reference.size):
        error = reference[k] - state[model.POSITION]
        command = fuzzy_pi_step(error, error if k == 0 else previous_error, previous_command,
                                gains.error_gain, gains.error_rate_gain, gains.output_gain,
                                gains.output_limit, PERIOD, LITERAL_RULES)
        assert result.position[k] == state[model.POSITION] and result.command[k] == command
        itae += (k * PERIOD) * abs(error) * PERIOD
        model.advance(state, pvec, command, load[k], PERIOD, model.DEFAULT_SUBSTEPS)
        previous_error, previous_command = error, command
    assert result.itae == itae


@pytest.mark.parametrize('loop_delay, whole, delayed_substeps', [
    (1e-3, 1, 0), (2e-3, 2, 0), (0.375e-3, 0, 3), (1.25e-3, 1, 2), (1.3e-3, 1, 2)])
def test_loop_delay_gives_the_valve_the_command_that_has_arrived(loop_delay, whole,
                                                                  delayed_substeps):
    # Reference loop written out: the valve sees u_{k-q-1} over the first m of 8 substeps and
    # u_{k-q} over the rest (1.3 ms rounds to 1.25 ms at 8 substeps per 1 ms).
    plant = PlantParameters(leakage_opening=235e-5, integrator='euler', loop_delay=loop_delay)
    gains = episode.DEFAULT_GAINS
    result = episode.run_episode(plant, gains, SCENARIO, MOVING, n_substeps=8)
    _, reference, load = sample(SCENARIO, PERIOD, MOVING)
    pvec = plant.to_vector()
    assert loop_delay_split(pvec, PERIOD, 8) == (whole, delayed_substeps)
    state = model.initial_state(pvec, reference[0])
    previous_error, commands = None, [0.0] * (whole + 1) + [0.0]
    for k in range(reference.size):
        error = reference[k] - state[model.POSITION]
        command = fuzzy_pi_step(error, error if k == 0 else previous_error, commands[-1],
                                gains.error_gain, gains.error_rate_gain, gains.output_gain,
                                gains.output_limit, PERIOD, LITERAL_RULES)
        assert result.position[k] == state[model.POSITION] and result.command[k] == command
        commands.append(command)
        h = PERIOD / 8
        for substep in range(8):
            seen = commands[-2 - whole] if substep < delayed_substeps else commands[-1 - whole]
            state += h * model.derivative(0.0, state, pvec, seen, load[k])
        previous_error = error
    assert result.status == 'ok' and np.ptp(result.command) > 0.1
    itae, _ = episode.run_episode_batch([pvec], [gains_row(gains)], reference, load,
                                        n_substeps=8)
    assert itae[0] == result.itae


def test_zero_loop_delay_is_the_ideal_loop_bit_for_bit():
    plant = PlantParameters(leakage_opening=235e-5)
    ideal = episode.run_episode(plant, episode.DEFAULT_GAINS, SCENARIO, MOVING)
    pvec = plant.to_vector()
    _, reference, load = sample(SCENARIO, PERIOD, MOVING)
    state = model.initial_state(pvec, reference[0])
    for k in range(reference.size):
        assert ideal.position[k] == state[model.POSITION]
        model.advance(state, pvec, ideal.command[k], load[k], PERIOD, model.DEFAULT_SUBSTEPS)
    delayed = episode.run_episode(plant.replace(loop_delay=1e-3), episode.DEFAULT_GAINS,
                                  SCENARIO, MOVING)
    assert delayed.itae != ideal.itae
    with pytest.raises(PlantError, match='loop_delay'):
        plant.replace(loop_delay=-1e-3)


def test_itae_and_variation_are_the_rectangle_sums_of_the_trace():
    result = episode.run_episode(PlantParameters(), episode.DEFAULT_GAINS, SCENARIO, 3.0)
    assert result.steps == 3000 and result.status == 'ok'
    np.testing.assert_array_equal(result.time, np.arange(3000) * PERIOD)
    np.testing.assert_array_equal(result.error, result.reference - result.position)
    rectangle = np.sum(result.time * np.abs(result.error) * PERIOD)
    assert result.itae == pytest.approx(rectangle, rel=1e-12)
    variation = np.sum(np.abs(np.diff(result.command, prepend=0.0)))
    assert result.total_variation == pytest.approx(variation, rel=1e-12)
    # Starts at rest at r_0 in null-pressure equilibrium.
    assert result.position[0] == result.reference[0] and result.velocity[0] == 0.0
    assert result.chamber1_pressure[0] == result.chamber2_pressure[0] == 3.5e6


def test_divergence_and_limits_give_inf_and_the_batch_goes_on():
    _, reference, load = sample(SCENARIO, PERIOD, 3.0)
    good = PlantParameters().to_vector()
    poisoned = good.copy()
    poisoned[model.P_INVERSE_MASS] = math.nan
    rows = [gains_row(episode.DEFAULT_GAINS)] * 2
    itae, status = episode.run_episode_batch([poisoned, good], rows, reference, load)
    assert status[0] == episode.STATUS_DIVERGED and itae[0] == math.inf
    assert status[1] == episode.STATUS_OK and math.isfinite(itae[1])
    # A 0.1 kg piston has a hydraulic eigenvalue near 2e4 rad/s: one RK4 step per 1 ms blows up.
    stiff = PlantParameters(mass=0.1).to_vector()
    itae, status = episode.run_episode_batch([stiff], rows[:1], reference, load, n_substeps=1)
    assert status[0] in (episode.STATUS_DIVERGED, episode.STATUS_STROKE_LIMIT)
    assert itae[0] == math.inf
    itae, status = episode.run_episode_batch([good], rows[:1], reference, load,
                                             max_position=0.055)
    assert status[0] == episode.STATUS_STROKE_LIMIT and itae[0] == math.inf


def test_aborted_single_episode_keeps_the_steps_it_ran():
    result = episode.run_episode(PlantParameters(), episode.DEFAULT_GAINS, SCENARIO, 3.0,
                                 max_position=0.055)
    assert result.status == 'stroke_limit' and result.itae == math.inf
    assert 0 < result.steps < 3000
    assert result.position[result.steps - 1] > 0.055
    assert np.all(np.isnan(result.position[result.steps:]))
    assert not np.any(np.isnan(result.position[:result.steps]))


def test_closed_loop_at_x0_8e5_tracks_without_overshoot_or_steady_state_error():
    result = episode.run_episode(PlantParameters(leakage_opening=8e-5), episode.DEFAULT_GAINS,
                                 SCENARIO)
    assert result.status == 'ok' and result.steps == 20000
    assert result.itae == pytest.approx(ITAE_8E5, rel=1e-2)
    metrics = analysis.metrics(result.time, result.reference, result.position, result.command)
    assert metrics['overshoot'] <= OVERSHOOT_BOUND
    assert metrics['steady_state_error'] <= STEADY_STATE_BOUND
    assert metrics['max_error'] <= MAX_ERROR_BOUND
    assert metrics['chattering'] == []
    assert np.max(np.abs(result.command)) < episode.DEFAULT_GAINS.output_limit


def test_large_leakage_openings_default_gains_smooth_aggressive_gains_chatter():
    for opening in (229e-5, 235e-5):
        plant = PlantParameters(leakage_opening=opening)
        calm = episode.run_episode(plant, episode.DEFAULT_GAINS, SCENARIO)
        calm_metrics = analysis.metrics(calm.time, calm.reference, calm.position, calm.command)
        assert calm.status == 'ok' and calm_metrics['chattering'] == []
        assert calm_metrics['max_error'] < 20e-6
        wild = episode.run_episode(plant, AGGRESSIVE, SCENARIO)
        wild_metrics = analysis.metrics(wild.time, wild.reference, wild.position, wild.command)
        assert wild_metrics['chattering_time'] > 10.0
        assert wild.total_variation > 100 * calm.total_variation


def test_plant_vectors_rows_per_leakage_opening():
    rows = episode.plant_vectors(PlantParameters(), [8e-5, 235e-5])
    assert rows.shape == (2, model.N_PARAMS)
    assert list(rows[:, model.P_LEAKAGE_OPENING]) == [8e-5, 235e-5]
    np.testing.assert_array_equal(rows[0], PlantParameters().to_vector())
    with pytest.raises(TunerError, match='leakage_openings'):
        episode.plant_vectors(PlantParameters(), [])
    with pytest.raises(ValueError, match='leakage_opening'):
        episode.plant_vectors(PlantParameters(), [-1e-5])


@pytest.mark.parametrize('kwargs, words', [
    (dict(plant_pvecs=np.zeros((2, 3))), 'plant_pvecs shape'),
    (dict(gains=[[1.0, 1.0]]), 'gains shape'),
    (dict(gains=[[math.nan, 1.0, 1.0]]), 'gains shape'),
    (dict(reference=[0.05, math.inf]), r'reference\[1\]=inf'),
    (dict(load=[0.0]), 'load shape'),
    (dict(control_period=0.0), 'control_period=0.0'),
    (dict(n_substeps=0), 'n_substeps=0'),
    (dict(output_limit=-1.0), 'output_limit=-1.0'),
    (dict(error_limit=0.0), 'error_limit=0.0'),
    (dict(max_position=-1.0), 'max_position=-1.0'),
])
def test_batch_rejects_bad_arguments(kwargs, words):
    arguments = dict(plant_pvecs=[PlantParameters().to_vector()],
                     gains=[gains_row(episode.DEFAULT_GAINS)], reference=[0.05, 0.05],
                     load=[0.0, 0.0])
    arguments.update(kwargs)
    with pytest.raises(TunerError, match=words):
        episode.run_episode_batch(**arguments)


def test_run_episode_rejects_bad_arguments():
    plant, gains = PlantParameters(), episode.DEFAULT_GAINS
    with pytest.raises(TunerError, match='plant_params'):
        episode.run_episode(plant.to_vector(), gains, SCENARIO)
    with pytest.raises(TunerError, match='gains'):
        episode.run_episode(plant, (2000.0, 10.0, 0.5), SCENARIO)
    with pytest.raises(TunerError, match="control_period=0.002 is not allowed: use the gains'"):
        episode.run_episode(plant, gains, SCENARIO, control_period=2e-3)
    with pytest.raises(ValueError, match='rules'):
        episode.run_episode(plant, gains, SCENARIO, 1.0, rules=np.zeros((6, 7), dtype=int))


def test_itae_on_grid_sums_like_the_episode_kernel():
    result = episode.run_episode(PlantParameters(), episode.DEFAULT_GAINS, SCENARIO, 2.0)
    assert result.status == 'ok' and result.itae > 0.0
    assert episode.itae_on_grid(result.reference, result.position, 1e-3) == result.itae
