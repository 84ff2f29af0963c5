"""Closed-loop metrics and chattering detection, on plain arrays or on MCAP logs.

Every metric takes numpy arrays (time in s, positions in m, command in V), so the tuner calls the
same functions on ROS-free episode results; :func:`load_log` turns a recorded log into those
arrays. Definitions and their reasons are in docs/logging.md. The modules: ``tracking`` (ITAE,
errors, holds, overshoot), ``oscillation`` (chattering), ``summary`` (all metrics of a run),
``logs`` (recorded runs), ``checks`` (input checks, ``AnalysisError``); every public name is
available from this package.
"""
from ehas_log.analysis.checks import AnalysisError
from ehas_log.analysis.logs import (COMMAND_TOPIC, DIAGNOSTIC_NAMES, DIAGNOSTICS_TOPIC,
                                          GAP_FACTOR, LOAD_TOPIC, REFERENCE_TOPIC, STATE_TOPIC,
                                          STATUS_TOPIC, TICK_NAMES, LogSeries, load_log,
                                          replace_label)
from ehas_log.analysis.oscillation import (DEFAULT_AMPLITUDE_FLOOR, EDGE_SWING_FRACTION,
                                                 ChatteringInterval, ChatteringReport,
                                                 ChatteringSettings, chattering, moving_average,
                                                 turning_points)
from ehas_log.analysis.summary import episode_metrics, metrics
from ehas_log.analysis.tracking import (MIN_MOVE, Hold, hold_segments, iae, itae,
                                              max_abs_error, overshoot, steady_state_error,
                                              total_variation)

__all__ = [
    'AnalysisError', 'COMMAND_TOPIC', 'DIAGNOSTIC_NAMES', 'DIAGNOSTICS_TOPIC', 'GAP_FACTOR',
    'LOAD_TOPIC', 'REFERENCE_TOPIC', 'STATE_TOPIC', 'STATUS_TOPIC', 'TICK_NAMES', 'LogSeries',
    'load_log', 'replace_label', 'DEFAULT_AMPLITUDE_FLOOR', 'EDGE_SWING_FRACTION', 'ChatteringInterval',
    'ChatteringReport', 'ChatteringSettings', 'chattering', 'moving_average', 'turning_points',
    'episode_metrics', 'metrics', 'MIN_MOVE', 'Hold', 'hold_segments', 'iae', 'itae',
    'max_abs_error', 'overshoot', 'steady_state_error', 'total_variation',
]
