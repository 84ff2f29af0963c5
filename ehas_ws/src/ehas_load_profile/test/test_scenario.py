"""Tests of the scenario core (excavator, identification, file, sampling, factory)."""
import dataclasses
import math
import os

import numpy as np
import pytest

from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.scenario import (SCENARIO_NAMES, ExcavatorScenario, FileScenario,
                                        IdentificationScenario, build_scenario, load_scenario,
                                        sample)

PERIOD = 1e-3


@pytest.fixture(scope='module')
def default_samples():
    scenario = ExcavatorScenario()
    return scenario, sample(scenario, PERIOD)


def test_default_load_peaks_at_500_newton_at_8_seconds(default_samples):
    _, (time, _, load) = default_samples
    assert load.max() == pytest.approx(500.0, abs=1e-9)
    assert time[np.argmax(load)] == pytest.approx(8.0, abs=PERIOD)
    assert load[0] == 0.0 and load[-1] == 0.0
    assert np.all(load >= 0.0)


def test_default_reference_extends_holds_retracts_inside_the_stroke(default_samples):
    scenario, (time, reference, _) = default_samples
    margin = scenario.end_stop_margin
    assert reference.min() >= margin and reference.max() <= scenario.stroke_length - margin
    assert reference[0] == scenario.retracted_position == reference[-1]
    hold = (time >= scenario.extend_end_time) & (time <= scenario.retract_start_time)
    assert np.all(reference[hold] == scenario.extended_position)
    rate = scenario.reference_rate(time)
    extending = (time > scenario.extend_start_time) & (time < scenario.extend_end_time)
    retracting = (time > scenario.retract_start_time) & (time < scenario.retract_end_time)
    assert np.all(rate[extending] > 0.0) and np.all(rate[retracting] < 0.0)
    assert np.all(rate[~(extending | retracting)] == 0.0)


def test_reference_rate_is_the_derivative_and_everything_is_c2():
    scenario = ExcavatorScenario()
    step = 1e-5
    time = np.linspace(0.0, scenario.duration, 40001)
    numeric = (scenario.reference(time + step) - scenario.reference(time - step)) / (2 * step)
    assert np.max(np.abs(numeric - scenario.reference_rate(time))) < 1e-8
    # Acceleration from the analytic rate: continuous (no jump) across every segment joint.
    joints = [scenario.extend_start_time, scenario.extend_end_time,
              scenario.retract_start_time, scenario.retract_end_time]
    for joint in joints:
        before = (scenario.reference_rate(joint) - scenario.reference_rate(joint - step)) / step
        after = (scenario.reference_rate(joint + step) - scenario.reference_rate(joint)) / step
        assert abs(before) < 1e-5 and abs(after) < 1e-5
    for joint in [scenario.load_rise_start_time, scenario.peak_load_time,
                  scenario.load_fall_end_time]:
        second = (scenario.load(joint + step) - 2 * scenario.load(joint)
                  + scenario.load(joint - step)) / step ** 2
        # A C1-only join would give |second| ~ peak_load * 6 / span / step here.
        assert abs(second) < 1.0


def test_array_evaluation_keeps_shape_and_matches_scalars():
    scenario = ExcavatorScenario()
    times = np.array([[0.0, 3.3, 8.0], [12.5, 19.0, 25.0]])
    for method in (scenario.reference, scenario.reference_rate, scenario.load):
        values = method(times)
        assert values.shape == times.shape
        assert isinstance(method(3.3), float)
        np.testing.assert_array_equal(values, [[method(t) for t in row] for row in times])
    assert scenario.reference(-1.0) == scenario.retracted_position
    assert scenario.reference(1e3) == scenario.retracted_position


def test_non_finite_time_is_rejected():
    with pytest.raises(ScenarioError, match='not finite'):
        ExcavatorScenario().reference([0.0, math.nan])
    with pytest.raises(ScenarioError, match='not a number'):
        ExcavatorScenario().load('soon')


@pytest.mark.parametrize('overrides, words', [
    ({'duration': 0.0}, 'duration = 0.0'),
    ({'peak_load': math.inf}, 'peak_load = inf'),
    ({'peak_load': True}, 'peak_load = True'),
    ({'extended_position': 0.29}, 'extended_position = 0.29'),
    ({'retracted_position': 0.0}, 'retracted_position = 0.0'),
    ({'extended_position': 0.04}, 'extended_position = 0.04'),
    ({'end_stop_margin': 0.2}, 'end_stop_margin = 0.2'),
    ({'extend_end_time': 0.5}, 'extend_end_time = 0.5'),
    ({'retract_start_time': 5.0}, 'retract_start_time = 5.0'),
    ({'retract_end_time': 21.0}, 'retract_end_time = 21.0'),
    ({'peak_load_time': 2.0}, 'peak_load_time = 2.0'),
    ({'load_rise_start_time': -1.0}, 'load_rise_start_time = -1.0'),
])
def test_invalid_settings_name_field_and_value(overrides, words):
    with pytest.raises(ScenarioError, match=words.replace('.', r'\.') + '.*allowed'):
        ExcavatorScenario(**overrides)


def test_sample_grid_and_errors():
    scenario = ExcavatorScenario()
    time, reference, load = sample(scenario, 2e-3, 1.001)
    assert time.size == 500 and time.dtype == np.float64
    np.testing.assert_array_equal(time, np.arange(500) * 2e-3)
    np.testing.assert_array_equal(reference, scenario.reference(time))
    np.testing.assert_array_equal(load, scenario.load(time))
    assert sample(scenario, PERIOD)[0].size == 20000
    with pytest.raises(ScenarioError, match='control_period = 0.0'):
        sample(scenario, 0.0)
    with pytest.raises(ScenarioError, match='duration = -1.0'):
        sample(scenario, PERIOD, -1.0)
    with pytest.raises(ScenarioError, match='at least one sample'):
        sample(scenario, PERIOD, 1e-4)


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_csv_with_reference_interpolates_linearly_and_holds_outside(tmp_path):
    path = write(tmp_path, 'cycle.csv',
                 '# measured dig cycle\nTime, load ,reference\n0,0,0.1\n\n2,100,0.2\n4,-50,0.1\n')
    scenario = FileScenario.from_file(path)
    assert scenario.duration == 4.0
    assert scenario.load(1.0) == pytest.approx(50.0)
    assert scenario.reference(3.0) == pytest.approx(0.15)
    assert scenario.load(10.0) == -50.0 and scenario.reference(-1.0) == 0.1
    np.testing.assert_allclose(scenario.reference_rate([0.0, 1.0, 2.0, 3.9, 4.0, 5.0]),
                               [0.05, 0.05, -0.05, -0.05, 0.0, 0.0])
    assert load_scenario(str(path)).load(1.0) == scenario.load(1.0)


def test_yaml_without_reference_uses_default_reference(tmp_path):
    path = write(tmp_path, 'cycle.yaml', 'time: [0, 1e1, 20.0]\nload: [0, 500, 0]\n')
    scenario = FileScenario.from_file(path)
    default = ExcavatorScenario()
    times = np.linspace(0.0, 20.0, 41)
    np.testing.assert_array_equal(scenario.reference(times), default.reference(times))
    np.testing.assert_array_equal(scenario.reference_rate(times), default.reference_rate(times))
    assert scenario.load(5.0) == 250.0


@pytest.mark.parametrize('name, text, words', [
    ('a.csv', 'time,load\n0,0\n2,1\n1,2\n', r'row 3 \(line 4\): time = 1.0 s is not greater'),
    ('a.csv', 'time,load\n0,0\n1,nan\n', r'row 2 \(line 3\): load = nan is not finite'),
    ('a.csv', 'time,load,reference\n0,0,0.1\n1,0,0.31\n', r'row 2 \(line 3\): reference = 0.31'
                                                         r' m is outside the stroke'),
    ('a.csv', 'time,reference\n0,0.1\n1,0.1\n', r"missing column\(s\) \['load'\]"),
    ('a.csv', 'time,load,force\n0,0,0\n', r"unknown column\(s\) \['force'\]"),
    ('a.csv', 'time,load\n0,0\n', 'too few rows: 1'),
    ('a.csv', 'time,load\n0,0\n1,x\n', r"row 2 \(line 3\): load = 'x' is not a number"),
    ('a.csv', 'time,load\n0,0\n1\n', r'row 2 \(line 3\): 1 cells'),
    ('a.csv', '# nothing\n', 'no header row'),
    ('a.yaml', 'time: [0, 1, 1]\nload: [0, 1, 2]\n', 'row 3: time = 1.0 s is not greater'),
    ('a.yaml', 'time: [0, 1]\nload: [0, .inf]\n', 'row 2: load = inf is not finite'),
    ('a.yaml', 'time: [0, 1]\nload: [0, 1]\nreference: [0.1, -0.01]\n', 'row 2: reference'),
    ('a.yaml', 'time: [0, 1]\n', r"missing column\(s\) \['load'\]"),
    ('a.yaml', 'time: [0, 1]\nload: [0]\n', 'different lengths'),
    ('a.yaml', 'time: [0, 1]\nload: [0, true]\n', 'row 2: load = True is not a number'),
    ('a.yaml', '- 1\n- 2\n', 'top level is list'),
    ('a.txt', 'time,load\n0,0\n1,0\n', "extension '.txt'"),
])
def test_bad_files_name_the_row_and_the_problem(tmp_path, name, text, words):
    path = write(tmp_path, name, text)
    with pytest.raises(ScenarioError, match=words):
        FileScenario.from_file(path)


@pytest.mark.parametrize('name', ['a.csv', 'a.yaml'])
def test_binary_file_and_fifo_are_refused_without_blocking(tmp_path, name):
    (tmp_path / name).write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(ScenarioError, match='is not UTF-8 text; allowed: a CSV or YAML'):
        FileScenario.from_file(tmp_path / name)
    os.unlink(tmp_path / name)
    os.mkfifo(tmp_path / name)
    with pytest.raises(ScenarioError, match='is not a regular file'):
        FileScenario.from_file(tmp_path / name)


def test_missing_file_and_factory_errors(tmp_path):
    with pytest.raises(ScenarioError, match='cannot be read'):
        FileScenario.from_file(tmp_path / 'absent.csv')
    with pytest.raises(ScenarioError, match='neither a scenario name'):
        load_scenario('trench')
    with pytest.raises(ScenarioError, match=r"unknown excavator scenario setting\(s\) \['peak'\]"):
        load_scenario('excavator', peak=1.0)
    assert load_scenario('excavator', peak_load=300.0).load(8.0) == 300.0
    assert load_scenario() == ExcavatorScenario()


def test_file_scenario_arrays_are_read_only_and_validated():
    scenario = FileScenario(time_samples=[0.0, 1.0], load_samples=[0.0, 1.0])
    with pytest.raises(ValueError):
        scenario.load_samples[0] = 5.0
    with pytest.raises(ScenarioError, match='arrays: row 2: time'):
        FileScenario(time_samples=[0.0, 0.0], load_samples=[0.0, 1.0])


def test_identification_steps_hold_each_position_with_alternating_load_steps():
    scenario = IdentificationScenario()
    time, reference, load = sample(scenario, PERIOD)
    hold = scenario.step_hold_time
    assert reference[0] == scenario.step_positions[0] and load[0] == 0.0
    for i, position in enumerate(scenario.step_positions):
        settled = (time >= i * hold + scenario.step_transition_time) & (time < (i + 1) * hold)
        assert np.all(reference[settled] == position)
        loaded = (time >= i * hold + 0.5 * hold + scenario.step_transition_time) & (
            time <= (i + 1) * hold - scenario.step_transition_time)
        expected = 0.0 if i == 0 else (1.0 if i % 2 else -1.0) * scenario.step_load
        np.testing.assert_allclose(load[loaded], expected)
        unloaded = (time >= i * hold) & (time <= i * hold + 0.5 * hold)
        assert np.all(load[unloaded] == 0.0)
    assert scenario.step_load == 4000.0


def test_identification_chirp_sweeps_inside_its_amplitude_unloaded():
    scenario = IdentificationScenario()
    time, reference, load = sample(scenario, PERIOD)
    chirp = time >= scenario.chirp_start_time
    centre = scenario.step_positions[-1]
    assert np.all(np.abs(reference[chirp] - centre) <= scenario.chirp_amplitude + 1e-15)
    assert np.max(np.abs(reference[chirp] - centre)) > 0.99 * scenario.chirp_amplitude
    assert np.all(load[chirp] == 0.0)
    margin = scenario.end_stop_margin
    assert reference.min() >= margin and reference.max() <= scenario.stroke_length - margin
    # Zero crossings of the sinusoid: their spacing shrinks as the frequency sweeps up.
    crossings = time[chirp][np.flatnonzero(np.diff(np.sign(reference[chirp] - centre)) != 0)]
    half_periods = np.diff(crossings[1:-1])
    assert half_periods[0] > 0.5 / (2 * scenario.chirp_start_frequency)
    assert half_periods[-1] < 2.0 / (2 * scenario.chirp_end_frequency)
    assert np.all(np.diff(half_periods) < 1e-3)


def test_identification_rate_is_the_derivative_and_everything_is_c2():
    scenario = IdentificationScenario()
    step = 1e-5
    time = np.linspace(0.0, scenario.duration, 200001)
    numeric = (scenario.reference(time + step) - scenario.reference(time - step)) / (2 * step)
    # Central-difference error h^2/6 r''' of the 50 ms steps: about 2e-7 m/s.
    assert np.max(np.abs(numeric - scenario.reference_rate(time))) < 1e-6
    hold = scenario.step_hold_time
    joints = [i * hold for i in range(1, len(scenario.step_positions))] + [
        scenario.chirp_start_time, scenario.chirp_start_time + scenario.chirp_fade_time,
        scenario.duration - scenario.chirp_fade_time]
    # One-sided accelerations over 1e-7 s: the jerk of a 50 ms step (1e4 m/s^3) moves them by
    # 1e-3 m/s^2, while a C1-only joint would jump by ~ travel / T^2 = 8 m/s^2.
    step = 1e-7
    for joint in joints:
        before = (scenario.reference_rate(joint) - scenario.reference_rate(joint - step)) / step
        after = (scenario.reference_rate(joint + step) - scenario.reference_rate(joint)) / step
        assert abs(before - after) < 1e-2
    assert scenario.reference_rate(scenario.duration + 1.0) == 0.0


@pytest.mark.parametrize('overrides, words', [
    ({'duration': 8.0}, r'duration = 8.0 s leaves -0.75 s for the chirp.*duration >= 9.75 s'),
    ({'step_positions': (0.05,)}, r'step_positions = \(0.05,\); allowed: at least two'),
    ({'step_positions': 0.05}, 'step_positions = 0.05; allowed: a sequence'),
    ({'step_positions': (0.05, 0.05)}, r'step_positions\[1\] = 0.05 m equals the previous'),
    ({'step_positions': (0.05, 0.29)}, r'step_positions\[1\] = 0.29 m; allowed: \[0.02, 0.2'),
    ({'step_positions': (0.05, math.nan)}, r'step_positions\[1\] = nan is not finite'),
    ({'step_hold_time': 0.1}, 'step_hold_time = 0.1 s; allowed: at least 4'),
    ({'step_transition_time': 0.0}, 'step_transition_time = 0.0 s; allowed: > 0'),
    ({'chirp_amplitude': 0.06}, 'chirp_amplitude = 0.06 m about step_positions'),
    ({'chirp_end_frequency': 0.5}, 'chirp_end_frequency = 0.5 Hz; allowed: 0 < start < end'),
    ({'chirp_fade_time': -1.0}, r'chirp_fade_time = -1.0 s; allowed: > 0'),
    ({'step_load': True}, 'step_load = True'),
])
def test_identification_invalid_settings_name_field_and_value(overrides, words):
    with pytest.raises(ScenarioError, match=words):
        IdentificationScenario(**overrides)


def test_identification_by_name_and_as_the_load_profile_node_builds_it():
    assert 'identification' in SCENARIO_NAMES
    assert load_scenario('identification') == IdentificationScenario()
    short = load_scenario('identification', duration=6.0, step_hold_time=0.4)
    assert short.chirp_start_time == pytest.approx(2.8) and short.chirp_duration == \
        pytest.approx(3.2)
    with pytest.raises(ScenarioError, match=r"unknown identification scenario setting\(s\) "
                                            r"\['peak_load'\]"):
        load_scenario('identification', peak_load=1.0)
    fields = dataclasses.asdict(ExcavatorScenario())
    # The node's excavator fields: the identification scenario takes the shared ones only, so
    # an excavator timing that would not fit its duration does not matter to it.
    fields.update(duration=12.0, end_stop_margin=0.03, retract_end_time=30.0)
    built = build_scenario('identification', fields)
    assert built == IdentificationScenario(duration=12.0, end_stop_margin=0.03)
    assert build_scenario('excavator', dict(dataclasses.asdict(ExcavatorScenario()),
                                            peak_load=300.0)).peak_load == 300.0
    with pytest.raises(ScenarioError, match='retract_end_time = 30.0'):
        build_scenario('excavator', fields)
