"""Metrics and the chattering detector on synthetic signals, and logs loaded into arrays."""
import json

import numpy as np
import pytest
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from ehas_log import analysis
from ehas_log.analysis import AnalysisError, ChatteringSettings
from ehas_log.bag import BagWriter
from ehas_log.bag.episode_log import write_run

CONTROL_PERIOD = 1e-3
#: Interval edges are turning points, so they are exact to about half an oscillation period.
EDGE_TOLERANCE = 0.05
TIME = np.arange(0.0, 30.0, CONTROL_PERIOD)


def _clean(seed=0):
    rng = np.random.default_rng(seed)
    # A slow duty-cycle-like command with sensor-level noise: reverses twice per period only.
    return 2.0 * np.sin(2 * np.pi * 0.4 * TIME) + 1e-4 * rng.standard_normal(TIME.size)


def _burst(start, end, frequency=40.0, amplitude=0.3):
    inside = (TIME >= start) & (TIME < end)
    return amplitude * np.sin(2 * np.pi * frequency * (TIME - start)) * inside


def test_clean_sine_does_not_chatter():
    report = analysis.chattering(TIME, _clean())
    assert report.intervals == () and report.total_duration == 0.0
    assert report.reversal_times.size == 0


@pytest.mark.parametrize('start, end', [(14.0, 18.0), (14.0, 15.2)])
def test_burst_is_reported_within_tolerance(start, end):
    report = analysis.chattering(TIME, _clean() + _burst(start, end))
    assert len(report.intervals) == 1
    interval = report.intervals[0]
    assert abs(interval.start - start) < EDGE_TOLERANCE
    assert abs(interval.end - end) < EDGE_TOLERANCE
    assert interval.rate == pytest.approx(80.0, rel=0.1)
    assert interval.amplitude == pytest.approx(0.6, rel=0.2)
    assert report.total_duration == pytest.approx(end - start, abs=2 * EDGE_TOLERANCE)


def test_sample_to_sample_chattering_and_two_bursts():
    zigzag = 0.05 * (-1.0) ** np.arange(TIME.size) * ((TIME >= 5) & (TIME < 6))
    report = analysis.chattering(TIME, _clean() + zigzag + _burst(20.0, 21.0, 25.0))
    assert len(report.intervals) == 2
    (a, b) = report.intervals
    assert abs(a.start - 5.0) < EDGE_TOLERANCE and abs(a.end - 6.0) < EDGE_TOLERANCE
    assert a.rate == pytest.approx(1000.0, rel=0.05)
    assert abs(b.start - 20.0) < EDGE_TOLERANCE and abs(b.end - 21.0) < EDGE_TOLERANCE


def test_wiggles_below_the_amplitude_threshold_are_ignored():
    small = _burst(14.0, 18.0, amplitude=0.01)
    assert analysis.chattering(TIME, _clean() + small).intervals == ()
    strict = analysis.chattering(TIME, _clean() + small, ChatteringSettings(min_amplitude=0.005))
    assert len(strict.intervals) == 1


def test_a_command_at_rest_is_never_chattering():
    # Rounding noise of an actuator at rest: 1 % of its range would count every wiggle.
    rng = np.random.default_rng(1)
    at_rest = 0.3 + 1e-14 * rng.standard_normal(TIME.size)
    report = analysis.chattering(TIME, at_rest)
    assert report.intervals == () and report.min_amplitude == analysis.DEFAULT_AMPLITUDE_FLOOR
    quiet = 0.3 + 5e-5 * rng.standard_normal(TIME.size)
    assert analysis.chattering(TIME, quiet).intervals == ()


@pytest.mark.parametrize('amplitude', [5e-3, 13e-3])
def test_a_few_millivolt_100_hz_cycle_is_found_when_asked_for(amplitude):
    # The converged chattering of stiff gains at large X0: ~100 Hz, 5-13 mV, on a moving command.
    cycle = _clean() + _burst(14.0, 15.2, frequency=100.0, amplitude=amplitude)
    assert analysis.chattering(TIME, cycle).intervals == ()
    report = analysis.chattering(TIME, cycle, ChatteringSettings(min_amplitude=2e-3))
    assert len(report.intervals) == 1
    interval = report.intervals[0]
    assert abs(interval.start - 14.0) < EDGE_TOLERANCE and abs(interval.end - 15.2) < EDGE_TOLERANCE
    assert interval.rate == pytest.approx(200.0, rel=0.1)


def test_chattering_settings_are_validated():
    with pytest.raises(AnalysisError, match='min_rate -1'):
        ChatteringSettings(min_rate=-1)
    with pytest.raises(AnalysisError, match='min_amplitude 0'):
        ChatteringSettings(min_amplitude=0)
    with pytest.raises(AnalysisError, match='window nan'):
        ChatteringSettings(window=float('nan'))
    with pytest.raises(AnalysisError, match='amplitude_floor 0'):
        ChatteringSettings(amplitude_floor=0)


def test_integral_metrics_match_their_definitions():
    n = 2000
    time = np.arange(n) * CONTROL_PERIOD
    error = np.full(n, -2e-3)
    # sum_k t_k |e| T with t_k = k T (eq 37, rectangle rule as in the episode).
    assert analysis.itae(time, error) == pytest.approx(2e-3 * CONTROL_PERIOD ** 2 * n * (n - 1) / 2)
    assert analysis.iae(time, error) == pytest.approx(2e-3 * n * CONTROL_PERIOD)
    assert analysis.max_abs_error([0.0, -3.0, 2.0]) == 3.0
    assert analysis.total_variation([1.0, -1.0, -1.0, 2.0]) == 1.0 + 2.0 + 0.0 + 3.0
    assert analysis.total_variation([1.0, 2.0], initial=1.0) == 1.0


def test_overshoot_and_steady_state_error_of_a_step_response():
    time = np.arange(0.0, 6.0, CONTROL_PERIOD)
    reference = np.where(time < 1.0, 0.0, 0.1)
    tau = np.clip(time - 1.0, 0.0, None)
    # Second-order step response with 10 % overshoot and a 1 mm offset at the end.
    zeta = 0.5911550337988976
    omega = 20.0
    wd = omega * np.sqrt(1 - zeta ** 2)
    phase = np.arccos(zeta)
    step = 1 - np.exp(-zeta * omega * tau) * np.sin(wd * tau + phase) / np.sqrt(1 - zeta ** 2)
    position = 0.099 * step
    meters, percent = analysis.overshoot(time, reference, position)
    assert percent == pytest.approx(100 * (0.099 * 1.1 - 0.1) / 0.1, abs=0.05)
    assert meters == pytest.approx(0.099 * 1.1 - 0.1, abs=5e-6)
    assert analysis.steady_state_error(time, reference, position) == pytest.approx(1e-3,
                                                                                  rel=1e-3)
    assert analysis.overshoot(time, reference, 0.1 * (1 - np.exp(-tau * 10)))[0] == 0.0
    retract = analysis.overshoot(time, 0.1 - reference, 0.1 - position)
    assert retract[1] == pytest.approx(percent)


def test_metric_inputs_are_checked():
    with pytest.raises(AnalysisError, match=r'error\[1\] = nan is not finite'):
        analysis.itae([0.0, 1.0], [0.0, np.nan])
    with pytest.raises(AnalysisError, match='error has 1 samples'):
        analysis.itae([0.0, 1.0], [0.0])
    with pytest.raises(AnalysisError, match='time must increase'):
        analysis.iae([0.0, 0.0], [1.0, 1.0])


def _run_arrays(duration=3.0):
    time = np.arange(0.0, duration, CONTROL_PERIOD)
    reference = 0.05 * (1 - np.cos(np.pi * np.clip(time / 2, 0, 1))) / 2
    position = reference - 2e-4 * np.sin(3 * time)
    command = np.sin(time) + _burst(1.0, 2.0)[:time.size]
    load = 500.0 * np.sin(time)
    pressures = {'chamber1_pressure': 1e6 + time, 'chamber2_pressure': 2e6 - time}
    return time, reference, position, command, load, pressures


def test_load_log_takes_a_realtime_plants_tick_record_at_the_states_stamps(tmp_path):
    time, reference, position, command, load, pressures = _run_arrays(1.0)
    # Ticks as the realtime plant records them after its diagnostics (docs/interfaces.md).
    ticks = {'tick': np.arange(time.size) + 7.0, 'tick_duration': 1e-3 + 1e-7 * time,
             'tick_substeps': np.full(time.size, 5.0), 'applied_command': command,
             'applied_load': load}
    path = tmp_path / 'realtime.mcap'
    write_run(path, time, reference, position, command, load=load,
              diagnostics={**pressures, **ticks})
    series = analysis.load_log(path)
    assert set(series.ticks) == set(analysis.TICK_NAMES)
    for name, values in ticks.items():
        np.testing.assert_array_equal(series.ticks[name], values)
    np.testing.assert_array_equal(series.chamber2_pressure, pressures['chamber2_pressure'])


def test_load_log_returns_the_arrays_that_were_logged(tmp_path):
    time, reference, position, command, load, pressures = _run_arrays()
    path = tmp_path / 'run.mcap'
    write_run(path, time, reference, position, command, load=load, velocity=np.gradient(position),
              diagnostics=pressures, metadata={'X0': 235e-5}, namespace='rig1',
              start_time_ns=40_000_000_000)
    series = analysis.load_log(path)
    assert series.label == 'run' and series.settings['X0'] == 235e-5
    np.testing.assert_allclose(series.time, time, atol=1e-12)
    for name, expected in (('reference', reference), ('position', position),
                           ('command', command), ('load', load)):
        np.testing.assert_array_equal(getattr(series, name), expected)
    np.testing.assert_array_equal(series.error, reference - position)
    np.testing.assert_array_equal(series.chamber1_pressure, pressures['chamber1_pressure'])
    assert np.isnan(series.diagnostics['load_pressure']).all()
    assert series.ticks == {}   # no realtime plant's tick record
    from_log = series.metrics()
    from_arrays = analysis.metrics(time, reference, position, command)
    assert set(from_log) == set(from_arrays)
    for name, value in from_arrays.items():
        assert np.allclose(from_log[name], value, rtol=1e-9, atol=1e-9), name
    (start, end), = from_arrays['chattering']
    assert abs(start - 1.0) < EDGE_TOLERANCE and abs(end - 2.0) < EDGE_TOLERANCE
    with pytest.raises(AnalysisError, match="no actuator/state topic \\(namespace 'other'\\)"):
        analysis.load_log(path, namespace='other')


def test_load_log_selects_an_episode_from_episode_status(tmp_path):
    time, reference, position, command, load, _ = _run_arrays(2.0)
    path = tmp_path / 'episodes.mcap'
    write_run(path, time, reference, position, command, load=load,
              start_time_ns=10_000_000_000)
    # Append a status topic to a copy of that log: episode 2 covers t in [0.5, 1.5) s.
    from ehas_log.bag import BagReader
    reader = BagReader(path)
    copy = tmp_path / 'with_status.mcap'
    with BagWriter(copy) as bag:
        for name, topic in reader.topics.items():
            bag.add_topic(name, topic.type, topic.offered_qos_profiles or None)
        bag.add_topic('/episode/status', 'std_msgs/msg/String', QoSProfile(depth=10))
        for status in ({'episode': 1, 'status': 'completed', 'start_time_ns': 10_000_000_000,
                        'duration': 0.5},
                       {'episode': 2, 'status': 'started', 'start_time_ns': 10_500_000_000,
                        'duration': 1.0}):
            bag.write('/episode/status', String(data=json.dumps(status)), 1)
        for message in reader.messages(decoder=None):
            bag.write(message.topic, message.data, message.log_time_ns)
    series = analysis.load_log(copy)
    assert series.time[0] == 0.0 and series.time.size == 1000
    np.testing.assert_array_equal(series.position, position[500:1500])
    assert series.settings['episode_status']['episode'] == 2
    assert analysis.load_log(copy, episode=1).time.size == 500
    with pytest.raises(AnalysisError, match=r'episode 7 not in the log; episodes: \[1, 2\]'):
        analysis.load_log(copy, episode=7)


def test_load_log_reports_recording_gaps(tmp_path):
    time, reference, position, command, load, _ = _run_arrays(1.0)
    kept = np.r_[0:300, 350:1000]
    path = tmp_path / 'gappy.mcap'
    write_run(path, time[kept], reference[kept], position[kept], command[kept], load=load[kept])
    series = analysis.load_log(path)
    assert series.gaps == (pytest.approx((0.299, 0.35)),)
    write_run(tmp_path / 'whole.mcap', time, reference, position, command)
    assert analysis.load_log(tmp_path / 'whole.mcap').gaps == ()


def test_load_log_keeps_one_row_per_stamp_of_a_re_sent_state(tmp_path):
    # A sim-mode plant sends a state again, same stamp and values, when its command is late.
    time, reference, position, command, load, _ = _run_arrays(0.2)
    path = tmp_path / 'once.mcap'
    write_run(path, time, reference, position, command, load=load)
    from ehas_log.bag import BagReader
    reader = BagReader(path)
    repeated = tmp_path / 'repeated.mcap'
    with BagWriter(repeated) as bag:
        for name, topic in reader.topics.items():
            bag.add_topic(name, topic.type, topic.offered_qos_profiles or None)
        for message in reader.messages(decoder=None):
            copies = 2 if message.topic.endswith(('/state', '/valve_command')) and \
                message.log_time_ns in (50_000_000, 51_000_000) else 1
            for _ in range(copies):
                bag.write(message.topic, message.data, message.log_time_ns)
    series = analysis.load_log(repeated)
    np.testing.assert_allclose(series.time, time, atol=1e-12)
    np.testing.assert_array_equal(series.position, position)
    np.testing.assert_array_equal(series.command, command)
    assert series.metrics()['itae'] == analysis.load_log(path).metrics()['itae']


def test_episode_result_logs_like_a_recording(tmp_path):
    from types import SimpleNamespace

    from ehas_log.bag.episode_log import write_episode_result
    time, reference, position, command, load, pressures = _run_arrays(1.0)
    aborted = np.r_[position[:800], np.full(200, np.nan)]
    result = SimpleNamespace(
        time=time, reference=reference, load=load, position=aborted,
        velocity=np.gradient(position), command=command, spool_position=np.zeros(time.size),
        chamber1_pressure=pressures['chamber1_pressure'],
        chamber2_pressure=pressures['chamber2_pressure'], itae=float('inf'),
        status='error_limit', steps=800)
    path = tmp_path / 'episode.mcap'
    write_episode_result(path, result, {'X0': 8e-5})
    series = analysis.load_log(path)
    assert series.time.size == 800
    np.testing.assert_array_equal(series.position, position[:800])
    np.testing.assert_array_equal(series.chamber2_pressure, pressures['chamber2_pressure'][:800])
    assert series.settings['status'] == 'error_limit' and series.settings['itae'] == float('inf')
    assert series.settings['X0'] == 8e-5
    measured = analysis.episode_metrics(result)
    assert measured == analysis.metrics(time[:800], reference[:800], position[:800],
                                        command[:800])
    with pytest.raises(AnalysisError, match='steps=0'):
        analysis.episode_metrics(SimpleNamespace(steps=0))
