"""Command line of the study: ``python -m study.run [--out DIR] [--quick]``.

Runs every part (docs/paper.md lists them), writes ``results.json``, the figures and
``paper.md`` into the output directory, and prints progress with an ETA for every phase.
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np

from ehas_load_profile.scenario import ExcavatorScenario, sample
from study import config as study_config
from study import optimisers, solvers, sweep


class Progress:
    """Phase progress on a stream: one line per phase start, updates at most every 5 s, ETA."""

    def __init__(self, stream=sys.stdout, interval=5.0):
        self._stream = stream
        self._interval = interval
        self._start = time.perf_counter()
        self.phases = {}

    @property
    def elapsed(self):
        """Seconds since the progress was created."""
        return time.perf_counter() - self._start

    def phase(self, name):
        """Start phase ``name``; returns a callback ``(done, total)``."""
        begun = time.perf_counter()
        last = [begun]
        self._print(f'{name} ...')

        def update(done, total):
            now = time.perf_counter()
            self.phases[name] = now - begun
            if done < total and now - last[0] < self._interval:
                return
            last[0] = now
            rate = (now - begun) / max(done, 1)
            eta = f', ETA {rate * (total - done):.0f} s' if done < total else ''
            self._print(f'{name}: {done}/{total}, {now - begun:.0f} s{eta}')
        return update

    def _print(self, text):
        self._stream.write(f'study [{time.perf_counter() - self._start:6.0f} s] {text}\n')
        self._stream.flush()


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f'{type(value)} is not JSON serialisable')


def _finite(value):
    """JSON has no inf: write ``None`` for it."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def run_study(config, out_dir, progress=None):
    """Run every part of the study and write ``results.json`` into ``out_dir``.

    Parameters
    ----------
    config : StudyConfig
    out_dir : str
        Output directory (created).
    progress : Progress or None

    Returns
    -------
    dict
        The results (also in ``results.json``).
    """
    progress = progress or Progress()
    os.makedirs(out_dir, exist_ok=True)
    started, cpu_started = time.perf_counter(), time.process_time()
    scenario = ExcavatorScenario()
    _, reference, load = sample(scenario, 1e-3, config.duration)
    tick = progress.phase('start-up (numba kernels)')
    sweep.screen([sweep.default_gains()], [8e-5], reference[:10], load[:10])
    tick(1, 1)
    results = {'config': config.as_dict(), 'load_average': list(os.getloadavg())}

    particles, iterations = config.tuning_particles, config.tuning_iterations
    tick = progress.phase(f'PSO-FLC: APSO at X0 = 235e-5 m ({particles} x {iterations})')
    pso_run = optimisers.run_optimiser(
        'apso', 0, optimisers.evaluator([sweep.PAPER_TUNING_OPENING], reference, load),
        particles, iterations, tick)
    robust = {}
    for aggregate in ('worst', 'mean'):
        tick = progress.phase(f'robust tuning ({aggregate} over {len(config.robust_openings)} '
                              f'X0, {particles} x {config.robust_iterations})')
        robust[aggregate] = optimisers.run_optimiser(
            'apso', 0, optimisers.evaluator(config.robust_openings, reference, load, aggregate),
            particles, config.robust_iterations, tick)
    tick = progress.phase('paper-like FLC search')
    paper_like = sweep.paper_like_search(config, reference, load, tick)
    results['tuning'] = {'pso_flc': pso_run, 'robust': robust, 'paper_like': paper_like}

    gain_sets = {'FLC (default)': sweep.default_gains(),
                 'PSO-FLC (235e-5)': tuple(pso_run['best_gains'])}
    if paper_like['gains'] is not None:
        gain_sets['paper-like FLC'] = paper_like['gains']
    gain_sets['robust (worst)'] = tuple(robust['worst']['best_gains'])
    gain_sets['robust (mean)'] = tuple(robust['mean']['best_gains'])
    results['gain_sets'] = {k: list(v) for k, v in gain_sets.items()}
    tick = progress.phase('X0 sweep (gain sets x valve/delay variants x X0)')
    results['sweep'] = sweep.x0_sweep(gain_sets, config.leakage_openings, scenario,
                                      config.duration, progress=tick)

    solver_sets = {k: gain_sets[k] for k in gain_sets if not k.startswith('robust')}
    tick = progress.phase('solver study (integrators x dead volumes x gain sets)')
    results['solvers'] = solvers.solver_study(solver_sets, config, reference, load, tick)
    results['solver_episodes'] = _solver_episodes(results['solvers'], solver_sets, scenario,
                                                  config)

    comparison = []
    runs = [(a, s) for a in optimisers.ALGORITHMS for s in range(config.comparison_seeds)]
    tick = progress.phase(f'optimiser comparison ({len(runs)} runs of '
                          f'{config.comparison_particles} x {config.comparison_iterations})')
    fitness = optimisers.evaluator([sweep.PAPER_TUNING_OPENING], reference, load)
    for done, (algorithm, seed) in enumerate(runs):
        if (algorithm, seed) == ('apso', 0) and (
                config.comparison_particles, config.comparison_iterations) == (
                particles, iterations):
            comparison.append(pso_run)
        else:
            comparison.append(optimisers.run_optimiser(
                algorithm, seed, fitness, config.comparison_particles,
                config.comparison_iterations))
        tick(done + 1, len(runs))
    results['comparison'] = comparison
    results['wall_s'] = time.perf_counter() - started
    # CPU seconds of all threads: on two idle cores the run would take about half of it.
    results['cpu_s'] = time.process_time() - cpu_started
    results['phases_s'] = dict(progress.phases)
    results['load_average_end'] = list(os.getloadavg())
    results = _finite(results)
    with open(os.path.join(out_dir, 'results.json'), 'w') as stream:
        json.dump(results, stream, indent=1, default=_json_default)
    return results


def _solver_episodes(rows, gain_sets, scenario, config):
    """Traces and metrics of every coarse solver run at its first failing X0 (for the time and
    kind of the failure)."""
    out = []
    for row in rows:
        if row['onset'] is None or row['solver'] == solvers.CONVERGED:
            continue
        _, metrics = solvers.onset_episode(gain_sets[row['gains']], row['solver'],
                                           row['dead_volume'], row['onset'], scenario,
                                           config.duration)
        out.append({'gains': row['gains'], 'solver': row['solver'],
                    'dead_volume': row['dead_volume'], 'x0': row['onset'], **metrics})
    return out


def main(argv=None):
    """Entry point of ``scripts/reproduce_paper.sh``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default=None, help='output directory (default out/paper-<UTC>)')
    parser.add_argument('--quick', action='store_true',
                        help='small grids and 5 s episodes (the test suite runs this)')
    parser.add_argument('--paper-budget', action='store_true',
                        help='optimiser comparison at 25 x 500 with 10 seeds (~35 min idle)')
    args = parser.parse_args(argv)
    if args.quick and args.paper_budget:
        parser.error('--quick and --paper-budget exclude each other')
    config = (study_config.quick_config() if args.quick
              else study_config.full_config(args.paper_budget))
    out = args.out or os.path.join('out', time.strftime('paper-%Y%m%dT%H%M%SZ', time.gmtime()))
    progress = Progress()
    results = run_study(config, out, progress)
    from study import report

    tick = progress.phase('figures and paper.md')
    report.write_report(results, out, scenario=ExcavatorScenario())
    tick(1, 1)
    print(f'study: done in {progress.elapsed:.0f} s; '
          f'{os.path.join(out, "paper.md")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
