"""The reproduction study end to end (``scripts/reproduce_paper.sh --quick``) and its physics."""
import json
import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope='module')
def quick_study(tmp_path_factory):
    out = tmp_path_factory.mktemp('study') / 'quick'
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    proc = subprocess.run(['bash', str(REPO / 'scripts' / 'reproduce_paper.sh'), '--quick',
                           '--out', str(out)], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out, json.loads((out / 'results.json').read_text()), proc.stdout


def test_quick_study_writes_tables_figures_and_progress(quick_study):
    out, results, stdout = quick_study
    text = (out / 'paper.md').read_text()
    for heading in ('## Gain sets', '## X0 sweep', '### Valve dynamics and transport delay',
                    '## Figs 15-17 side by side', '## Where the chattering comes from',
                    '### Evidence', '## Robust tuning', '## Optimisers on the same budget',
                    '## Chattering metric'):
        assert heading in text
    for name in ('x0_sweep', 'figs_15_17', 'solvers', 'optimisers'):
        assert (out / 'paper_figures' / f'{name}.png').stat().st_size > 1000
    config = results['config']
    variants, gain_sets = 4, len(results['gain_sets'])
    assert len(results['sweep']) == variants * gain_sets * len(config['leakage_openings'])
    keys = {'gains', 'variant', 'x0', 'status', 'itae', 'max_error', 'overshoot',
            'steady_state_error', 'total_variation', 'chattering', 'fine_chattering'}
    assert all(keys <= set(row) for row in results['sweep'])
    runs = results['comparison']
    assert sorted({r['algorithm'] for r in runs}) == ['apso', 'cma', 'pso']
    assert all(len(r['curve']) == config['comparison_iterations'] for r in runs)
    # Best-so-far curves never rise.
    assert all(all(b <= a for a, b in zip(r['curve'], r['curve'][1:])) for r in runs)
    for phase in ('start-up', 'X0 sweep', 'solver study', 'optimiser comparison', 'paper.md'):
        assert phase in stdout


def test_itae_rises_with_x0_for_the_default_gains(quick_study):
    _, results, _ = quick_study
    rows = sorted((r for r in results['sweep'] if r['gains'] == 'FLC (default)'
                   and r['variant'] == 'static valve'), key=lambda r: r['x0'])
    itae = [r['itae'] for r in rows]
    assert all(r['status'] == 'ok' and not r['chattering'] for r in rows)
    assert all(b > a for a, b in zip(itae, itae[1:])), itae


def test_a_coarse_solver_fails_where_the_converged_one_does_not(quick_study):
    _, results, _ = quick_study
    rows = results['solvers']
    converged = [r for r in rows if r['solver'].startswith('converged')]
    assert converged and all(r['onset'] is None for r in converged)
    rk4 = {r['dead_volume']: r for r in rows if r['solver'] == 'RK4 1 ms'
           and r['gains'] == 'FLC (default)'}
    # The explicit integrators' stability limit falls with the chamber volume: RK4 at 1 ms
    # fails at 300e-5 m with 1e-4 m^3 of dead volume and already at 235e-5 m with half of it.
    assert rk4[1e-4]['onset'] == pytest.approx(300e-5)
    assert rk4[0.5e-4]['onset'] == pytest.approx(235e-5)
    euler = [r for r in rows if r['solver'] == 'Euler 1 ms' and r['gains'] == 'FLC (default)']
    assert all(r['onset'] == pytest.approx(8e-5) for r in euler)
