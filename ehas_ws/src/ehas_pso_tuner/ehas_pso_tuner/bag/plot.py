"""Figures of recorded runs equivalent to the paper's Figs 14-17, several runs overlaid.

Usage: ``scripts/plot FILE [FILE ...] [-o DIR] [--namespace NS] [--episode N] [--labels ...]``

Writes four PNGs: ``load.png`` (Fig 14, load force), ``position.png`` (Figs 15-17, piston position
against the reference), ``error.png`` (tracking error) and ``valve_command.png`` (servo-valve
command). The detected chattering intervals of each run's command (analysis.chattering) are
shaded on the error and command plots. Legends come from ``--labels``, else the ``label`` setting
of the log's ``ehas`` metadata, else the file name.
"""
import argparse
import os
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from ehas_pso_tuner import analysis  # noqa: E402
from ehas_pso_tuner.errors import TunerError  # noqa: E402

FIGURES = ('load', 'position', 'error', 'valve_command')


def _label(series, explicit):
    if explicit:
        return explicit
    return str(series.settings.get('label') or series.label)


def plot_runs(runs, output_dir, dpi=120, shade_chattering=True):
    """Write the four figures for ``runs`` (list of :class:`analysis.LogSeries`).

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
    for index, run in enumerate(runs):
        color = colors[index % len(colors)]
        figures['load'][1].plot(run.time, run.load, color=color, label=run.label)
        axes = figures['position'][1]
        axes.plot(run.time, run.position, color=color, label=f'{run.label}: position')
        axes.plot(run.time, run.reference, color=color, linestyle='--', linewidth=1.0,
                  label=f'{run.label}: reference')
        figures['error'][1].plot(run.time, run.error, color=color, label=run.label)
        figures['valve_command'][1].plot(run.time, run.command, color=color, label=run.label)
        if shade_chattering:
            rows = run.complete()
            report = analysis.chattering(run.time[rows], run.command[rows])
            for interval in report.intervals:
                for name in ('error', 'valve_command'):
                    figures[name][1].axvspan(interval.start, interval.end, color=color,
                                             alpha=0.15, linewidth=0)
    titles = {
        'load': ('Load force (Fig. 14)', 'load force F_L (N)'),
        'position': ('Piston position and reference (Figs. 15-17)', 'position (m)'),
        'error': ('Tracking error r - y (shaded: chattering)', 'error (m)'),
        'valve_command': ('Servo-valve command (shaded: chattering)', 'command u (V)'),
    }
    paths = []
    for name in FIGURES:
        figure, axes = figures[name]
        title, ylabel = titles[name]
        axes.set_title(title)
        axes.set_xlabel('time (s)')
        axes.set_ylabel(ylabel)
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize='small')
        figure.tight_layout()
        path = os.path.join(output_dir, f'{name}.png')
        figure.savefig(path, dpi=dpi)
        plt.close(figure)
        paths.append(path)
    return paths


def main(argv=None):
    """Entry point of ``scripts/plot``; returns the exit code."""
    parser = argparse.ArgumentParser(prog='plot', description=__doc__.splitlines()[0])
    parser.add_argument('files', nargs='+', help='.mcap logs to overlay')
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
    except TunerError as error:
        print(f'plot: {error}', file=sys.stderr)
        return 2
    except OSError as error:
        print(f'plot: cannot write the figures to {args.output_dir!r} ({error.strerror})',
              file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
