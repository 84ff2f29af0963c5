"""The rig set of the main job and the verdict of its realtime verification (ROS-free)."""
import math

import pytest

from ehas_pso_tuner import rig
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator


def run(label, itae, chattering_time=0.5, status='completed'):
    return rig.RealtimeRun(label, (1.0, 1.0, 1.0), status, '', status, itae, 10.0, [],
                           chattering_time, 0.0, {'sample_to_apply': {'median_s': 1e-3}}, '')


def runs(default, tuned, **tuned_options):
    return {'FLC': [run('FLC', value) for value in default],
            'PSO-FLC': [run('PSO-FLC', value, **tuned_options) for value in tuned]}


def test_tuned_gains_are_better_only_with_a_lower_median_and_no_more_chattering():
    better = rig.verdict(runs([2.0, 1.0, 3.0], [1.5, 0.5, 9.0]))
    assert better['tuned_better'] and better['itae_ratio'] == 0.75
    assert better['FLC']['itae_median'] == 2.0 and better['FLC']['itae_spread'] == 3.0
    assert better['PSO-FLC']['sample_to_apply_median_s'] == 1e-3
    worse = rig.verdict(runs([1.0, 1.0, 1.0], [1.0, 1.2, 0.9]))
    assert not worse['tuned_better'] and 'median realtime ITAE is 1.00 x' in worse['reason']
    chatters = rig.verdict(runs([2.0, 2.0, 2.0], [1.0, 1.0, 1.0], chattering_time=0.7))
    assert not chatters['tuned_better'] and 'chatter 0.70 s' in chatters['reason']


def test_a_tuned_episode_that_did_not_complete_is_never_better():
    verdict = rig.verdict({'FLC': [run('FLC', 2.0)] * 3,
                           'PSO-FLC': [run('PSO-FLC', 1.0), run('PSO-FLC', 1.0),
                                       run('PSO-FLC', math.inf, status='error_limit')]})
    assert not verdict['tuned_better'] and verdict['PSO-FLC']['itae_median'] == math.inf
    assert '1 of 3 realtime episodes of the tuned gains did not complete' in verdict['reason']


def test_the_realtime_verification_needs_a_realtime_graph():
    class SimGraph:
        mode = 'sim'
    with pytest.raises(rig.TunerError, match="needs a realtime graph, not 'sim' mode"):
        rig.run_alternating(SimGraph(), {'FLC': (1.0, 1.0, 1.0)}, 3)


def test_rig_settings_are_the_documented_set_with_the_ideal_corners():
    settings = TuningSettings(**rig.rig_settings(duration=1.5))
    assert settings.aggregate == 'worst' and settings.cost == 'relative_itae'
    assert settings.chattering_limit == rig.RIG_CHATTERING_LIMIT and settings.pruning
    table = make_batch_evaluator(settings).variants
    assert table.n_variants == len(rig.RIG_NOMINAL_LEAKAGE_OPENINGS) + rig.RIG_VARIANTS
    records = table.records()
    for record, x0 in zip(records, rig.RIG_NOMINAL_LEAKAGE_OPENINGS):
        assert record['valve_dynamics'] == 'static' and record['loop_delay'] == 0.0
        assert record['leakage_opening'] == x0
        assert record['valve_gain'] == pytest.approx(1.3 * 1.27e-5)
    sampled = records[len(rig.RIG_NOMINAL_LEAKAGE_OPENINGS):]
    assert sum(r['valve_dynamics'] == 'second_order' for r in sampled) == rig.RIG_VARIANTS // 2
    assert all(0.0 <= r['loop_delay'] <= 2e-3 for r in sampled)


def test_an_aborted_realtime_episode_is_measured_on_the_samples_it_has():
    import types

    import numpy as np
    time = np.arange(0.0, 1.0, 1e-3)
    reference = 0.05 + 0.01 * np.sin(2 * np.pi * time)
    position, command = reference - 1e-6, 0.2 * np.sin(2 * np.pi * time)
    # The watchdog disarmed: the recorded reference ends at 0.5 s, the state and the command
    # (0 V after the disarm) at 0.6 s.
    position[600:], command[600:], reference[500:] = np.nan, np.nan, np.nan
    episode = types.SimpleNamespace(
        time=time, reference=reference, position=position, command=command,
        status='aborted', reason='watchdog_disarm: no fresh feedback', ending='watchdog_disarm',
        itae=math.inf, missed_fraction=0.01, latency={})
    measured = rig._measure('FLC', (2000.0, 10.0, 0.5), episode, '', 'flc_1.mcap')
    assert measured.status == 'aborted' and measured.itae == math.inf
    assert measured.total_variation == pytest.approx(np.abs(np.diff(command[:500])).sum())
