"""ROS-free logic of the node graph: controller safety, lockstep buffers, plant node settings,
node configurations."""
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ehas_fuzzy_controller import fis
from ehas_fuzzy_controller.control_law import DEFAULT_GAINS, fuzzy_pi_step
from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_fuzzy_controller.node_support import PeriodMonitor
from ehas_fuzzy_controller.safety import ControllerSettings, FeedbackWatchdog, SafeFuzzyPI
from ehas_load_profile.graph_support import StampBuffer, joint_value
from ehas_plant import model
from ehas_plant.errors import PlantError
from ehas_plant.node_support import LockstepEpisode, SimulationSettings, check_initial_position
from ehas_plant.parameters import PlantParameters

SOURCE = Path(__file__).resolve().parents[2]
CONFIGS = sorted(SOURCE.glob('*/config/*.yaml'))
SETTINGS = ControllerSettings(error_gain=20.0, error_rate_gain=0.5, output_gain=2.0)


def reference_law(errors, settings):
    """Commands of the bare kernel with the episode's first-step convention."""
    commands, previous_error, previous_command = [], errors[0], 0.0
    for error in errors:
        g = settings.gains
        previous_command = fuzzy_pi_step(error, previous_error, previous_command, g.error_gain,
                                         g.error_rate_gain, g.output_gain, g.output_limit,
                                         g.control_period, settings.rules)
        previous_error = error
        commands.append(previous_command)
    return commands


def test_safe_law_equals_kernel_in_normal_operation():
    law = SafeFuzzyPI(SETTINGS)
    positions = [0.05, 0.051, 0.053, 0.056]
    commands = [law.step(0.1, y)[0] for y in positions]
    assert commands == reference_law([0.1 - y for y in positions], SETTINGS)


@pytest.mark.parametrize('position, words', [
    (math.nan, 'not finite'), (math.inf, 'not finite'),
    (-0.0051, 'outside the stroke limits'), (0.3051, 'outside the stroke limits')])
def test_bad_feedback_gives_zero_volts_and_a_reason(position, words):
    law = SafeFuzzyPI(SETTINGS)
    law.step(0.2, 0.05)
    command, error, fault = law.step(0.2, position)
    assert command == 0.0 and math.isnan(error) and words in fault


def test_feedback_within_tolerance_is_accepted():
    law = SafeFuzzyPI(SETTINGS)
    assert law.step(0.1, -0.004)[2] is None
    assert law.step(0.1, 0.3049)[2] is None


def test_reference_is_clamped_to_the_stroke():
    law = SafeFuzzyPI(SETTINGS)
    _, error, _ = law.step(0.5, 0.25)
    assert error == pytest.approx(0.3 - 0.25)
    _, error, _ = law.step(-1.0, 0.25)
    assert error == pytest.approx(0.0 - 0.25)


def test_non_finite_reference_is_a_fault():
    assert SafeFuzzyPI(SETTINGS).step(math.nan, 0.1)[2] == 'reference nan m is not finite'


def test_recovery_after_a_fault_is_bumpless():
    law = SafeFuzzyPI(SETTINGS)
    for y in (0.05, 0.06, 0.07):
        law.step(0.2, y)
    assert law.hold() == 0.0
    resumed = law.step(0.2, 0.08)[0]
    fresh = SafeFuzzyPI(SETTINGS).step(0.2, 0.08)[0]
    assert resumed == fresh
    # Restarting from 0 V: one increment at most, not the pre-fault command.
    assert abs(resumed) <= SETTINGS.output_gain


def test_command_is_saturated():
    settings = SETTINGS.replace(output_gain=50.0, output_limit=1.5)
    law = SafeFuzzyPI(settings)
    commands = [law.step(0.3, 0.0)[0] for _ in range(5)]
    assert max(commands) == 1.5


def test_settings_change_applies_at_the_next_step():
    law = SafeFuzzyPI(SETTINGS)
    law.step(0.1, 0.05)
    law.settings = SETTINGS.replace(output_gain=4.0)
    expected = SafeFuzzyPI(SETTINGS.replace(output_gain=4.0))
    expected._previous_error = law._previous_error
    expected._previous_command = law._previous_command
    expected._first_step = False
    assert law.step(0.1, 0.052)[0] == expected.step(0.1, 0.052)[0]


@pytest.mark.parametrize('change, words', [
    ({'error_gain': 0.0}, 'error_gain'),
    ({'output_limit': -1.0}, 'output_limit'),
    ({'control_rate': 0.0}, 'control_rate'),
    ({'rule_table': 'table1'}, "rule_table = 'table1'"),
    ({'max_position': -0.1}, 'max_position = -0.1 m'),
    ({'position_tolerance': -1e-3}, 'position_tolerance'),
    ({'feedback_timeout': math.nan}, 'feedback_timeout = nan'),
    ({'error_rate_gain': 'high'}, "error_rate_gain = 'high'"),
    ({'kp': 1.0}, "unknown controller setting(s) ['kp']"),
])
def test_invalid_controller_settings_are_refused_with_their_name(change, words):
    with pytest.raises(FuzzyControllerError, match=None) as info:
        SETTINGS.replace(**change)
    assert words in str(info.value)


def test_rule_tables_by_name():
    assert ControllerSettings(rule_table='odd_symmetric').rules is fis.ODD_SYMMETRIC_RULES
    assert ControllerSettings().rules is fis.LITERAL_RULES
    assert sorted(fis.RULE_TABLES) == ['literal', 'odd_symmetric']


def _config(path):
    return yaml.safe_load(path.read_text())['/**']['ros__parameters']


def test_controller_defaults_and_config_are_the_project_default_gains():
    config = _config(SOURCE / 'ehas_fuzzy_controller' / 'config' / 'fuzzy_controller_node.yaml')
    defaults = ControllerSettings()
    for name in ('error_gain', 'error_rate_gain', 'output_gain', 'output_limit'):
        assert config[name] == getattr(DEFAULT_GAINS, name) == getattr(defaults, name), name
    assert config['control_rate'] == defaults.control_rate == 1.0 / DEFAULT_GAINS.control_period


@pytest.mark.parametrize('path', CONFIGS, ids=lambda path: path.name)
def test_config_numbers_are_numbers_for_yaml_1_1(path):
    # PyYAML (YAML 1.1) reads 2e-14 as a string; rcl's parser reads it as a double.
    for name, value in _config(path).items():
        for item in value if isinstance(value, list) else [value]:
            if isinstance(item, str):
                with pytest.raises(ValueError):
                    float(item)


def test_watchdog():
    watchdog = FeedbackWatchdog()
    assert watchdog.expired(0.0, 0.05) and watchdog.silence(1.0) == math.inf
    watchdog.feed(10.0)
    assert not watchdog.expired(10.04, 0.05)
    assert watchdog.expired(10.0501, 0.05)
    watchdog.reset()
    assert watchdog.expired(10.0, 0.05)


def test_stamp_buffer_serves_each_stamp_once():
    buffer = StampBuffer()
    assert buffer.put(2000, 'b') is None and buffer.put(1000, 'a') is None
    assert 'duplicate' in buffer.put(1000, 'x')
    assert buffer.oldest() == 1000
    assert buffer.take(1500) is None
    assert buffer.take(1000) == 'a' and buffer.take(1000) is None
    assert 'stale' in buffer.put(1000, 'again') and 'stale' in buffer.put(500, 'old')
    assert buffer.take(2000) == 'b' and len(buffer) == 0
    buffer.clear()
    assert buffer.put(500, 'after reset') is None


def test_stamp_buffer_prunes_samples_older_than_the_served_one():
    buffer = StampBuffer(capacity=3)
    for stamp in (1, 2, 3, 10, 11):
        buffer.put(stamp, stamp)
    assert buffer.take(10) == 10
    assert len(buffer) == 1 and buffer.oldest() == 11


def test_joint_value():
    assert joint_value(['piston'], [0.1], 'piston') == 0.1
    assert joint_value(['rod', 'piston'], [1.0, 0.2], 'piston') == 0.2
    assert math.isnan(joint_value(['rod'], [1.0], 'piston'))
    assert math.isnan(joint_value(['piston'], [], 'piston'))


def test_period_monitor_counts_missed_periods_and_jitter():
    monitor = PeriodMonitor(1e-3)
    for t_us in (0, 1000, 2010, 3000, 6000, 7000):
        monitor.tick(t_us * 1000)
    assert monitor.count == 5 and monitor.missed == 2
    assert monitor.jitter_us(1.0) == pytest.approx(2000.0)
    assert monitor.jitter_us(0.0) == pytest.approx(0.0)
    monitor.reset()
    assert math.isnan(monitor.jitter_us(0.99))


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
    episode = LockstepEpisode(1, state, 5_000_000, settings)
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
    episode = LockstepEpisode(1, model.initial_state(pvec, 0.1), 0, settings)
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
