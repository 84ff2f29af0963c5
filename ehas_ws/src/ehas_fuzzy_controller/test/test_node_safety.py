"""ROS-free logic of the controller node (safety layer, watchdog, timing) and the node
configurations."""
import math
from pathlib import Path

import pytest
import yaml

from ehas_fuzzy_controller import fis, fis_io
from ehas_fuzzy_controller.control_law import DEFAULT_GAINS, fuzzy_pi_step
from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_graph.accounting import PeriodMonitor
from ehas_fuzzy_controller.safety import ControllerSettings, FeedbackWatchdog, SafeFuzzyPI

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
    ({'feedback_timeout': math.nan}, 'feedback_timeout: value nan'),
    ({'error_rate_gain': 'high'}, "error_rate_gain: value 'high'"),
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


def test_rules_file_table_is_read_once_and_carried_by_replace(tmp_path):
    path = tmp_path / 'odd.fis'
    fis_io.write_fis(path, fis.ODD_SYMMETRIC_RULES)
    settings = ControllerSettings(rules_file=str(path))
    assert (settings.rules == fis.ODD_SYMMETRIC_RULES).all() and not settings.rules.flags.writeable
    assert settings.rule_base == (f'rules_file {str(path)!r} (49 rules, the odd_symmetric '
                                  f'table, sha256 {settings.rule_base[-13:-1]})')
    path.write_text('not a .fis file any more')
    changed = settings.replace(output_gain=3.0)   # no second read of the edited file
    assert (changed.rules == fis.ODD_SYMMETRIC_RULES).all() and changed.output_gain == 3.0
    assert (settings.replace(rules_file=str(path)).rules == fis.ODD_SYMMETRIC_RULES).all()
    (tmp_path / 'edited.fis').write_text(path.read_text())
    with pytest.raises(FuzzyControllerError, match="edited.fis:1: 'not a .fis file any more'"):
        settings.replace(rules_file=str(tmp_path / 'edited.fis'))   # another path: read
    assert settings.replace(rules_file='').rules is fis.LITERAL_RULES
    with pytest.raises(FuzzyControllerError, match='file_rules is only allowed with a rules_file'):
        ControllerSettings(file_rules=settings.file_rules)
    assert 'file_rules' not in ControllerSettings.parameter_names()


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


def test_period_monitor_counts_missed_periods_and_jitter():
    monitor = PeriodMonitor(1e-3)
    for t_us in (0, 1000, 2010, 3000, 6000, 7000):
        monitor.tick(t_us * 1000)
    assert monitor.count == 5 and monitor.missed == 2
    assert monitor.jitter_us(1.0) == pytest.approx(2000.0)
    assert monitor.jitter_us(0.0) == pytest.approx(0.0)
    monitor.reset()
    assert math.isnan(monitor.jitter_us(0.99))

