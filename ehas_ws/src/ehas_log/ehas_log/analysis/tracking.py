"""Tracking metrics of one run: ITAE (eq 37), IAE, errors, total variation, holds, overshoot."""
from dataclasses import dataclass

import numpy as np

from ehas_log.analysis.checks import AnalysisError, series, time_axis, widths

#: Smallest reference move (m) into a hold for which overshoot is measured.
MIN_MOVE = 1e-6


def itae(time, error):
    """Integral of time-weighted absolute error, eq 37: ``sum_k t_k |e_k| dt_k``.

    Rectangle rule on the samples, ``dt_k = t_{k+1} - t_k`` (the last sample repeats the
    previous width), so on the control grid ``t_k = k T`` it equals the episode's
    ``sum_k t_k |e_k| T``.

    Parameters
    ----------
    time : array_like
        Sample times from the start of the run (s), strictly increasing.
    error : array_like
        Tracking error ``r - y`` (m).

    Returns
    -------
    float
        ITAE (m s^2).
    """
    t = time_axis(time)
    e = series('error', error, t.size)
    return float(np.sum(t * np.abs(e) * widths(t)))


def iae(time, error):
    """Integral of absolute error ``sum_k |e_k| dt_k`` (m s), the rectangle rule of :func:`itae`."""
    t = time_axis(time)
    e = series('error', error, t.size)
    return float(np.sum(np.abs(e) * widths(t)))


def max_abs_error(error):
    """Largest ``|e_k|`` (m)."""
    return float(np.max(np.abs(series('error', error))))


def total_variation(command, initial=0.0):
    """Control-signal total variation ``sum_k |u_k - u_{k-1}|`` with ``u_{-1} = initial`` (V).

    With ``initial = 0`` this is the episode's ``total_variation`` (the controller starts from
    0 V).
    """
    u = series('command', command)
    return float(np.abs(np.diff(u, prepend=float(initial))).sum())


@dataclass(frozen=True)
class Hold:
    """A segment where the reference is (nearly) constant, after a move from ``start_value``."""

    start: float
    end: float
    value: float
    start_value: float


def hold_segments(time, reference, rate_tolerance=1e-4, min_duration=0.2):
    """Find the segments where the reference holds still.

    Parameters
    ----------
    time, reference : array_like
        Sample times (s) and reference (m).
    rate_tolerance : float
        ``|dr/dt|`` below which the reference counts as holding (m/s).
    min_duration : float
        Shorter still segments are ignored (s).

    Returns
    -------
    list of Hold
        ``value`` is the median reference over the segment, ``start_value`` the reference
        where the move into the hold began.
    """
    t = time_axis(time)
    r = series('reference', reference, t.size)
    if t.size < 2:
        return []
    rate = np.gradient(r, t)
    still = np.abs(rate) <= rate_tolerance
    holds = []
    k = 0
    move_start = 0
    while k < t.size:
        if not still[k]:
            k += 1
            continue
        first = k
        while k < t.size and still[k]:
            k += 1
        last = k - 1
        if t[last] - t[first] >= min_duration:
            # Median: the segment's ends may carry the first/last micrometres of a move.
            holds.append(Hold(float(t[first]), float(t[last]),
                              float(np.median(r[first:last + 1])), float(r[move_start])))
            move_start = last
    return holds


def overshoot(time, reference, position, rate_tolerance=1e-4, min_duration=0.2):
    """Largest overshoot past a held reference, absolute (m) and relative to the move (%).

    For every hold segment (:func:`hold_segments`) reached by a move of size
    ``d = value - start_value`` with ``|d| >= MIN_MOVE``, the overshoot is
    ``max(sign(d) (y - value), 0)`` over the hold; the percentage divides by ``|d|``. A hold
    that no move leads into (the initial rest) cannot be overshot and is skipped: the rate
    threshold also admits the first micrometres of the next minimum-jerk move into a hold, which
    would otherwise read as overshoot. Without any hold segment the run is treated as one step
    from its first to its final reference.

    Returns
    -------
    tuple of float
        ``(overshoot_m, overshoot_percent)``.
    """
    t = time_axis(time)
    r = series('reference', reference, t.size)
    y = series('position', position, t.size)
    holds = hold_segments(t, r, rate_tolerance, min_duration)
    if not holds:
        holds = [Hold(float(t[0]), float(t[-1]), float(r[-1]), float(r[0]))]
    worst_m, worst_percent = 0.0, 0.0
    for hold in holds:
        move = hold.value - hold.start_value
        if abs(move) < MIN_MOVE:
            continue
        inside = (t >= hold.start) & (t <= hold.end)
        direction = 1.0 if move > 0 else -1.0
        past = float(np.max(direction * (y[inside] - hold.value), initial=0.0))
        worst_m = max(worst_m, past)
        worst_percent = max(worst_percent, 100.0 * past / abs(move))
    return worst_m, worst_percent


def steady_state_error(time, reference, position, window=0.5, rate_tolerance=1e-4,
                       min_duration=0.2):
    """Largest ``|mean(e)|`` over the last ``window`` seconds of each hold segment (m).

    Without hold segments, the last ``window`` seconds of the run are used.
    """
    t = time_axis(time)
    r = series('reference', reference, t.size)
    y = series('position', position, t.size)
    if not window > 0:
        raise AnalysisError(f'window {window!r} s is not allowed; use a positive duration')
    holds = hold_segments(t, r, rate_tolerance, min_duration)
    ends = [(h.end, h.start) for h in holds] or [(float(t[-1]), float(t[0]))]
    worst = 0.0
    for end, start in ends:
        inside = (t <= end) & (t >= max(start, end - window))
        worst = max(worst, abs(float(np.mean(r[inside] - y[inside]))))
    return worst
