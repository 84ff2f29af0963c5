"""ROS-free logic of the plant node: its settings and the lockstep episode."""
import math

import numpy as np
import pytest

from ehas_plant import model
from ehas_plant.errors import PlantError, check_number
from ehas_plant.node_support import LockstepEpisode, SimulationSettings, check_initial_position, \
    check_loop_delay
from ehas_plant.parameters import PlantParameters


@pytest.mark.parametrize('change, words', [
    ({'control_period': 1e-3 + 1e-13}, 'whole number of nanoseconds'),
    ({'n_substeps': 0}, 'n_substeps = 0'),
    ({'n_substeps': 2.0}, 'n_substeps = 2.0'),
    ({'episode_duration': 1e-4}, 'episode_duration'),
    ({'clock_decimation': 0}, 'clock_decimation'),
    ({'diagnostics_decimation': -1}, 'diagnostics_decimation'),
    ({'lockstep_timeout': math.inf}, 'lockstep_timeout = inf'),
    ({'state_retransmit_interval': 0.0}, 'state_retransmit_interval = 0.0 s'),
    ({'state_retransmit_interval': 'fast'}, "state_retransmit_interval = 'fast'"),
])
def test_invalid_simulation_settings_are_refused(change, words):
    with pytest.raises(PlantError) as info:
        SimulationSettings().replace(**change)
    assert words in str(info.value)


def test_initial_position_must_lie_in_the_stroke():
    check_initial_position(0.3, PlantParameters())
    with pytest.raises(PlantError, match='initial_position = 0.31 m'):
        check_initial_position(0.31, PlantParameters())


def test_lockstep_episode_uses_exactly_the_matching_command_and_load():
    settings = SimulationSettings(episode_duration=0.003)
    pvec = PlantParameters().to_vector()
    state = model.initial_state(pvec, 0.1)
    episode = LockstepEpisode(1, state, 5_000_000, settings, pvec)
    assert episode.stamp == 5_000_000 and episode.end_time_ns == 8_000_000
    episode.commands.put(5_000_000, 2.0)
    assert not episode.try_advance(pvec)
    assert episode.missing() == 'scenario/load stamped 5000000 ns (step 0)'
    episode.loads.put(6_000_000, 100.0)   # the next step's load, early
    episode.loads.put(5_000_000, 50.0)
    assert episode.try_advance(pvec) and episode.step == 1
    expected = model.initial_state(pvec, 0.1)
    model.advance(expected, pvec, 2.0, 50.0, settings.control_period, settings.n_substeps)
    np.testing.assert_array_equal(state, expected)
    assert not episode.try_advance(pvec)   # command of step 1 missing
    for k, stamp in ((1, 6_000_000), (2, 7_000_000)):
        episode.commands.put(stamp, -1.0)
        if k == 2:
            episode.loads.put(stamp, 0.0)
        assert episode.try_advance(pvec)
    assert episode.done and not episode.try_advance(pvec)


def test_lockstep_episode_drops_repeated_commands_and_refuses_conflicting_ones():
    settings = SimulationSettings(episode_duration=0.003)
    pvec = PlantParameters().to_vector()
    episode = LockstepEpisode(1, model.initial_state(pvec, 0.1), 0, settings, pvec)
    for stamp in (0, 1_000_000):
        episode.loads.put(stamp, 0.0)
    assert episode.put_command(0, 2.0) is None
    # The answer to a re-sent state while the step waits, then after it was applied.
    assert episode.put_command(0, 2.0) is None
    assert episode.try_advance(pvec) and episode.step == 1
    assert episode.put_command(0, 2.0) is None
    assert episode.repeated_commands == 2
    assert 'conflicts with the 2.0 V' in episode.put_command(0, 3.0)
    assert episode.put_command(1_000_000, -1.0) is None
    assert 'conflicts with the -1.0 V' in episode.put_command(1_000_000, 1.0)
    assert episode.try_advance(pvec) and episode.last_command == -1.0
    assert episode.repeats_applied_command(1_000_000, -1.0)
    assert not episode.repeats_applied_command(1_000_000, 0.0)
    assert not episode.repeats_applied_command(0, 2.0)
    assert 'stale' in episode.put_command(0, 7.0)   # older than the last applied stamp
    assert episode.repeated_commands == 2


@pytest.mark.parametrize('value', [True, 'one', math.nan, math.inf, None])
def test_check_number_refuses_what_is_not_a_finite_number(value):
    with pytest.raises(PlantError, match='is not allowed; use a finite number \\(s\\)'):
        check_number('timeout', value, 's')


def test_check_number_integers():
    assert check_number('steps', 3, '', integer=True) == 3
    with pytest.raises(PlantError, match='use an integer'):
        check_number('steps', 3.0, '', integer=True)


def test_lockstep_episode_holds_commands_back_by_the_loop_delay_of_its_reset():
    settings = SimulationSettings(episode_duration=0.006)
    pvec = PlantParameters(loop_delay=1.5e-3).to_vector()
    state = model.initial_state(pvec, 0.1)
    episode = LockstepEpisode(1, state, 0, settings, pvec)
    commands = [2.0, -1.0, 3.0, 0.5, 1.0, -2.0]
    expected = model.initial_state(pvec, 0.1)
    # 1.5 ms at 4 substeps of 0.25 ms: one whole period and two substeps of the next one.
    seen = [0.0, 0.0] + commands
    later = PlantParameters(loop_delay=0.0).to_vector()
    for k, command in enumerate(commands):
        stamp = k * settings.control_period_ns
        episode.commands.put(stamp, command)
        episode.loads.put(stamp, 10.0)
        # A change of the delay mid-episode applies from the next reset, not to this episode.
        assert episode.try_advance(later if k == 3 else pvec)
        model.advance_switching(expected, pvec, seen[k], 2, seen[k + 1], 10.0,
                                settings.control_period, settings.n_substeps)
        np.testing.assert_array_equal(state, expected)
        assert episode.applied_command == seen[k + 1]


def test_an_emulated_loop_delay_is_refused_in_realtime_mode():
    check_loop_delay('sim', PlantParameters(loop_delay=2e-3))
    check_loop_delay('realtime', PlantParameters())
    with pytest.raises(PlantError, match='loop_delay = 0.002 s is not allowed in realtime'):
        check_loop_delay('realtime', PlantParameters(loop_delay=2e-3))
