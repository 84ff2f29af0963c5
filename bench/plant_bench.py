"""Plant benchmarks and the convergence study behind docs/model.md (registered in scripts/bench.py).

Figures:

- ``plant_batch_speedup_vs_lsoda``: wall time of a 20 s episode of 25 plants stepped as a batch
  at the default step over scipy ``solve_ivp(LSODA, rtol=1e-6)`` on the same episode;
- ``plant_advance_ns_per_period``: cost of one ``advance`` over one 1 ms control period.

``python bench/plant_bench.py --convergence`` prints the convergence table of docs/model.md
against the Radau reference solution (``ehas_plant/test/radau_reference.py``, the tests' oracle).
"""
import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit, prange
from scipy.integrate import solve_ivp

from ehas_plant import model
from ehas_plant.parameters import PlantParameters

# The reference solution is the plant tests' oracle and lives with them.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'ehas_ws' / 'src' / 'ehas_plant'
                       / 'test'))
from radau_reference import (CONTROL_PERIOD, REFERENCE_ATOL, TRACKING_GAIN,
                             closed_loop_reference, closed_loop_rk4, itae, tracking_scenario)


def end_stop_run(pvec, n_substeps, duration=0.6, control_period=CONTROL_PERIOD, reference=False):
    """Full command (10 V) from 10 mm before the rod-end stop into it.

    Parameters
    ----------
    pvec : ndarray
        Parameter vector.
    n_substeps : int
        RK4 steps per period (ignored with ``reference=True``).
    duration, control_period : float
        Run length and period, s.
    reference : bool
        Integrate with Radau (rtol 1e-10) instead of RK4.

    Returns
    -------
    ndarray
        Positions at the start of each period, m.
    """
    steps = int(round(duration / control_period))
    state = model.initial_state(pvec, pvec[model.P_STROKE] - 0.01)
    positions = np.empty(steps)
    for k in range(steps):
        positions[k] = state[model.POSITION]
        if reference:
            solution = solve_ivp(model.derivative, (0.0, control_period), state, method='Radau',
                                 rtol=1e-10, atol=REFERENCE_ATOL, args=(pvec, 10.0, 0.0))
            state = solution.y[:, -1]
        else:
            model.advance(state, pvec, 10.0, 0.0, control_period, n_substeps)
    return positions


def convergence_table(duration=3.0, substeps=(2, 4, 5, 10), leakage_openings=(8e-5, 235e-5)):
    """Convergence of the fixed-step RK4 against Radau (rtol 1e-10), the table of docs/model.md.

    Parameters
    ----------
    duration : float
        Length of the closed-loop tracking episode, s.
    substeps : sequence of int
        RK4 steps per 1 ms period to compare.
    leakage_openings : sequence of float
        X0 values, m.

    Returns
    -------
    list of tuple
        ``(X0 m, substeps, step s, ITAE rel. error, max tracking position error m, max end-stop
        position error m)``.
    """
    rows = []
    t, reference, load = tracking_scenario(duration)
    for x0 in leakage_openings:
        pvec = PlantParameters(leakage_opening=x0).to_vector()
        start = model.initial_state(pvec, reference[0])
        exact = closed_loop_reference(start, pvec, reference, load, TRACKING_GAIN)
        exact_itae = itae(t, reference, exact)
        exact_stop = end_stop_run(pvec, 0, reference=True)
        for n in substeps:
            approx = closed_loop_rk4(start.copy(), pvec, reference, load, TRACKING_GAIN,
                                     CONTROL_PERIOD, n)
            stop = end_stop_run(pvec, n)
            rows.append((x0, n, CONTROL_PERIOD / n,
                         abs(itae(t, reference, approx) - exact_itae) / exact_itae,
                         float(np.max(np.abs(approx - exact))),
                         float(np.max(np.abs(stop - exact_stop)))))
    return rows


def _episode_commands(n_plants, steps, seed=1):
    """Valve-command profiles (V) held per 1 ms: slow sweeps plus chattering bursts."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * CONTROL_PERIOD
    frequency = rng.uniform(0.1, 0.5, size=(n_plants, 1))
    commands = 3.0 * np.sin(2.0 * np.pi * frequency * t)
    burst = (t % 4.0) < 0.3
    commands += burst * 6.0 * np.sign(np.sin(2.0 * np.pi * 25.0 * t))
    return np.clip(commands, -10.0, 10.0)


# Not cached: setup.sh clears stale numba caches of the packages only, and a cached kernel
# would not see a change of model.py. The warm-up calls compile it outside the timed runs.
@njit(error_model='numpy', parallel=True)
def _run_batch_episode(states, pvecs, commands, loads, control_period, n_substeps):
    # Rows are independent plants, so the batch is split across cores by plant (each thread runs
    # whole episodes, as the tuner's batch evaluator does) rather than by control period, which
    # would pay a thread-pool launch every 1 ms.
    for i in prange(states.shape[0]):
        for k in range(commands.shape[1]):
            model.advance(states[i], pvecs[i], commands[i, k], loads[i, k], control_period,
                          n_substeps)


def plant_batch_speedup_vs_lsoda(window=0.2, sampled_plants=(0, 8, 16, 24),
                                 window_starts=(0.0, 5.0, 10.0, 15.0), repeats=3):
    """Batch RK4 against LSODA (rtol 1e-6) on the same 20 s, 25-plant episode.

    The batch (X0 from 8e-5 to 235e-5 m) is timed on the whole episode (best of ``repeats``).
    LSODA is restarted at every 1 ms period (the command is held per period) and timed on
    ``window``-second windows at ``window_starts`` of the ``sampled_plants``, each starting
    from the batch's state at that instant (best of 2); its mean cost per period is scaled to
    25 plants x 20 s.
    """
    n_plants, duration = 25, 20.0
    steps = int(round(duration / CONTROL_PERIOD))
    base = PlantParameters()
    pvecs = np.stack([base.replace(leakage_opening=x0).to_vector()
                      for x0 in np.linspace(8e-5, 235e-5, n_plants)])
    commands = _episode_commands(n_plants, steps)
    loads = np.broadcast_to(500.0 * np.sin(np.pi * np.arange(steps) * CONTROL_PERIOD / duration),
                            (n_plants, steps)).copy()
    start = np.stack([model.initial_state(p, 0.15) for p in pvecs])
    _run_batch_episode(start.copy(), pvecs, commands[:, :2], loads[:, :2], CONTROL_PERIOD,
                       model.DEFAULT_SUBSTEPS)
    batch_seconds = math.inf
    for _ in range(repeats):
        states = start.copy()
        began = time.perf_counter()
        _run_batch_episode(states, pvecs, commands, loads, CONTROL_PERIOD, model.DEFAULT_SUBSTEPS)
        batch_seconds = min(batch_seconds, time.perf_counter() - began)
    window_steps = int(round(window / CONTROL_PERIOD))
    snapshots = {}
    states = start.copy()
    done = 0
    for begin in sorted(int(round(w / CONTROL_PERIOD)) for w in window_starts):
        _run_batch_episode(states, pvecs, commands[:, done:begin], loads[:, done:begin],
                           CONTROL_PERIOD, model.DEFAULT_SUBSTEPS)
        done = begin
        snapshots[begin] = states.copy()
    lsoda_seconds = 0.0
    for begin, snapshot in snapshots.items():
        for i in sampled_plants:
            best = math.inf
            for _ in range(2):
                y = snapshot[i].copy()
                began = time.perf_counter()
                for k in range(begin, begin + window_steps):
                    y = solve_ivp(model.derivative, (0.0, CONTROL_PERIOD), y, method='LSODA',
                                  rtol=1e-6, args=(pvecs[i], commands[i, k], loads[i, k])).y[:, -1]
                best = min(best, time.perf_counter() - began)
            lsoda_seconds += best
    sampled_periods = window_steps * len(snapshots) * len(sampled_plants)
    lsoda_episode_seconds = lsoda_seconds / sampled_periods * steps * n_plants
    return [('plant_batch_speedup_vs_lsoda', lsoda_episode_seconds / batch_seconds, 'ratio'),
            ('plant_batch_episode_seconds', batch_seconds, 's'),
            ('plant_lsoda_episode_seconds_scaled', lsoda_episode_seconds, 's')]


@njit(error_model='numpy')
def _advance_loop(state, pvec, commands, n_substeps):
    for k in range(commands.shape[0]):
        model.advance(state, pvec, commands[k], 250.0, CONTROL_PERIOD, n_substeps)


def plant_advance_ns_per_period(steps=200000, repeats=3):
    """Nanoseconds per plant per 1 ms control period at the default substeps (X0 = 8e-5 m)."""
    pvec = PlantParameters().to_vector()
    commands = _episode_commands(1, steps)[0]
    _advance_loop(model.initial_state(pvec, 0.15), pvec, commands[:2], model.DEFAULT_SUBSTEPS)
    best = math.inf
    for _ in range(repeats):
        state = model.initial_state(pvec, 0.15)
        began = time.perf_counter()
        _advance_loop(state, pvec, commands, model.DEFAULT_SUBSTEPS)
        best = min(best, time.perf_counter() - began)
    return [('plant_advance_ns_per_period', best / steps * 1e9, 'ns')]


def main(argv=None):
    """Print the convergence table (``--convergence``) or the benchmark figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--convergence', action='store_true', help='print the convergence table')
    parser.add_argument('--duration', type=float, default=3.0, help='tracking episode length, s')
    args = parser.parse_args(argv)
    if args.convergence:
        print('| X0 (m) | substeps | step (s) | ITAE rel. error | max tracking position error (m) '
              '| max end-stop position error (m) |')
        print('| --- | --- | --- | --- | --- | --- |')
        for x0, n, h, itae_error, tracking_error, stop_error in convergence_table(args.duration):
            print(f'| {x0:g} | {n} | {h:g} | {itae_error:.2e} | {tracking_error:.2e} '
                  f'| {stop_error:.2e} |')
        return 0
    for figure in (plant_advance_ns_per_period(), plant_batch_speedup_vs_lsoda()):
        for name, value, unit in figure:
            print(f'{name}: {value:.4g} {unit}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
