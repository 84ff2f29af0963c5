"""Identification core on the plant alone: replay semantics, identifiability, bad input.

The recording here is an open-loop valve square wave replayed through the plant (this package
may not use the controller or the scenarios); the closed-loop recordings of the identification
scenario, the accuracy goals and the first-order cylinder are tested in
``ehas_pso_tuner/test/test_identification.py``, where the episode is.
"""
import numpy as np
import pytest

from ehas_plant import model
from ehas_plant.errors import PlantError
from ehas_plant.identification import (Experiment, identifiable_names, identify, initial_state,
                                       simulate_recorded)
from ehas_plant.node_support import LockstepEpisode, SimulationSettings
from ehas_plant.parameters import FRICTION_FIELDS, PlantParameters
from ehas_plant.plant import Plant

PERIOD = 1e-3
PERIODS = 3000
START = 0.15
TABLE2 = PlantParameters()
#: Far from Table 2: X0 18.75 x, beta 0.6 x, friction 1.5 x, a 1.25 ms loop (one period and
#: one substep).
PLANT = TABLE2.replace(leakage_opening=150e-5, bulk_modulus=0.6e9, loop_delay=1.25e-3,
                       **{name: 1.5 * getattr(TABLE2, name) for name in FRICTION_FIELDS})


def square_wave():
    """Valve commands (V): +-1.5 V and +-3 V half periods of 0.25 s, zero mean, a few mm."""
    time = np.arange(PERIODS) * PERIOD
    amplitude = np.where(np.floor(time / 1.0) % 2 == 0, 1.5, 3.0)
    return amplitude * np.sign(np.sin(2 * np.pi * 2.0 * time + 1e-9))


@pytest.fixture(scope='module')
def recording():
    commands, loads = square_wave(), np.zeros(PERIODS)
    replay = simulate_recorded(PLANT, PERIOD, commands, loads, initial_state(PLANT, START))
    return commands, loads, replay


@pytest.fixture(scope='module')
def experiment(recording):
    commands, loads, replay = recording
    return Experiment(PERIOD, commands, loads, replay.position, name='square wave')


def test_replay_steps_as_the_plant_node_with_its_loop_delay(recording):
    commands, loads, replay = recording
    assert 0.0 < replay.position.min() < START < replay.position.max() < PLANT.stroke
    settings = SimulationSettings(control_period=PERIOD, episode_duration=PERIODS * PERIOD)
    pvec = PLANT.to_vector()
    episode = LockstepEpisode(1, model.initial_state(pvec, START), 0, settings, pvec)
    positions = []
    for k in range(PERIODS):
        positions.append(episode.state[model.POSITION])
        stamp = episode.stamp
        assert episode.put_command(stamp, commands[k]) is None
        episode.loads.put(stamp, loads[k])
        assert episode.try_advance(pvec)
    np.testing.assert_array_equal(replay.position, positions)
    # Without a delay the replay is the Plant wrapper's zero-order hold.
    ideal = PLANT.replace(loop_delay=0.0)
    plant = Plant(ideal)
    plant.reset(START)
    stepped = [plant.step(u)[model.POSITION] for u in commands[:-1]]
    undelayed = simulate_recorded(ideal, PERIOD, commands, loads, initial_state(ideal, START))
    np.testing.assert_array_equal(undelayed.position[1:], stepped)
    assert np.max(np.abs(undelayed.position - replay.position)) > 1e-5


def test_initial_state_takes_the_recorded_pressures_or_the_null_ones():
    null = 0.5 * (PLANT.supply_pressure + PLANT.return_pressure)
    state = initial_state(PLANT, START)
    assert state[model.CHAMBER1_PRESSURE] == state[model.CHAMBER2_PRESSURE] == null
    state = initial_state(PLANT, START, load_pressure=2e5)
    assert (state[model.CHAMBER1_PRESSURE], state[model.CHAMBER2_PRESSURE]) == (
        null + 1e5, null - 1e5)
    state = initial_state(PLANT, START, chamber1_pressure=4e6, chamber2_pressure=3e6,
                          load_pressure=2e5)
    assert (state[model.CHAMBER1_PRESSURE], state[model.CHAMBER2_PRESSURE]) == (4e6, 3e6)
    with pytest.raises(PlantError, match=r'position = 0.5 m is outside the stroke \[0, 0.3\]'):
        initial_state(PLANT, 0.5)


def test_a_parameter_without_effect_is_flagged_not_identifiable(experiment):
    # The piston never reaches an end stop, so their stiffness changes nothing.
    result = identify(experiment, parameter_names=('leakage_opening', 'end_stop_stiffness'),
                      initial_parameters=PLANT.replace(leakage_opening=8e-5), n_starts=2)
    assert result.identifiable == {'leakage_opening': True, 'end_stop_stiffness': False}
    assert 'not determined by the data' in result.reasons['end_stop_stiffness']
    assert result.standard_errors['end_stop_stiffness'] == np.inf
    assert np.isnan(result.correlation[0, 1])
    assert result.estimates['leakage_opening'] == pytest.approx(150e-5, rel=1e-6)
    entries = result.uncertainty_entries()
    assert len(entries) == 1 and entries[0].startswith('leakage_opening uniform ')
    file = result.parameter_file()['/**']['ros__parameters']
    assert 'end_stop_stiffness' not in file and file['leakage_opening'] == pytest.approx(150e-5)
    # Everything the fit held fixed and that differs from Table 2 is in the file too.
    assert file['loop_delay'] == 1.25e-3 and file['bulk_modulus'] == 0.6e9


def test_the_loop_delay_is_found_on_its_substep_grid(experiment):
    result = identify(experiment, parameter_names=('loop_delay',),
                      initial_parameters=PLANT.replace(loop_delay=0.0))
    assert result.estimates['loop_delay'] == pytest.approx(1.25e-3)
    assert result.standard_errors['loop_delay'] == PERIOD / model.DEFAULT_SUBSTEPS
    assert result.identifiable['loop_delay'], result.reasons
    delays = [delay for delay, _ in result.loop_delay_costs]
    assert delays == sorted(delays) and {1e-3, 1.5e-3} <= set(np.round(delays, 9))


@pytest.mark.parametrize('change, words', [
    (dict(loads=np.zeros(PERIODS - 1)), r'loads has 2999 samples and commands 3000; use arrays '
                                        r'of the same length'),
    (dict(commands=np.zeros(300), loads=np.zeros(300), position=np.zeros(300)),
     r'has 300 periods \(0.3 s\); identification needs at least 500 periods'),
    (dict(position=np.where(np.arange(PERIODS) == 3, np.nan, START)),
     r'position\[3\] = nan is not allowed; use finite samples'),
    (dict(chamber1_pressure=np.full(PERIODS, np.inf)), r'chamber1_pressure\[0\] = inf'),
    (dict(commands='volts'), "commands = 'volts' is not allowed; use an array of numbers"),
])
def test_bad_experiments_name_what_is_wrong_and_what_is_allowed(recording, change, words):
    commands, loads, replay = recording
    arrays = dict(commands=commands, loads=loads, position=replay.position)
    with pytest.raises(PlantError, match=words):
        Experiment(PERIOD, **{**arrays, **change})


@pytest.mark.parametrize('commands, words', [
    (np.full(PERIODS, -10.0), r'saturated at \+-10 V \(max_command_voltage\) throughout'),
    (np.full(PERIODS, 0.5), r'constant \(0.5 V\) throughout: no excitation'),
])
def test_commands_without_excitation_are_refused(recording, commands, words):
    _, loads, replay = recording
    with pytest.raises(PlantError, match=words):
        identify(Experiment(PERIOD, commands, loads, replay.position))


def test_bad_names_bounds_and_a_fit_that_does_not_converge_are_refused(experiment):
    with pytest.raises(PlantError, match=r"\['leak'\] are not allowed; name one or more of "
                                         r"\['supply_pressure'.*'friction_scale'\]"):
        identify(experiment, parameter_names=('leak',))
    assert 'integrator' not in identifiable_names() and 'mass' in identifiable_names()
    with pytest.raises(PlantError, match=r"friction_scale and \['static_friction'\] are not "
                                         r"allowed together"):
        identify(experiment, parameter_names=('friction_scale', 'static_friction'))
    with pytest.raises(PlantError, match=r"bounds for \['mass'\] are not allowed"):
        identify(experiment, parameter_names=('leakage_opening',), bounds={'mass': (1, 2)})
    with pytest.raises(PlantError, match=r"bounds\['leakage_opening'\] = \(0.001, 0.002\) is "
                                         r"not allowed.*contain the initial value 8e-05"):
        identify(experiment, parameter_names=('leakage_opening',),
                 bounds={'leakage_opening': (1e-3, 2e-3)})
    with pytest.raises(PlantError, match=r'the fit did not converge within max_evaluations = 1 '
                                         r'.*nothing is reported'):
        identify(experiment, parameter_names=('leakage_opening', 'bulk_modulus'), n_starts=1,
                 max_evaluations=1)


def jittered_ticks(seed=1):
    """Tick durations (s) and substeps as the realtime plant node's timer makes them: late by up
    to 0.6 periods, early by up to 0.3, one in 20 a missed period or more (its
    ``ceil(n elapsed / T)`` substeps)."""
    rng = np.random.default_rng(seed)
    durations = PERIOD * (1.0 + rng.uniform(-0.3, 0.6, PERIODS))
    durations[rng.random(PERIODS) < 0.05] *= 4.0
    substeps = np.maximum(1, np.ceil(model.DEFAULT_SUBSTEPS * durations / PERIOD - 1e-9))
    return durations, substeps.astype(int)


def substep_reference(parameters, commands, loads, durations, substeps):
    """Positions of the rule of the tick replay stated per substep: each substep of interval k
    sees the command of the interval that holds its midpoint moved back by the loop delay."""
    pvec = parameters.to_vector()
    starts = np.concatenate(([0.0], np.cumsum(durations)))
    state, positions = initial_state(parameters, START), []
    for k in range(commands.size):
        positions.append(state[model.POSITION])
        step = durations[k] / substeps[k]
        for j in range(substeps[k]):
            seen = starts[k] + (j + 0.5) * step - parameters.loop_delay
            source = np.searchsorted(starts[:k + 1], seen, side='right') - 1
            model.advance(state, pvec, commands[source] if source >= 0 else 0.0, loads[k],
                          step, 1)
    return np.array(positions)


def test_the_replay_on_ticks_steps_as_the_realtime_plant_node(recording):
    commands, loads, replay = recording
    # Uniform ticks of T in n substeps are the grid, bit for bit, with the 1.25 ms delay too.
    uniform = simulate_recorded(PLANT, PERIOD, commands, loads, initial_state(PLANT, START),
                                tick_durations=np.full(PERIODS, PERIOD),
                                tick_substeps=np.full(PERIODS, model.DEFAULT_SUBSTEPS))
    np.testing.assert_array_equal(uniform.position, replay.position)
    np.testing.assert_array_equal(uniform.load_pressure, replay.load_pressure)
    # Without a delay each interval is the realtime node's tick: model.advance of the elapsed
    # time with the command held, bit for bit.
    durations, substeps = jittered_ticks()
    ideal = PLANT.replace(loop_delay=0.0)
    ticks = simulate_recorded(ideal, PERIOD, commands, loads, initial_state(ideal, START),
                              tick_durations=durations, tick_substeps=substeps)
    state, stepped = initial_state(ideal, START), []
    for k in range(PERIODS):
        stepped.append(state[model.POSITION])
        model.advance(state, ideal.to_vector(), commands[k], loads[k], durations[k],
                      substeps[k])
    np.testing.assert_array_equal(ticks.position, stepped)
    np.testing.assert_allclose(ticks.time[1:], np.cumsum(durations[:-1]))
    assert np.max(np.abs(ticks.position - replay.position)) > 1e-4
    # A delay on irregular ticks, also over ticks shorter than it (three commands in one).
    short = np.where(np.arange(PERIODS) % 5 < 4, 0.25 * PERIOD, 2.0 * PERIOD)
    for delay, (durations, substeps) in ((1.25e-3, jittered_ticks(2)), (3e-3, jittered_ticks(3)),
                                         (0.5e-3, (short, np.where(short < PERIOD, 1, 8)))):
        delayed = PLANT.replace(loop_delay=delay)
        np.testing.assert_allclose(
            simulate_recorded(delayed, PERIOD, commands, loads, initial_state(delayed, START),
                              tick_durations=durations, tick_substeps=substeps).position,
            substep_reference(delayed, commands, loads, durations, substeps),
            rtol=0.0, atol=1e-15)


def test_a_realtime_plant_is_identified_exactly_on_its_ticks(recording):
    commands, loads, _ = recording
    durations, substeps = jittered_ticks()
    ideal = PLANT.replace(loop_delay=0.0)
    measured = simulate_recorded(ideal, PERIOD, commands, loads, initial_state(ideal, START),
                                 tick_durations=durations, tick_substeps=substeps)
    names = ('leakage_opening', 'bulk_modulus', 'friction_scale')
    on_ticks = identify(Experiment(PERIOD, commands, loads, measured.position,
                                   tick_durations=durations, tick_substeps=substeps),
                        parameter_names=names, initial_parameters=TABLE2, n_starts=2)
    truth = {'leakage_opening': 150e-5, 'bulk_modulus': 0.6e9, 'friction_scale': 1.5}
    for name in names:
        assert on_ticks.estimates[name] == pytest.approx(truth[name], rel=1e-6), name
    assert on_ticks.fit_percent['position'] > 99.999
    np.testing.assert_allclose(on_ticks.simulated[0].time[1:], np.cumsum(durations[:-1]))


@pytest.mark.parametrize('change, words', [
    (dict(tick_durations=np.full(PERIODS, PERIOD)),
     r'tick_durations and tick_substeps are given together or not at all'),
    (dict(tick_durations=np.zeros(PERIODS), tick_substeps=np.ones(PERIODS)),
     r'tick 0 integrates 0.0 s in 1.0 substeps; use durations > 0 s and whole substep counts'),
    (dict(tick_durations=np.full(PERIODS, PERIOD), tick_substeps=np.full(PERIODS, 1.5)),
     r'tick 0 integrates 0.001 s in 1.5 substeps'),
    (dict(tick_durations=np.full(PERIODS - 1, PERIOD), tick_substeps=np.ones(PERIODS - 1)),
     r'tick_durations has 2999 samples and commands 3000'),
])
def test_bad_ticks_name_what_is_wrong_and_what_is_allowed(recording, change, words):
    commands, loads, replay = recording
    with pytest.raises(PlantError, match=words):
        Experiment(PERIOD, commands, loads, replay.position, **change)
