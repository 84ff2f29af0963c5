"""Integration study of issue 25: rate evaluations per control period against the ITAE accuracy.

``python bench/integration_study.py`` runs the tuner's closed-loop episode (fuzzy PI, default
20 s scenario, ideal loop) with several fixed-step schemes and with Dormand-Prince 5(4) under
step control, at X0 = 8e-5 and 235e-5 m, for the default gains and the main job's tuned gains,
and prints the relative ITAE error against the converged solution (RK4 with 64 substeps; RK4
with 32 substeps is printed to show it has converged) and the rate evaluations per period. A
second table drives the rod into the end stop (10 V, 0.6 s, as ``plant_bench.end_stop_run``)
and prints the largest position error against the converged solution, which is where the stiff
end-stop eigenvalue limits the step (docs/model.md). The schemes call ``model.rates``; only the
shipped one (``model.advance``) is used by the tuner.
"""
import math

import numpy as np
from numba import njit

from ehas_fuzzy_controller.control_law import fuzzy_pi_step
from ehas_fuzzy_controller.fis import LITERAL_RULES
from ehas_load_profile.scenario import ExcavatorScenario, sample
from ehas_plant import model
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner.episode import itae_term

RK4, RK3, RK2, DOPRI = 0, 1, 2, 3
SCHEME_NAMES = {RK4: 'RK4', RK3: 'RK3 (Kutta)', RK2: 'RK2 (Heun)', DOPRI: 'DOPRI5(4)'}

# Dormand-Prince 5(4) tableau.
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_A = np.array([
    [0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]])
_B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0])
_E = _B - np.array([5179 / 57600, 0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40])
# Error scale per state (m, m/s, Pa, Pa, m, m, m/s): the absolute tolerance is rtol times these.
_SCALE = np.array([1e-3, 1e-3, 1e5, 1e5, 1e-6, 1e-6, 1e-3])


@njit(cache=True, error_model='numpy')
def _f(x, target, load, pvec, out):
    r = model.rates(x[0], x[1], x[2], x[3], x[4], x[5], x[6], target, load, pvec)
    for i in range(7):
        out[i] = r[i]


@njit(cache=True, error_model='numpy')
def _period(x, target, load, pvec, period, scheme, n_substeps, rtol, work, h_try):
    """Integrate one period in place; returns (rate evaluations, last accepted step for DOPRI)."""
    k = work[:7 * 7].reshape((7, 7))
    y = work[49:56]
    evals = 0
    if scheme != DOPRI:
        h = period / n_substeps
        for _ in range(n_substeps):
            if scheme == RK4:
                _f(x, target, load, pvec, k[0])
                for i in range(7):
                    y[i] = x[i] + 0.5 * h * k[0, i]
                _f(y, target, load, pvec, k[1])
                for i in range(7):
                    y[i] = x[i] + 0.5 * h * k[1, i]
                _f(y, target, load, pvec, k[2])
                for i in range(7):
                    y[i] = x[i] + h * k[2, i]
                _f(y, target, load, pvec, k[3])
                for i in range(7):
                    x[i] += h / 6.0 * (k[0, i] + 2.0 * (k[1, i] + k[2, i]) + k[3, i])
                evals += 4
            elif scheme == RK3:
                _f(x, target, load, pvec, k[0])
                for i in range(7):
                    y[i] = x[i] + 0.5 * h * k[0, i]
                _f(y, target, load, pvec, k[1])
                for i in range(7):
                    y[i] = x[i] + h * (2.0 * k[1, i] - k[0, i])
                _f(y, target, load, pvec, k[2])
                for i in range(7):
                    x[i] += h / 6.0 * (k[0, i] + 4.0 * k[1, i] + k[2, i])
                evals += 3
            else:
                _f(x, target, load, pvec, k[0])
                for i in range(7):
                    y[i] = x[i] + h * k[0, i]
                _f(y, target, load, pvec, k[1])
                for i in range(7):
                    x[i] += 0.5 * h * (k[0, i] + k[1, i])
                evals += 2
        return evals, h_try
    # Dormand-Prince with step control, restarted at each period (the command changes there).
    t = 0.0
    h = min(h_try, period)
    _f(x, target, load, pvec, k[0])
    evals += 1
    last = h
    while t < period * (1.0 - 1e-12):
        h = min(h, period - t)
        for s in range(1, 7):
            for i in range(7):
                acc = 0.0
                for j in range(s):
                    acc += _A[s, j] * k[j, i]
                y[i] = x[i] + h * acc
            _f(y, target, load, pvec, k[s])
            evals += 1
        norm = 0.0
        for i in range(7):
            acc = 0.0
            for j in range(7):
                acc += _E[j] * k[j, i]
            scale = rtol * (_SCALE[i] + abs(x[i]))
            norm = max(norm, abs(h * acc) / scale)
        if norm <= 1.0:
            t += h
            for i in range(7):
                x[i] = y[i]
                k[0, i] = k[6, i]   # FSAL
            last = h
        factor = 0.9 * norm ** -0.2 if norm > 0.0 else 5.0
        h *= min(5.0, max(0.2, factor))
    return evals, last


@njit(cache=True, error_model='numpy')
def closed_loop(pvec, gains, reference, load, scheme, n_substeps, rtol, period=1e-3):
    """ITAE, rate evaluations and positions of the tuner's episode (ideal loop)."""
    x = model.initial_state(pvec, reference[0])
    work = np.empty(56)
    itae = 0.0
    previous_error = 0.0
    previous_command = 0.0
    evals = 0
    h_try = period
    positions = np.empty(reference.shape[0])
    for k in range(reference.shape[0]):
        positions[k] = x[0]
        error = reference[k] - x[0]
        if k == 0:
            previous_error = error
        command = fuzzy_pi_step(error, previous_error, previous_command, gains[0], gains[1],
                                gains[2], 10.0, period, LITERAL_RULES)
        itae += itae_term(k, error, period)
        n, h_try = _period(x, model.spool_target(command, pvec), load[k], pvec, period, scheme,
                           n_substeps, rtol, work, h_try)
        evals += n
        if pvec[model.P_VALVE_MODE] == model.VALVE_STATIC:
            x[5] = model.spool_target(command, pvec)
            x[6] = 0.0
        previous_error = error
        previous_command = command
    return itae, evals / reference.shape[0], positions


@njit(cache=True, error_model='numpy')
def end_stop(pvec, scheme, n_substeps, rtol, period=1e-3, duration=0.6):
    """Positions of the 10 V run from 10 mm before the rod-end stop into it."""
    steps = int(round(duration / period))
    x = model.initial_state(pvec, pvec[model.P_STROKE] - 0.01)
    work = np.empty(56)
    positions = np.empty(steps)
    evals = 0
    h_try = period
    for k in range(steps):
        positions[k] = x[0]
        n, h_try = _period(x, model.spool_target(10.0, pvec), 0.0, pvec, period, scheme,
                           n_substeps, rtol, work, h_try)
        evals += n
        if not math.isfinite(x[0]):
            positions[k:] = np.nan
            break
    return positions, evals / steps


CANDIDATES = ([(RK4, n, 0.0) for n in (1, 2, 3, 4)] + [(RK3, n, 0.0) for n in (2, 3, 4, 5)]
              + [(RK2, n, 0.0) for n in (4, 6, 8)] + [(DOPRI, 0, r) for r in (1e-5, 1e-6, 1e-7)])
GAIN_SETS = {'default (2000, 10, 0.5)': (2000.0, 10.0, 0.5),
             'main job tuned (9929.7, 33.501, 2.566)': (9929.7, 33.501, 2.566)}


def main():
    _, reference, load = sample(ExcavatorScenario(), 1e-3)
    print('| X0 (m) | gains | scheme | substeps or rtol | rates per period | ITAE rel. error | '
          'max position error (m) | end-stop max position error (m) | end-stop rates per period |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    for x0 in (8e-5, 235e-5):
        pvec = PlantParameters(leakage_opening=x0).to_vector()
        stop_exact, _ = end_stop(pvec, RK4, 64, 0.0)
        for label, gains in GAIN_SETS.items():
            gains = np.array(gains)
            exact, _, exact_positions = closed_loop(pvec, gains, reference, load, RK4, 64, 0.0)
            check, _, _ = closed_loop(pvec, gains, reference, load, RK4, 32, 0.0)
            print(f'| {x0:g} | {label} | RK4 (convergence check) | 32 | 128 | '
                  f'{abs(check - exact) / exact:.2e} | | | |')
            for scheme, n, rtol in CANDIDATES:
                value, evals, positions = closed_loop(pvec, gains, reference, load, scheme, n, rtol)
                stop, stop_evals = end_stop(pvec, scheme, n, rtol)
                stop_error = np.max(np.abs(stop - stop_exact))
                print(f'| {x0:g} | {label} | {SCHEME_NAMES[scheme]} | {n if scheme != DOPRI else rtol:g} | '
                      f'{evals:.2f} | {abs(value - exact) / exact:.2e} | '
                      f'{np.max(np.abs(positions - exact_positions)):.2e} | '
                      f'{"diverged" if not np.isfinite(stop_error) else f"{stop_error:.2e}"} | {stop_evals:.2f} |',
                      flush=True)


if __name__ == '__main__':
    main()
