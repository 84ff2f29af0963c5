"""Reference solution of the plant in a closed loop: the test oracle of the fixed-step RK4.

The same proportional position loop as the tuner's episode (measure, command, advance), once
around the RK4 plant and once with scipy's Radau restarted at every control period, on an
excavator-like tracking scenario. ``test_integration.py`` holds the default step to it, and
``bench/plant_bench.py --convergence`` prints the convergence table of docs/model.md from it.
"""
import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from ehas_plant import model

CONTROL_PERIOD = 1e-3
TRACKING_GAIN = 2000.0      # V/m: proportional position loop, about 11 rad/s at X0 = 8e-5 m
# Absolute tolerances per state for the implicit reference (m, m/s, Pa, Pa, m, m, m/s).
REFERENCE_ATOL = np.array([1e-13, 1e-12, 1e-4, 1e-4, 1e-15, 1e-15, 1e-12])


def tracking_scenario(duration, control_period=CONTROL_PERIOD):
    """Excavator-like reference and load on the control grid.

    A smoothed 60 mm stroke out and back plus a 5 Hz ripple (what a closed loop sees when the
    bucket digs), and a load rising to 500 N (the paper's maximum) with a step at mid-episode.

    Returns
    -------
    tuple of ndarray
        ``(t, reference, load)``: time (s), reference position (m), load force (N).
    """
    t = np.arange(int(round(duration / control_period))) * control_period
    phase = np.clip(t / max(duration, 1e-9), 0.0, 1.0)
    reference = 0.15 + 0.03 * (1.0 - np.cos(2.0 * np.pi * phase)) + 1e-3 * np.sin(
        2.0 * np.pi * 5.0 * t)
    load = 500.0 * np.minimum(1.0, 2.0 * phase) * (0.6 + 0.4 * (t >= 0.5 * duration))
    return t, reference, load


@njit(cache=True, error_model='numpy')
def closed_loop_rk4(state, pvec, reference, load, gain, control_period, n_substeps):
    """Proportional position loop around the RK4 plant.

    Step order as in the tuner's episode: measure, command, advance.

    Parameters
    ----------
    state : ndarray
        Initial state (``N_STATES``), advanced in place.
    pvec : ndarray
        Parameter vector.
    reference, load : ndarray
        Reference position (m) and load (N) per control period.
    gain : float
        Proportional gain, V/m.
    control_period : float
        Period, s.
    n_substeps : int
        RK4 steps per period.

    Returns
    -------
    ndarray
        Measured positions y_k, m.
    """
    positions = np.empty(reference.shape[0])
    for k in range(reference.shape[0]):
        positions[k] = state[model.POSITION]
        command = gain * (reference[k] - positions[k])
        model.advance(state, pvec, command, load[k], control_period, n_substeps)
    return positions


def closed_loop_reference(state, pvec, reference, load, gain, control_period=CONTROL_PERIOD,
                          method='Radau', rtol=1e-10, atol=REFERENCE_ATOL):
    """Same loop as :func:`closed_loop_rk4` with solve_ivp restarted at every control period.

    Restarting keeps each held command a smooth interval for the adaptive integrator.

    Parameters
    ----------
    state, pvec, reference, load, gain, control_period
        As for :func:`closed_loop_rk4` (``state`` is not modified).
    method : str
        solve_ivp method.
    rtol : float
        Relative tolerance.
    atol : ndarray
        Absolute tolerance per state (SI units of each state).

    Returns
    -------
    ndarray
        Measured positions, m.
    """
    y = np.array(state, dtype=float)
    positions = np.empty(reference.shape[0])
    for k in range(reference.shape[0]):
        positions[k] = y[model.POSITION]
        command = gain * (reference[k] - positions[k])
        solution = solve_ivp(model.derivative, (0.0, control_period), y, method=method,
                             rtol=rtol, atol=atol, args=(pvec, command, load[k]))
        if not solution.success:
            raise RuntimeError(f'{method} failed in period {k}: {solution.message}')
        y = solution.y[:, -1]
        if pvec[model.P_VALVE_MODE] == model.VALVE_STATIC:
            y[model.SPOOL_POSITION] = model.spool_target(command, pvec)
    return positions


def itae(t, reference, positions, control_period=CONTROL_PERIOD):
    """ITAE (eq 37) by the rectangle rule on the control grid.

    Parameters
    ----------
    t, reference, positions : ndarray
        Control-grid times (s), reference and measured positions (m).
    control_period : float
        Period, s.

    Returns
    -------
    float
        ``sum_k t_k |r_k - y_k| T``, m*s^2.
    """
    return float(np.sum(t * np.abs(reference - positions)) * control_period)
