"""All metrics of one run in one dict, on arrays or on an episode result."""
from ehas_log.analysis.checks import AnalysisError, series, time_axis
from ehas_log.analysis.oscillation import ChatteringSettings, chattering
from ehas_log.analysis.tracking import (iae, itae, max_abs_error, overshoot,
                                              steady_state_error, total_variation)


def metrics(time, reference, position, command, chattering_settings=ChatteringSettings()):
    """All metrics of one run, on plain arrays (what the tuner calls on episode results).

    Returns
    -------
    dict
        ``itae`` (m s^2), ``iae`` (m s), ``max_error`` (m), ``overshoot`` (m),
        ``overshoot_percent`` (%), ``steady_state_error`` (m), ``total_variation`` (V),
        ``chattering`` (list of ``(start, end)`` s of the command), ``chattering_time`` (s).
    """
    t = time_axis(time)
    r = series('reference', reference, t.size)
    y = series('position', position, t.size)
    u = series('command', command, t.size)
    error = r - y
    over_m, over_percent = overshoot(t, r, y)
    report = chattering(t, u, chattering_settings)
    return {
        'itae': itae(t, error),
        'iae': iae(t, error),
        'max_error': max_abs_error(error),
        'overshoot': over_m,
        'overshoot_percent': over_percent,
        'steady_state_error': steady_state_error(t, r, y),
        'total_variation': total_variation(u),
        'chattering': report.as_tuples(),
        'chattering_time': report.total_duration,
    }


def episode_metrics(result, chattering_settings=ChatteringSettings()):
    """:func:`metrics` of an ``episode.EpisodeResult`` over its completed steps.

    An aborted episode's arrays are NaN past ``result.steps``; the metrics cover the steps that
    ran (its ITAE stays ``inf`` in the result itself).
    """
    steps = int(result.steps)
    if steps < 1:
        raise AnalysisError(f'episode result has steps={steps}; no step to measure')
    rows = slice(0, steps)
    return metrics(result.time[rows], result.reference[rows], result.position[rows],
                   result.command[rows], chattering_settings)
