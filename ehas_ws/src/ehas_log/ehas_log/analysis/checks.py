"""Input checks shared by the analysis modules (one error type, one message style)."""
import numpy as np

from ehas_log.errors import LogError


class AnalysisError(LogError):
    """Invalid input to a metric, or a log that lacks what the analysis needs."""


def series(name, values, length=None):
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise AnalysisError(f'{name} must be a non-empty 1-D array; got shape {array.shape}')
    if length is not None and array.size != length:
        raise AnalysisError(f'{name} has {array.size} samples; allowed: {length}, the length '
                            'of time')
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise AnalysisError(f'{name}[{bad[0]}] = {array[bad[0]]} is not finite; metrics need '
                            'finite samples (cut an aborted episode at its last step)')
    return array


def time_axis(time):
    t = series('time', time)
    if t.size > 1 and np.any(np.diff(t) <= 0):
        index = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise AnalysisError(f'time must increase strictly; time[{index + 1}] = {t[index + 1]} s '
                            f'follows time[{index}] = {t[index]} s')
    return t


def widths(t):
    """Rectangle widths: ``t_{k+1} - t_k``, the last one repeating the previous (s)."""
    if t.size == 1:
        return np.zeros(1)
    widths = np.empty_like(t)
    widths[:-1] = np.diff(t)
    widths[-1] = widths[-2]
    return widths
