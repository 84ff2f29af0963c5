"""LatencyStatistics: quantiles within the bin resolution, bounded memory, edge cases."""
import math

import numpy as np
import pytest

from ehas_graph.accounting import LATENCY_BINS_PER_DECADE, LatencyStatistics

#: Half a bin: the largest relative error of a reported quantile.
RESOLUTION = 10.0 ** (0.5 / LATENCY_BINS_PER_DECADE) - 1.0


def test_quantiles_match_numpy_within_the_bin_resolution():
    rng = np.random.default_rng(1)
    latencies = rng.lognormal(np.log(300e3), 0.8, 20000).astype(np.int64)   # ns, ~0.3 ms
    statistics = LatencyStatistics()
    for value in latencies:
        statistics.add(int(value))
    for q in (0.5, 0.99):
        expected = np.quantile(latencies, q, method='inverted_cdf') * 1e-9
        assert statistics.quantile(q) == pytest.approx(expected, rel=RESOLUTION * 1.01)
    summary = statistics.summary()
    assert summary['max_s'] == latencies.max() / 1e9
    assert summary['samples'] == 20000 and summary['negative'] == 0


def test_memory_stays_bounded():
    statistics = LatencyStatistics()
    size = len(statistics._counts)
    for value in range(0, 10**10, 10**5):   # 1e5 latencies from 0 to 10 s
        statistics.add(value)
    assert len(statistics._counts) == size < 1000
    assert statistics.count == 10**5


def test_out_of_range_and_negative_latencies():
    statistics = LatencyStatistics()
    statistics.add(-5000)        # a stamp from a clock ahead of this one
    statistics.add(0)
    statistics.add(10**12)       # 1000 s: the highest bin, exact maximum
    assert statistics.negative == 1
    assert statistics.quantile(0.0) < 1e-6
    assert statistics.quantile(1.0) == 1000.0
    assert 50.0 < statistics.quantile(0.99) < 100.0


def test_empty_and_restart():
    statistics = LatencyStatistics()
    assert math.isnan(statistics.quantile(0.5))
    assert statistics.summary() == {'median_s': None, 'p99_s': None, 'max_s': None,
                                    'samples': 0, 'negative': 0}
    statistics.add(10**6)
    assert statistics.fields('sample_to_command')['sample_to_command_median_s'] == \
        pytest.approx(1e-3, rel=RESOLUTION)
    statistics.restart()
    assert statistics.count == 0 and math.isnan(statistics.quantile(0.99))


def test_command_latency_counts_only_the_applied_newest_command():
    from ehas_graph.accounting import CommandLatency
    latency = CommandLatency()
    latency.applied(10**9, 10**9)            # nothing received: nothing to count
    latency.received(1_000_000, 50_000)      # replaced before it was applied: never applied
    latency.received(2_000_000, 60_000)
    latency.applied(2_400_000, 260_000)
    latency.applied(3_400_000, 1_260_000)    # the same command again: not a new application
    summary = latency.summary()
    assert summary['sample_to_apply']['samples'] == summary['arrival_to_apply']['samples'] == 1
    assert summary['sample_to_apply']['max_s'] == pytest.approx(400e-6)
    assert summary['arrival_to_apply']['max_s'] == pytest.approx(200e-6)
    assert set(latency.fields()) >= {'sample_to_apply_p99_s', 'arrival_to_apply_median_s'}
    latency.restart()
    assert latency.summary()['sample_to_apply']['samples'] == 0
