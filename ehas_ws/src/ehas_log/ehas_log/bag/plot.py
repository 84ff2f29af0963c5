"""Figures of recorded runs equivalent to the paper's Figs 14-17, several runs overlaid.

Usage: ``scripts/plot FILE [FILE ...] [-o DIR] [--namespace NS] [--episode N] [--labels ...]``

Writes five PNGs: ``load.png`` (Fig 14, load force), ``position.png`` (Figs 15-17, piston position
against the reference), ``error.png`` (tracking error, um), ``error_zoom.png`` (1 s around the
largest error) and ``valve_command.png`` (servo-valve command). The detected chattering
intervals of each run's command (analysis.chattering) are shaded on the error and command plots
and listed ("no chattering detected" otherwise). Legends come from ``--labels``, else the
``label`` setting of the log's ``ehas`` metadata, else the file name, followed by the run's ITAE.
"""
import argparse
import os
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ehas_log import analysis  # noqa: E402
from ehas_log.errors import LogError  # noqa: E402

FIGURES = ('load', 'position', 'error', 'error_zoom', 'valve_command')


def _label(series, explicit):
    if explicit:
        return explicit
    return str(series.settings.get('label') or series.label)


def _itae_text(run):
    rows = run.complete()
    return f'ITAE {analysis.itae(run.time[rows], run.error[rows]):.4g} m s^2'


def _opening_text(runs):
    values = [run.settings.get('leakage_opening') for run in runs]
    openings = sorted({float(v) for v in values
                       if isinstance(v, (int, float)) and not isinstance(v, bool)})
    return (', X0 = ' + ', '.join(f'{x0:g} m' for x0 in openings)) if openings else ''


def plot_runs(runs, output_dir, dpi=120, shade_chattering=True, zoom_window=1.0):
    """Write the figures for ``runs`` (list of :class:`analysis.LogSeries`).

    ``error.png`` is in micrometres, ``error_zoom.png`` shows ``zoom_window`` seconds around the
    largest error of any run (the runs lie on top of each other at the scale of the stroke).
    Legends carry each run's ITAE, titles the leakage opening X0 of the logs' metadata; the
    command's chattering intervals are shaded and listed, or "no chattering detected" is said.

    Returns
    -------
    list of str
        Paths of the PNG files, in :data:`FIGURES` order.
    """
    if not runs:
        raise analysis.AnalysisError('plot_runs needs at least one run')
    os.makedirs(output_dir, exist_ok=True)
    figures = {name: plt.subplots(figsize=(8.0, 4.0)) for name in FIGURES}
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    notes = []
    shaded_any = False
    peak = (0.0, None)
    for index, run in enumerate(runs):
        color = colors[index % len(colors)]
        label = f'{run.label} ({_itae_text(run)})'
        rows = run.complete()
        figures['load'][1].plot(run.time, run.load, color=color, label=run.label)
        axes = figures['position'][1]
        axes.plot(run.time, run.position, color=color, label=f'{label}: position')
        axes.plot(run.time, run.reference, color=color, linestyle='--', linewidth=1.0,
                  label=f'{run.label}: reference')
        for name in ('error', 'error_zoom'):
            figures[name][1].plot(run.time, 1e6 * run.error, color=color, label=label)
        figures['valve_command'][1].plot(run.time, run.command, color=color, label=label)
        largest = int(np.argmax(np.abs(run.error[rows]))) + rows.start
        if abs(run.error[largest]) > peak[0]:
            peak = (abs(run.error[largest]), float(run.time[largest]))
        if shade_chattering:
            report = analysis.chattering(run.time[rows], run.command[rows])
            shaded_any = shaded_any or bool(report.intervals)
            for interval in report.intervals:
                for name in ('error', 'error_zoom', 'valve_command'):
                    figures[name][1].axvspan(interval.start, interval.end, color=color,
                                             alpha=0.15, linewidth=0)
            spans = ', '.join(f'{i.start:.2f}-{i.end:.2f} s' for i in report.intervals)
            notes.append(f'{run.label}: {spans or "no chattering detected"}')
    opening = _opening_text(runs)
    shaded = ' (shaded: chattering)' if shaded_any else ''
    titles = {
        'load': ('Load force (Fig. 14)', 'load force F_L (N)'),
        'position': (f'Piston position and reference (Figs. 15-17){opening}', 'position (m)'),
        'error': (f'Tracking error r - y{opening}{shaded}', 'error (um)'),
        'error_zoom': (f'Tracking error around its largest value{opening}', 'error (um)'),
        'valve_command': (f'Servo-valve command{opening}{shaded}', 'command u (V)'),
    }
    if peak[1] is not None:
        figures['error_zoom'][1].set_xlim(peak[1] - zoom_window / 2, peak[1] + zoom_window / 2)
    paths = []
    for name in FIGURES:
        figure, axes = figures[name]
        title, ylabel = titles[name]
        axes.set_title(title, fontsize='medium')
        axes.set_xlabel('time (s)')
        axes.set_ylabel(ylabel)
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize='small')
        if notes and name in ('error', 'valve_command'):
            axes.text(0.01, 0.02, '\n'.join(notes), transform=axes.transAxes, fontsize='small',
                      va='bottom')
        figure.tight_layout()
        path = os.path.join(output_dir, f'{name}.png')
        figure.savefig(path, dpi=dpi)
        plt.close(figure)
        paths.append(path)
    return paths


def main(argv=None):
    """Entry point of ``scripts/plot``; returns the exit code."""
    parser = argparse.ArgumentParser(prog='plot', description=__doc__.splitlines()[0])
    parser.add_argument('files', nargs='+', help='logs to overlay (.mcap files or rosbag2 bag '
                        'directories)')
    parser.add_argument('-o', '--output-dir', default='.', help='directory for the PNGs')
    parser.add_argument('--labels', nargs='+', help='legend label per file')
    parser.add_argument('--namespace', default='', help='graph namespace of the topics')
    parser.add_argument('--episode', type=int, help='episode number (default: the last)')
    parser.add_argument('--no-chattering', action='store_true',
                        help='do not shade the chattering intervals')
    parser.add_argument('--recover', action='store_true', help='plot what damaged files hold')
    args = parser.parse_args(argv)
    if args.labels and len(args.labels) != len(args.files):
        parser.error(f'--labels has {len(args.labels)} labels for {len(args.files)} files')
    try:
        # Before the logs are loaded (seconds each): a bad -o fails at once.
        os.makedirs(args.output_dir, exist_ok=True)
    except OSError as error:
        print(f'plot: -o {args.output_dir!r}: cannot create the output directory '
              f'({error.strerror})', file=sys.stderr)
        return 2
    try:
        runs = []
        for index, path in enumerate(args.files):
            series = analysis.load_log(path, args.namespace, args.episode, recover=args.recover)
            label = _label(series, args.labels[index] if args.labels else None)
            if series.gaps:
                print(f'plot: warning: {path} lost states in {len(series.gaps)} gap(s), first '
                      f'{series.gaps[0][0]:.3f}-{series.gaps[0][1]:.3f} s; curves and chattering '
                      'there are not trustworthy', file=sys.stderr)
            runs.append(analysis.replace_label(series, label))
        for path in plot_runs(runs, args.output_dir, shade_chattering=not args.no_chattering):
            print(path)
    except LogError as error:
        print(f'plot: {error}', file=sys.stderr)
        return 2
    except OSError as error:
        print(f'plot: cannot write the figures to {args.output_dir!r} ({error.strerror})',
              file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
