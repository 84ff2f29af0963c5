"""Benchmark figures of the MCAP tools and the analysis: ``scripts/bench.sh bag``."""
import os
import tempfile
import time

import numpy as np

from ehas_log import analysis
from ehas_log.bag.episode_log import write_run
from ehas_log.bag.reader import BagReader

#: A paper-length episode: 20 s on the 1 ms control grid, all contract topics.
DURATION = 20.0
CONTROL_PERIOD = 1e-3


def _episode_arrays():
    t = np.arange(0.0, DURATION, CONTROL_PERIOD)
    reference = 0.05 * (1 - np.cos(2 * np.pi * t / DURATION))
    command = np.sin(t) + 0.3 * np.sin(2 * np.pi * 40 * t) * ((t >= 14) & (t < 18))
    pressures = {'chamber1_pressure': 1e6 + 0 * t, 'chamber2_pressure': 2e6 + 0 * t}
    return t, reference, reference - 1e-4, command, 500 * np.sin(t), pressures


def bag_figures():
    """Write, scan, decode and analyse a 20 s episode log; return the rates and times."""
    t, reference, position, command, load, pressures = _episode_arrays()
    with tempfile.TemporaryDirectory() as directory:
        path = os.path.join(directory, 'episode.mcap')
        start = time.perf_counter()
        counts = write_run(path, t, reference, position, command, load=load,
                           diagnostics=pressures)
        write_s = time.perf_counter() - start
        messages = sum(counts.values())
        size = os.path.getsize(path)
        start = time.perf_counter()
        reader = BagReader(path)
        open_s = time.perf_counter() - start
        start = time.perf_counter()
        raw = sum(1 for _ in reader.messages(decoder=None))
        scan_s = time.perf_counter() - start
        start = time.perf_counter()
        decoded = sum(1 for _ in reader.messages('/actuator/state'))
        decode_s = time.perf_counter() - start
        start = time.perf_counter()
        series = analysis.load_log(path)
        load_s = time.perf_counter() - start
    start = time.perf_counter()
    report = analysis.chattering(series.time, series.command)
    chatter_s = time.perf_counter() - start
    assert raw == messages and decoded == t.size and len(report.intervals) == 1
    return [
        ('bag_write_messages_per_s', messages / write_s, '1/s'),
        ('bag_episode_file_size', size / 1e6, 'MB'),
        ('bag_open_finalised_s', open_s, 's'),
        ('bag_scan_messages_per_s', raw / scan_s, '1/s'),
        ('bag_decode_jointstate_per_s', decoded / decode_s, '1/s'),
        ('analysis_load_log_20s_episode_s', load_s, 's'),
        ('analysis_chattering_20000_samples_s', chatter_s, 's'),
    ]
