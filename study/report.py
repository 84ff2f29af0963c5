"""docs/paper.md from a study's ``results.json``: tables, figure links and the verdict.

``python -m study.report RESULTS_JSON OUT_DIR`` writes ``OUT_DIR/paper.md`` and
``OUT_DIR/paper_figures/`` again from a finished run (``OUT_DIR = docs`` updates the docs).
"""
import argparse
import json
import math
import os
import sys

import numpy as np

from ehas_log.analysis import DEFAULT_AMPLITUDE_FLOOR
from study import figures, solvers, sweep


def _num(value, digits=3):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'inf'
    return f'{value:.{digits}g}'


def _um(value):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '-'
    return f'{1e6 * value:.3g}'


def _spans(spans):
    return ', '.join(f'{a:.2f}-{b:.2f}' for a, b in spans) or 'none'


def _x0(value):
    return '-' if value is None else f'{value * 1e5:.4g}e-5'


def _table(header, rows):
    lines = ['| ' + ' | '.join(header) + ' |', '| ' + ' | '.join('---' for _ in header) + ' |']
    lines += ['| ' + ' | '.join(str(c) for c in row) + ' |' for row in rows]
    return '\n'.join(lines)


def _rows(results, gains=None, variant='static valve'):
    return [r for r in results['sweep'] if r['variant'] == variant
            and (gains is None or r['gains'] == gains)]


def _row_at(results, gains, x0, variant='static valve'):
    for r in _rows(results, gains, variant):
        if abs(r['x0'] - x0) < 1e-9:
            return r
    return None


def _first_chattering(rows):
    for r in sorted(rows, key=lambda r: r['x0']):
        if r['chattering'] or r['status'] != 'ok':
            return r['x0']
    return None


def gains_section(results):
    """Table of the gain sets and how each was found."""
    how = {
        'FLC (default)': 'project default (docs/results.md: robust hand tuning at 8e-5 m)',
        'PSO-FLC (235e-5)': 'APSO, paper settings, plain ITAE at 235e-5 m, seed 0',
        'paper-like FLC': 'grid search below: tracks at 8e-5 m, chattering onset closest to '
                          '229e-5 m',
        'robust (worst)': 'APSO, worst ITAE over the robust X0 set, seed 0',
        'robust (mean)': 'APSO, mean ITAE over the robust X0 set, seed 0',
    }
    rows = [(label, _num(g[0], 5), _num(g[1], 4), _num(g[2], 4), how.get(label, ''))
            for label, g in results['gain_sets'].items()]
    return _table(('gain set', 'KI (1/m)', 'KP (s/m)', 'KU (V)', 'found by'), rows)


def sweep_section(results):
    """The full X0 sweep (static valve) and the variants' summary."""
    rows = []
    for r in _rows(results):
        rows.append((r['gains'], _x0(r['x0']), r['status'], _num(r['itae'], 4),
                     _um(r['max_error']), _um(r['overshoot']), _um(r['steady_state_error']),
                     _num(r['total_variation'], 4), _spans(r['chattering']),
                     _spans(r['fine_chattering'])))
    main = _table(('gains', 'X0 (m)', 'status', 'ITAE (m s^2)', 'max error (um)',
                   'overshoot (um)', 'steady-state error (um)', 'command TV (V)',
                   'chattering (s)', f'chattering at {sweep.FINE_AMPLITUDE * 1e3:g} mV (s)'),
                  rows)
    variant_rows = []
    for variant in sweep.VARIANTS:
        for label in results['gain_sets']:
            mine = _rows(results, label, variant)
            if not mine:
                continue
            small, large = mine[0], _row_at(results, label, sweep.PAPER_TUNING_OPENING, variant)
            chattering = [r['x0'] for r in mine if r['chattering'] or r['status'] != 'ok']
            variant_rows.append((
                variant, label, _num(small['itae'], 4),
                _num(large['itae'], 4) if large else '-',
                _num(max(r['total_variation'] for r in mine), 4),
                f'{len(chattering)} of {len(mine)}' + (
                    f' ({_x0(min(chattering))} .. {_x0(max(chattering))})' if chattering else '')))
    variants = _table(('variant', 'gains', f'ITAE at {_x0(mine[0]["x0"])} m',
                       'ITAE at 235e-5 m', 'largest command TV (V)',
                       'X0 with chattering or abort'), variant_rows)
    return main, variants


def paper_table(results):
    """The paper's stated results beside ours (converged solver, static valve)."""
    flc_small = _row_at(results, 'FLC (default)', 8e-5)
    flc = _row_at(results, 'FLC (default)', sweep.PAPER_TUNING_OPENING)
    pso = _row_at(results, 'PSO-FLC (235e-5)', sweep.PAPER_TUNING_OPENING)
    like = results['tuning']['paper_like']
    like_small = _row_at(results, 'paper-like FLC', 8e-5)
    like_large = _row_at(results, 'paper-like FLC', sweep.PAPER_TUNING_OPENING)
    rows = [
        ('FLC tracks at X0 = 8e-5 m, no overshoot or steady-state error (Fig. 15)',
         f'max error {_um(flc_small["max_error"])} um, overshoot {_um(flc_small["overshoot"])}'
         f' um, steady-state {_um(flc_small["steady_state_error"])} um' if flc_small else '-',
         f'max error {_um(like_small["max_error"])} um, chattering '
         f'{_spans(like_small["chattering"])}' if like_small else '-'),
        ('FLC chattering first seen at X0 = 229e-5 m',
         'first chattering X0 in the sweep: '
         f'{_x0(_first_chattering(_rows(results, "FLC (default)")))}',
         f'screened onset {_x0(like["onset"])} (sweep: '
         f'{_x0(_first_chattering(_rows(results, "paper-like FLC")))})'),
        ('FLC at 235e-5 m: deflection from 8 s, chattering 14-18 s (Fig. 16)',
         f'chattering {_spans(flc["chattering"])}; max error {_um(flc["max_error"])} um'
         if flc else '-',
         f'chattering {_spans(like_large["chattering"])}; max error '
         f'{_um(like_large["max_error"])} um' if like_large else '-'),
        ('PSO-FLC at 235e-5 m: chattering only 14-15.2 s (Fig. 17)',
         f'chattering {_spans(pso["chattering"])}, ITAE {_num(pso["itae"])} m s^2 '
         f'({_spans(pso["fine_chattering"])} at {sweep.FINE_AMPLITUDE * 1e3:g} mV)'
         if pso else '-', ''),
    ]
    return _table(('paper', 'here: FLC (default) / PSO-FLC', 'here: paper-like FLC'), rows)


def solver_section(results):
    """Onset X0 of every solver per dead volume, per gain set."""
    volumes = sorted({r['dead_volume'] for r in results['solvers']})
    rows = []
    for label in dict.fromkeys(r['gains'] for r in results['solvers']):
        for solver in solvers.SOLVERS:
            cells = []
            for volume in volumes:
                row = next(r for r in results['solvers'] if r['gains'] == label
                           and r['solver'] == solver and r['dead_volume'] == volume)
                ranges = '; '.join(f'{_x0(a)}..{_x0(b)}' for a, b in row['failing'])
                kinds = ', '.join(f'{k} {v}' for k, v in row['kinds'].items())
                cells.append(f'{ranges} ({kinds})' if ranges else 'none')
            rows.append((label, solver, *cells))
    header = ('gains', 'solver', *[f'V_dead {v * 1e4:g}e-4 m^3' for v in volumes])
    episodes = [(e['gains'], e['solver'], f'{e["dead_volume"] * 1e4:g}e-4', _x0(e['x0']),
                 e['status'], _num(e['abort_time']), _spans(e['chattering']))
                for e in results['solver_episodes']]
    return (_table(header, rows),
            _table(('gains', 'solver', 'V_dead (m^3)', 'first failing X0 (m)', 'status',
                    'abort time (s)', 'chattering (s)'), episodes))


def robust_section(results):
    """Gains tuned at one X0 against gains tuned over the range, at every sweep X0."""
    labels = [k for k in results['gain_sets'] if k != 'paper-like FLC']
    rows = []
    for label in labels:
        mine = _rows(results, label)
        itae = np.array([math.inf if r['itae'] is None else r['itae'] for r in mine])
        chattering = sum(1 for r in mine if r['chattering'] or r['status'] != 'ok')
        rows.append((label, _num(float(np.max(itae)), 4), _num(float(np.mean(itae)), 4),
                     _num(float(itae[0]), 4),
                     _num(_row_at(results, label, sweep.PAPER_TUNING_OPENING)['itae'], 4),
                     f'{chattering} of {len(mine)}'))
    return _table(('gains', 'worst ITAE over the sweep', 'mean ITAE over the sweep',
                   'ITAE at the smallest X0', 'ITAE at 235e-5 m', 'X0 with chattering'), rows)


def robust_findings(results):
    """What robust tuning buys, and what a valve lag or a delay does to each gain set."""
    lines = []
    for label in ('robust (worst)', 'robust (mean)'):
        mine, pso = _rows(results, label), _rows(results, 'PSO-FLC (235e-5)')
        if not mine or not pso:
            continue
        worst = max(math.inf if r['itae'] is None else r['itae'] for r in mine)
        pso_worst = max(math.inf if r['itae'] is None else r['itae'] for r in pso)
        lines.append(f'- {label}: worst ITAE over the sweep {_num(worst)} m s^2 against '
                     f'{_num(pso_worst)} for the gains tuned at 235e-5 m alone.')
    for variant in list(sweep.VARIANTS)[1:]:
        counts = []
        for label in results['gain_sets']:
            mine = _rows(results, label, variant)
            bad = sum(1 for r in mine if r['chattering'] or r['status'] != 'ok')
            counts.append(f'{label} {bad}/{len(mine)}')
        lines.append(f'- {variant}: X0 with chattering or abort: ' + ', '.join(counts) + '.')
    return lines


def optimiser_section(results):
    """Best ITAE distribution and wall time per optimiser."""
    rows = []
    for algorithm in dict.fromkeys(r['algorithm'] for r in results['comparison']):
        runs = [r for r in results['comparison'] if r['algorithm'] == algorithm]
        best = np.array([r['best_fitness'] for r in runs])
        at_10 = np.array([r['curve'][min(9, len(r['curve']) - 1)] for r in runs])
        rows.append((algorithm, len(runs), _num(float(np.min(best)), 4),
                     _num(float(np.median(best)), 4), _num(float(np.max(best)), 4),
                     _num(float(np.median(at_10)), 4),
                     f'{np.mean([r["wall_s"] for r in runs]):.1f}'))
    return _table(('optimiser', 'seeds', 'best ITAE min', 'median', 'max',
                   'median after 10 iterations', 'wall s per run'), rows)


def verdict(results):
    """The verdict on where the paper's chattering comes from, with its evidence (list of str)."""
    lines = []
    flc_onset = _first_chattering(_rows(results, 'FLC (default)'))
    like = results['tuning']['paper_like']
    reference_volume = 1e-4
    coarse = [r for r in results['solvers'] if r['gains'] == 'FLC (default)'
              and r['solver'] != solvers.CONVERGED]
    converged = [r for r in results['solvers'] if r['solver'] == solvers.CONVERGED]
    converged_fail = [r for r in converged if r['onset'] is not None]
    lines.append(f'- Converged solver: the default FLC has no chattering interval anywhere in the '
                 f'sweep (first chattering X0: {_x0(flc_onset)}); the converged solver never '
                 f'aborts in {len(converged) - len(converged_fail)} of {len(converged)} solver-'
                 f'study rows (all gain sets and dead volumes).')
    if like['gains'] is not None:
        lines.append(f'- Physical chattering exists with other gains: the paper-like FLC '
                     f'{tuple(round(g, 4) for g in like["gains"])} tracks at 8e-5 m and chatters '
                     f'from X0 = {_x0(like["onset"])} m (screened; {like["admissible"]} of '
                     f'{like["candidates"]} grid gain sets track at 8e-5 m; their onsets: '
                     f'{like["onset_histogram"]}). Where it starts is a property of the gains, '
                     'which the paper does not publish.')
    for r in sorted(coarse, key=lambda r: (r['solver'], r['dead_volume'])):
        if r['dead_volume'] == reference_volume:
            failing = '; '.join(f'{_x0(a)}..{_x0(b)}' for a, b in r['failing']) or 'nowhere'
            lines.append(f'- {r["solver"]} (V_dead 1e-4 m^3, FLC): fails at {failing} '
                         f'({", ".join(f"{k} {v}" for k, v in r["kinds"].items()) or "-"}).')
    rk4 = [r for r in coarse if r['solver'] == 'RK4 1 ms' and r['onset'] is not None]
    if rk4:
        closest = min(rk4, key=lambda r: abs(math.log(r['onset'] / sweep.PAPER_ONSET)))
        episodes = [e for e in results['solver_episodes'] if e['solver'] == 'RK4 1 ms'
                    and e['gains'] == 'FLC (default)'
                    and e['dead_volume'] == closest['dead_volume']]
        when = (f'; at that X0 the run {episodes[0]["status"]} at t = '
                f'{_num(episodes[0]["abort_time"])} s' if episodes and
                episodes[0]['abort_time'] is not None else '')
        lines.append(f'- RK4 at 1 ms fails from X0 = {_x0(closest["onset"])} m with a dead '
                     f'volume of {closest["dead_volume"] * 1e4:g}e-4 m^3 per chamber, the value '
                     f'of those studied that puts its onset closest to the paper\'s 229e-5 m'
                     f'{when}. The onset scales with the dead volume: '
                     + ', '.join(f'{r["dead_volume"] * 1e4:g}e-4 -> {_x0(r["onset"])}'
                                 for r in sorted(rk4, key=lambda r: r['dead_volume'])) + '.')
    return lines


#: Why the run is shaped as it is.
DESIGN = [
    '- **Budget.** The issue asks for 3 optimisers x 10 seeds x 25 x 500 episodes; one 25 x 500 '
    'APSO run takes about 70 s on two idle cores, so that alone is about 35 min. The default run '
    'compares the optimisers at the main job\'s budget, **25 x 100 episodes, 5 seeds each** '
    '(APSO with gamma = 0.95 has settled by then: its random step is 0.6 % of alpha0 after 100 '
    'iterations, docs/demo.md), and reuses seed 0 of APSO as the PSO-FLC run. '
    '`--paper-budget` runs the comparison at 25 x 500 with 10 seeds. The robust runs evaluate '
    'every particle at 4 X0, so they run 60 iterations (alpha down to 5 % of alpha0) to cost '
    'about as much as one PSO-FLC run each.',
    '- **CMA-ES from `cma`** (pinned in requirements.txt): the reference implementation by '
    'CMA-ES\'s author, pure Python on numpy (no compiled code, no other dependency), with the '
    'same ask/tell loop as `apso`, box bounds and a population size we can set to the swarm\'s '
    '25, so it runs on the same `BatchEvaluator` one generation per batch. `nevergrad` would '
    'bring a large dependency tree for the same algorithm, and `optuna`\'s CMA-ES sampler '
    'proposes trials one by one (batching needs its ask/tell API over a study object and the '
    'separate `cmaes` package). It runs in the tuner\'s normalised log box, started at the '
    'default gains with a step of 0.2 box widths (APSO\'s alpha0); aborted episodes score '
    '1 m s^2 because CMA-ES needs finite values.',
    '- **Converged solution**: RK4 with 4 steps per 1 ms period, the validated default '
    '(model.md: ITAE error <= 1e-6). **Coarse solvers**: explicit Euler (ode1) and RK4 (ode4) '
    'at 1 ms and 0.5 ms, the same `model.rates` (`PlantParameters(integrator=...)`, '
    '`n_substeps`).',
    '- **Dead volume** per chamber (not in the paper; our default 1e-4 m^3, model.md choice 2) '
    'is swept because it sets the hydraulic stiffness and so the stiffest eigenvalue a '
    'fixed-step solver must resolve.',
    '- **Valve dynamics and delay**: the 100 Hz second-order valve of model.md '
    '(`valve_dynamics=\'second_order\'`, 628 rad/s, damping 0.7) and a transport delay of 1 or 2 '
    'control periods between controller and valve (the plant\'s `loop_delay` = 1e-3 or 2e-3 s: '
    'the plant gets u_{k-d}).',
    '- **Test**: `test_study.py` runs `scripts/reproduce_paper.sh --quick` (5 s episodes, small '
    'grids) and asserts the tables\' structure and three physics facts: ITAE rises with X0 for '
    'the default gains; RK4 at 1 ms fails at 300e-5 m with 1e-4 m^3 of dead volume and at '
    '235e-5 m with half of it while the converged solver never fails; Euler at 1 ms fails at '
    '8e-5 m. The chattering metric\'s floor and fine threshold are tested in test_analysis.py.',
]


def _near(x0, tolerance=0.1):
    return x0 is not None and abs(x0 / sweep.PAPER_ONSET - 1.0) <= tolerance


def conclusion(results):
    """The verdict paragraph (list of str), worded from the run's numbers.

    A mechanism *fits the onset* when it is smooth at 8e-5 m and fails from an X0 within 10 % of
    229e-5 m: physically, a gain set of the search that chatters from there with the converged
    solver; numerically, a coarse solver (at some dead volume) that fails from there where the
    converged one does not. Both fitting is undetermined; the details say which also fits the
    timing of Fig. 16 (chattering 14-18 s, tracking again after 18 s).
    """
    like = results['tuning']['paper_like']
    flc_onset = _first_chattering(_rows(results, 'FLC (default)'))
    coarse = [r for r in results['solvers'] if r['solver'] != solvers.CONVERGED
              and r['gains'] == 'FLC (default)']
    fitting = [r for r in coarse if _near(r['onset'])]
    bounded = [r for r in fitting if set(r['kinds']) == {'chatters'}]
    physical = like['gains'] is not None and _near(like['onset'])
    like_large = _row_at(results, 'paper-like FLC', sweep.PAPER_TUNING_OPENING)
    # Fig. 16: the chattering ends at 18 s and the system tracks again.
    ends_at_18 = bool(like_large and like_large['chattering']
                      and abs(like_large['chattering'][-1][1] - 18.0) <= 0.5)
    aborts = [e['abort_time'] for e in results['solver_episodes']
              if e['gains'] == 'FLC (default)' and _near(e['x0']) and e['abort_time'] is not None]
    early = f'diverges by t = {_num(max(aborts))} s' if aborts else 'diverges'
    if physical and fitting and ends_at_18:
        word = ('**Undetermined between two candidates, with the physical one fitting more of '
                'the paper.** Both a physical limit cycle (aggressive gains on the leaky valve, '
                'converged solver) and a numerical instability (RK4 at a 1 ms fixed step, for a '
                'dead volume the paper does not give) start at the paper\'s 229e-5 m. The '
                'physical one also chatters late in the return stroke and stops at 18 s, as '
                f'Fig. 16 does; the numerical one, in this model, {early} instead (whether a '
                'Simulink model with pressure limits would turn that into a bounded chattering '
                'cannot be decided without the paper\'s model).'
                if not bounded else
                '**Undetermined**: a physical limit cycle and a coarse solver\'s chattering both '
                'start at the paper\'s 229e-5 m.')
    elif physical and fitting:
        word = ('**Undetermined**: a physical limit cycle and a coarse solver both fail from the '
                'paper\'s 229e-5 m, and neither reproduces Fig. 16\'s timing.')
    elif physical:
        word = ('**Most likely physical** (a limit cycle of aggressive gains on the leaky valve), '
                '**but not proven**: the converged model chatters from 229e-5 m with suitable '
                'gains, while no coarse solver studied fails there.')
    elif fitting:
        word = ('**Most likely a numerical artefact**: a coarse fixed-step solver fails from near '
                '229e-5 m where the converged solution does not, and no gain set of the search '
                'chatters from there physically.')
    else:
        word = ('**Undetermined**: neither mechanism reproduces an onset within 10 % of '
                '229e-5 m.')
    lines = [word, '']
    openings = [r['x0'] for r in _rows(results, 'FLC (default)')]
    lines.append('- Our default gains are smooth over the whole sweep with the converged solver ('
                 + (f'first chattering at {_x0(flc_onset)} m' if flc_onset else
                    f'no chattering up to {_x0(max(openings))} m')
                 + '), so the paper\'s FLC is not ours; its gains are not published.')
    if like['gains'] is not None:
        spans = _spans(like_large['chattering']) if like_large else '-'
        fine = _spans(like_large['fine_chattering']) if like_large else '-'
        lines.append(f'- Physical: the paper-like FLC (KI, KP, KU) = '
                     f'({like["gains"][0]:.4g} 1/m, {like["gains"][1]:.4g} s/m, '
                     f'{like["gains"][2]:.4g} V) tracks at 8e-5 m (Fig. 15) and chatters from '
                     f'X0 = {_x0(like["onset"])} m (screened onset). At 235e-5 m its command '
                     f'chatters {spans} s ({fine} s counting swings from '
                     f'{sweep.FINE_AMPLITUDE * 1e3:g} mV), against the paper\'s 14-18 s: the '
                     'return-stroke interval ends near 18 s like the paper\'s, the other ends at '
                     '8 s, where the paper\'s "deflection" begins. The onset is a property of '
                     f'the gains: of the {like["admissible"]} grid sets that track at 8e-5 m, '
                     + ', '.join(f'{v} start chattering at {float(k) * 1e5:g}e-5 m'
                                 if k != 'never' else f'{v} never do'
                                 for k, v in like['onset_histogram'].items()) + '.')
    rk4 = sorted((r for r in coarse if r['solver'] == 'RK4 1 ms' and r['onset'] is not None),
                 key=lambda r: r['dead_volume'])
    if rk4:
        closest = min(rk4, key=lambda r: abs(math.log(r['onset'] / sweep.PAPER_ONSET)))
        when = [e for e in results['solver_episodes'] if e['solver'] == 'RK4 1 ms'
                and e['gains'] == 'FLC (default)' and e['dead_volume'] == closest['dead_volume']]
        how = {'stroke_limit': 'diverges and leaves the stroke', 'diverged': 'diverges',
               'error_limit': 'diverges past the error limit'}
        at = (f'; it {how.get(when[0]["status"], when[0]["status"])} at t = '
              f'{_num(when[0]["abort_time"])} s' if when and when[0]['abort_time'] is not None
              else '')
        total = 0.3 * 2.97e-3 + 2 * closest['dead_volume']
        lines.append('- Numerical: RK4 at 1 ms (default gains) fails from an X0 that grows with '
                     'the dead volume: ' + ', '.join(f'{r["dead_volume"] * 1e4:g}e-4 m^3 -> '
                                                    f'{_x0(r["onset"])} m' for r in rk4)
                     + f'. With {closest["dead_volume"] * 1e4:g}e-4 m^3 per chamber (total oil '
                     f'volume {total * 1e3:.2f}e-3 m^3, against Table 2\'s V_t = 0.89e-3 m^3) it '
                     f'fails from {_x0(closest["onset"])} m{at}: the leakage conductance '
                     'K X0 / (2 sqrt(dp)) into the smallest chamber makes an eigenvalue that '
                     'leaves RK4\'s stability region at h = 1 ms. RK4 at 0.5 ms and the '
                     'converged solver never fail in the sweep.')
    euler = [r for r in coarse if r['solver'] == 'Euler 1 ms']
    if euler and all(r['onset'] is not None and r['onset'] <= 8e-5 for r in euler):
        lines.append('- Explicit Euler at 1 ms fails at 8e-5 m for every dead volume, and at '
                     '0.5 ms it fails at the small openings and works at the large ones (the '
                     'lightly damped hydraulic mode at small X0 is outside its stability '
                     'region): neither could have produced Fig. 15 followed by Fig. 16.')
    return lines


def write_report(results, out_dir, scenario):
    """Write ``out_dir/paper.md`` and the figures; returns the markdown path."""
    paths = figures.write_all(results, scenario, out_dir)
    main, variants = sweep_section(results)
    solver_table, solver_episodes = solver_section(results)
    config = results['config']
    like = results['tuning']['paper_like']
    rel = {k: os.path.relpath(v, out_dir) for k, v in paths.items()}
    text = [
        '# Reproducing Wonohadidjojo, Kothapalli & Hassan 2013',
        '',
        'Generated by `scripts/reproduce_paper.sh` from its `results.json`; do not edit by hand '
        '(regenerate, or change `study/report.py`). Every episode is the '
        'project\'s ROS-free closed loop (`ehas_pso_tuner.episode`: fuzzy PI at 1 kHz, default '
        'excavator scenario'
        + (f', {config["duration"]} s' if config['duration'] else ', 20 s') + ', plant of '
        '[model.md](model.md)); batches go through `episode.run_episode_batch` and '
        '`fitness.BatchEvaluator`, swarms through `apso`.',
        '',
        '## Verdict: where the paper\'s chattering comes from',
        '',
        *conclusion(results),
        '',
        'The evidence is in the sections below; every number here is from the run that '
        'generated this page.',
        '',
        '## The run',
        '',
        '```',
        'scripts/reproduce_paper.sh [--out DIR] [--quick] [--paper-budget]',
        '```',
        '',
        'It writes `results.json` (every row of every part), `paper.md` and `paper_figures/` into '
        '`--out` (default `out/paper-<UTC time>`) and prints every phase with an ETA. '
        '`python -m study.report RESULTS.json DIR` writes the page again from a '
        'finished run (`DIR = docs` for this page; `results.json` itself is not committed).',
        '',
        f'This page: run `{config["name"]}`, {results["wall_s"] / 60:.1f} min of wall time '
        f'({results.get("cpu_s", 0.0) / 60:.1f} min of CPU over all threads, so about '
        f'{results.get("cpu_s", 0.0) / 120:.1f} min on two idle cores), 1-min load average '
        f'{results["load_average"][0]:.1f} at the start and {results["load_average_end"][0]:.1f} '
        'at the end on the shared 2-core machine (other jobs running). Phases (wall s): '
        + ', '.join(f'{name} {value:.0f}' for name, value in results['phases_s'].items())
        + '.',
        '',
        *DESIGN,
        '',
        '## Gain sets',
        '',
        gains_section(results),
        '',
        f'Paper-like search: {like["candidates"]} gain sets (KI x KP x KU grid) at X0 = '
        f'{", ".join(_x0(x) for x in config["search_openings"])} m; a set "chatters" at an X0 '
        f'when its command total variation exceeds {sweep.CHATTER_TV_RATIO:g} x that of the '
        'default gains there or the episode aborts.',
        '',
        '## X0 sweep',
        '',
        f'![ITAE and command total variation against X0]({rel["sweep"]})',
        '',
        main,
        '',
        '### Valve dynamics and transport delay',
        '',
        variants,
        '',
        '## Figs 15-17 side by side',
        '',
        f'![Figs 15-17]({rel["paper"]})',
        '',
        paper_table(results),
        '',
        '## Where the chattering comes from: coarse fixed-step solvers and the dead volume',
        '',
        f'![first failing X0 against dead volume]({rel["solvers"]})',
        '',
        'A coarse run "fails" at an X0 when it aborts (diverged, stroke or error limit) or its '
        f'command total variation exceeds {sweep.CHATTER_TV_RATIO:g} x the converged run\'s.',
        '',
        solver_table,
        '',
        'First failure of each coarse solver at its onset:',
        '',
        solver_episodes,
        '',
        '### Evidence',
        '',
        *verdict(results),
        '',
        '## Robust tuning',
        '',
        robust_section(results),
        '',
        *robust_findings(results),
        '',
        '## Optimisers on the same budget',
        '',
        f'{config["comparison_particles"]} x {config["comparison_iterations"]} episodes per run, '
        f'{config["comparison_seeds"]} seeds, plain ITAE at 235e-5 m, the tuner\'s default '
        'search box.',
        '',
        f'![optimiser convergence]({rel["optimisers"]})',
        '',
        optimiser_section(results),
        '',
        '## Chattering metric',
        '',
        'Reversal threshold: `min_amplitude` when given, else 1 % of the command\'s range but '
        f'at least `amplitude_floor` = {DEFAULT_AMPLITUDE_FLOOR * 1e3:g} mV. The column '
        f'"chattering at {sweep.FINE_AMPLITUDE * 1e3:g} mV" uses `min_amplitude` = '
        f'{sweep.FINE_AMPLITUDE:g} V.',
    ]
    if 'fine' in rel:
        text += ['', f'![small converged chattering]({rel["fine"]})']
    path = os.path.join(out_dir, 'paper.md')
    with open(path, 'w') as stream:
        stream.write('\n'.join(text) + '\n')
    return path


def main(argv=None):
    """Regenerate paper.md and its figures from a results file; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('results', help='results.json of a study run')
    parser.add_argument('out_dir', help='directory for paper.md and paper_figures/')
    args = parser.parse_args(argv)
    from ehas_load_profile.scenario import ExcavatorScenario

    with open(args.results) as stream:
        results = json.load(stream)
    print(write_report(results, args.out_dir, ExcavatorScenario()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
