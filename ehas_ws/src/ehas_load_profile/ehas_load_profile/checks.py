"""Checks and conversions shared by the scenarios (ROS-free)."""
import math
import numbers

import numpy as np

from ehas_load_profile.errors import ScenarioError


def check_number(name, value):
    """Raise unless ``value`` is a finite real number (bool excluded); return it as float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ScenarioError(f'{name} = {value!r} is not a real number; allowed: a finite float')
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(f'{name} = {value!r} is not finite; allowed: a finite float')
    return value


def as_times(t):
    """Return ``(times as float64 array, True if t was a scalar)``; reject non-finite times."""
    try:
        times = np.asarray(t, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioError(f'time t = {t!r} is not a number or array of numbers (s)') from None
    if not np.all(np.isfinite(times)):
        bad = times[~np.isfinite(times)].ravel()[0] if times.ndim else float(times)
        raise ScenarioError(f'time t = {bad!r} s is not finite; allowed: finite times in s')
    return times, times.ndim == 0


def as_result(values, scalar):
    """``values`` as a float if the times were a scalar, else as the array."""
    return float(values) if scalar else values
