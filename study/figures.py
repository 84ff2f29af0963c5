"""Figures of the study (matplotlib Agg, small PNGs that docs/paper.md can carry)."""
import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ehas_plant.parameters import PlantParameters  # noqa: E402
from ehas_log import analysis  # noqa: E402
from study import solvers, sweep  # noqa: E402

DPI = 72
FINE_MV = sweep.FINE_AMPLITUDE * 1e3


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def sweep_figure(rows, path):
    """ITAE and command total variation against X0 for every gain set (static valve)."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    for label in dict.fromkeys(r['gains'] for r in rows):
        mine = [r for r in rows if r['gains'] == label and r['variant'] == 'static valve']
        x0 = np.array([r['x0'] for r in mine]) * 1e5
        itae = np.array([np.nan if r['itae'] is None else r['itae'] for r in mine])
        top.semilogy(x0, itae, marker='.', label=label)
        bottom.semilogy(x0, [r['total_variation'] for r in mine], marker='.', label=label)
    for axes in (top, bottom):
        axes.axvline(sweep.PAPER_ONSET * 1e5, color='grey', linestyle=':', linewidth=1.0)
        axes.grid(True, which='both', alpha=0.3)
    top.set_ylabel('ITAE (m s$^2$)')
    bottom.set_ylabel('command total variation (V)')
    bottom.set_xlabel('leakage opening X0 (1e-5 m); dotted: the paper\'s onset 229e-5 m')
    top.legend(fontsize=8)
    top.set_title('X0 sweep, converged solver, static valve, 20 s excavator scenario')
    return _save(fig, path)


def paper_figures(gain_sets, scenario, duration, path, openings=(8e-5, 235e-5)):
    """The paper's Figs 15-17 side by side: position, error (um) and command with the
    chattering intervals shaded, one column per X0, every gain set overlaid."""
    fig, axes = plt.subplots(3, len(openings), figsize=(11.0, 8.0), sharex=True)
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for column, x0 in enumerate(openings):
        notes = []
        for index, (label, gains) in enumerate(gain_sets.items()):
            color = colors[index % len(colors)]
            result, row = sweep.run_row(PlantParameters(leakage_opening=x0), gains, scenario,
                                        duration)
            n = result.steps
            t = result.time[:n]
            itae = 'inf' if row['itae'] == float('inf') else f'{row["itae"]:.3g}'
            axes[0, column].plot(t, result.position[:n], color=color,
                                 label=f'{label}, ITAE {itae} m s$^2$')
            axes[1, column].plot(t, 1e6 * result.error[:n], color=color, linewidth=0.8)
            axes[2, column].plot(t, result.command[:n], color=color, linewidth=0.8)
            for start, end in row['chattering']:
                for r in (1, 2):
                    axes[r, column].axvspan(start, end, color=color, alpha=0.15, linewidth=0)
            spans = ', '.join(f'{a:.1f}-{b:.1f} s' for a, b in row['chattering'])
            notes.append(f'{label}: {spans or "no chattering detected"}')
        axes[0, column].plot(t, result.reference[:n], color='k', linestyle='--', linewidth=0.8,
                             label='reference')
        axes[0, column].set_title(f'X0 = {x0 * 1e5:g}e-5 m')
        axes[0, column].legend(fontsize=7)
        axes[2, column].text(0.01, 0.02, '\n'.join(notes), transform=axes[2, column].transAxes,
                             fontsize=7, va='bottom')
        axes[0, column].set_ylabel('position (m)')
        axes[1, column].set_ylabel('error (um)')
        axes[2, column].set_ylabel('valve command (V)')
        axes[2, column].set_xlabel('time (s)')
    return _save(fig, path)


def solver_figure(rows, path, gains_label):
    """First failing X0 of every coarse solver against the dead volume (one gain set)."""
    fig, axes = plt.subplots(figsize=(7.5, 4.0))
    for solver in solvers.SOLVERS:
        if solver == solvers.CONVERGED:
            continue
        mine = sorted((r for r in rows if r['gains'] == gains_label and r['solver'] == solver),
                      key=lambda r: r['dead_volume'])
        volumes = [1e4 * r['dead_volume'] for r in mine]
        onsets = [np.nan if r['onset'] is None else 1e5 * r['onset'] for r in mine]
        axes.plot(volumes, onsets, marker='o', label=solver)
    axes.axhline(sweep.PAPER_ONSET * 1e5, color='grey', linestyle=':', label='paper: 229e-5 m')
    axes.set_xlabel('dead volume per chamber (1e-4 m$^3$)')
    axes.set_ylabel('first failing X0 (1e-5 m)')
    axes.set_title(f'{gains_label}: where a coarse fixed-step solver first fails')
    axes.grid(True, alpha=0.3)
    axes.legend(fontsize=8)
    return _save(fig, path)


def optimiser_figure(runs, path):
    """Convergence (best ITAE per iteration, median and range over seeds) and final values."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(10.0, 4.0))
    algorithms = list(dict.fromkeys(r['algorithm'] for r in runs))
    for algorithm in algorithms:
        curves = np.array([r['curve'] for r in runs if r['algorithm'] == algorithm], dtype=float)
        iterations = np.arange(1, curves.shape[1] + 1)
        line, = left.semilogy(iterations, np.median(curves, axis=0), label=algorithm)
        left.fill_between(iterations, curves.min(axis=0), curves.max(axis=0),
                          color=line.get_color(), alpha=0.2)
    left.set_xlabel('iteration (25 episodes each)')
    left.set_ylabel('best ITAE so far (m s$^2$)')
    left.legend()
    left.grid(True, which='both', alpha=0.3)
    values = [[r['best_fitness'] for r in runs if r['algorithm'] == a] for a in algorithms]
    right.boxplot(values)
    right.set_xticks(range(1, len(algorithms) + 1), algorithms)
    right.set_yscale('log')
    right.set_ylabel('best ITAE of a run (m s$^2$)')
    right.grid(True, which='both', alpha=0.3)
    return _save(fig, path)


def chattering_detail(result, row, path, title):
    """Command of one run around its first fine chattering interval (the few-mV cycle)."""
    fig, axes = plt.subplots(figsize=(7.5, 3.0))
    n = result.steps
    interval = (row['fine_chattering'] or row['chattering'] or [[0.0, 1.0]])[0]
    middle = 0.5 * (interval[0] + interval[1])
    window = (result.time[:n] >= middle - 0.05) & (result.time[:n] <= middle + 0.05)
    detrended = result.command[:n] - analysis.moving_average(result.time[:n],
                                                             result.command[:n], 0.1)
    axes.plot(result.time[:n][window], 1e3 * detrended[window], marker='.', markersize=3)
    axes.set_xlabel('time (s)')
    axes.set_ylabel('command minus 0.1 s mean (mV)')
    axes.set_title(title, fontsize=8)
    axes.grid(True, alpha=0.3)
    return _save(fig, path)


def write_all(results, scenario, out_dir):
    """Every figure of the study into ``out_dir/paper_figures``; returns name -> path."""
    directory = os.path.join(out_dir, 'paper_figures')
    os.makedirs(directory, exist_ok=True)
    gain_sets = {k: tuple(v) for k, v in results['gain_sets'].items()}
    duration = results['config']['duration']
    side = {k: v for k, v in gain_sets.items() if not k.startswith('robust')}
    paths = {
        'sweep': sweep_figure(results['sweep'], os.path.join(directory, 'x0_sweep.png')),
        'paper': paper_figures(side, scenario, duration,
                               os.path.join(directory, 'figs_15_17.png')),
        'solvers': solver_figure(results['solvers'], os.path.join(directory, 'solvers.png'),
                                 'FLC (default)'),
        'optimisers': optimiser_figure(results['comparison'],
                                       os.path.join(directory, 'optimisers.png')),
    }
    fine = [r for r in results['sweep'] if r['fine_chattering'] and not r['chattering']
            and r['variant'] == 'static valve']
    if fine:
        chosen = max(fine, key=lambda r: r['x0'])
        result, row = sweep.run_row(PlantParameters(leakage_opening=chosen['x0']),
                                    tuple(chosen['gain_values']), scenario, duration)
        spans = ', '.join(f'{a:.2f}-{b:.2f} s' for a, b in row['fine_chattering'])
        paths['fine'] = chattering_detail(
            result, row, os.path.join(directory, 'fine_chattering.png'),
            f'{chosen["gains"]} at X0 = {chosen["x0"] * 1e5:g}e-5 m, median swing '
            f'{1e3 * row["fine_amplitude"]:.1f} mV\nchattering at {FINE_MV:g} mV: {spans}')
    return paths
