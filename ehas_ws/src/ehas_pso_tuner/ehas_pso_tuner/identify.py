"""``identify``: plant parameters from recorded episodes (MCAP logs), for the plant and the tuner.

::

    identify LOG.mcap [LOG2.mcap ...] [--params NAME,...] [--out DIR] [--namespace NS]
             [--episode N] [--initial PLANT.yaml] [--starts N] [--max-evaluations N]

Each log (a bare MCAP file or a rosbag2 bag directory: the graph client's episode log,
``scripts/run_sim.sh --episode --record FILE`` or ``scripts/record``) gives one experiment of
:func:`ehas_plant.identification.identify`: the valve command (``actuator/valve_command``), the
position (``actuator/state``), the load (``scenario/load``) and, when the log holds them for
every period, the chamber pressures (``actuator/diagnostics``), on the control grid
``t_k = t_0 + k T`` or on the plant's ticks. A lockstep (sim) log is on that grid already. A
realtime log of the plant node with its diagnostics in every period carries what each of the
plant's ticks integrated (``tick_duration``, ``tick_substeps``, ``applied_command``,
``applied_load``) and is replayed on those ticks, so the replay sees the input the plant saw.
Any other realtime log (a driver's, decimated diagnostics) is stamped by wall time only, so the
position and pressures are interpolated onto the grid and the command and load held (zero-order
hold of each command from the stamp of the sample it answers: the loop's latency is part of the
fitted loop delay). The first sample is the mean of the samples at rest
before the reference (or the command) first moves, so that one sample's noise does not offset
the whole replay. The logs share the parameters.

DIR (default ``identification``) receives ``identified_plant.yaml`` (a parameter file for the
plant node and the tuner), ``identification.yaml`` (estimates, standard errors, correlations,
fits, cost, the logs' sha256), ``uncertainty.yaml`` (the identified plant and its uncertainty set
as tuning settings) and ``fit.png`` (:mod:`ehas_pso_tuner.identification_outputs`). Exit codes:
0 identified (also when some parameters are not identifiable: each gets one line), 1 the fit
did not converge (nothing written), 2 bad input (one line naming it and what is allowed).
"""
import argparse
import hashlib
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ehas_graph import parameter_files
from ehas_log.analysis import TICK_NAMES
from ehas_log.errors import LogError
from ehas_plant.errors import PlantError
from ehas_plant.identification import (DEFAULT_PARAMETER_NAMES, MINIMUM_DURATION, Experiment,
                                       identifiable_names, identify)
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.identification_outputs import write_outputs

PROG = 'identify'
EXIT_CODES = ('exit codes: 0 identified, 1 the fit did not converge (nothing written), 2 bad '
              'input')
#: Topics a log must hold (relative to the graph's namespace) and what each gives.
NEEDED_TOPICS = {'actuator/state': 'the position', 'actuator/valve_command': 'the valve command',
                 'scenario/load': 'the load'}
DIAGNOSTICS_TOPIC = 'actuator/diagnostics'
PRESSURES = ('chamber1_pressure', 'chamber2_pressure')
#: A command within this fraction of its largest magnitude counts as saturated; a log saturated
#: in more than SATURATED_FRACTION of its periods excites nothing but the flow at full opening.
SATURATION_MARGIN = 1e-3
SATURATED_FRACTION = 0.99
#: Diagnostics count as recorded in every period when the log holds at least this fraction of
#: one per state.
EVERY_PERIOD_FRACTION = 0.9
#: A command below this fraction of its largest magnitude counts as at rest (the first sample).
REST_COMMAND_FRACTION = 0.02
#: A realtime log's gap (periods the plant or driver missed, or samples the recorder lost)
#: longer than this many periods is refused: the command held across it is a guess. Shorter
#: ones are interpolated and reported; a loaded machine stalls a process for tens of ms.
MAX_GAP_PERIODS = 50
#: A realtime log is replayed on the plant's ticks when at least this fraction of its intervals
#: between states has the tick that made it (the others are estimated from the stamps).
TICK_FRACTION = 0.9


class IdentifyInputError(TunerError):
    """Bad input to the command line (exit code 2): a file, a log or an option."""


def _log(message):
    print(f'{PROG}: {message}', flush=True)


def _topic(label, topics, relative, namespace):
    """The log's absolute name of ``relative`` in ``namespace`` ('' finds it in any one), or
    None."""
    wanted = '/' + '/'.join(p for p in (namespace.strip('/'), relative) if p)
    if wanted in topics or namespace:
        return wanted if wanted in topics else None
    matches = sorted(t for t in topics if t.endswith('/' + relative))
    if len(matches) > 1:
        raise IdentifyInputError(f'{label}: {relative} is in several namespaces {matches}; '
                                 f'choose one with --namespace')
    return matches[0] if matches else None


def _check_topics(path, reader, namespace):
    """Raise IdentifyInputError naming the topics the log lacks; return the diagnostics' name."""
    topics = reader.topics
    missing = []
    for relative, purpose in NEEDED_TOPICS.items():
        found = _topic(path, topics, relative, namespace)
        if found is None or reader.message_counts.get(found, 0) == 0:
            missing.append(f'{relative} ({purpose})')
    if missing:
        raise IdentifyInputError(
            f'{path}: no {", ".join(missing)}; identify needs a log with '
            f'{", ".join(NEEDED_TOPICS)} (namespace {namespace!r}); the log has '
            f'{sorted(topics) or "no topics"}')
    return _topic(path, topics, DIAGNOSTICS_TOPIC, namespace)


def _control_period(series):
    status = series.settings.get('episode_status') or {}
    period = status.get('control_period')
    if period:
        return float(period)
    steps = np.diff(series.stamp_ns)
    return float(np.median(steps)) * 1e-9 if steps.size else math.nan


def _on_grid(series, period):
    """The complete rows of a log on the grid ``t_0 + k T``: lockstep as is, realtime resampled.

    Returns
    -------
    dict
        ``commands``, ``loads``, ``position``, ``reference`` and the pressures (arrays, NaN
        where the log has none), and ``resampled`` (bool).
    """
    known = np.isfinite(series.position) & np.isfinite(series.command) & np.isfinite(series.load)
    if not known.any():
        raise IdentifyInputError(f'{series.label}: no period has position, command and load; '
                                 f'identify needs the three recorded together')
    first = int(np.argmax(known))
    last = known.size - int(np.argmax(known[::-1]))
    rows = slice(first, last)
    if not known[rows].all():
        hole = first + int(np.argmin(known[rows]))
        raise IdentifyInputError(f'{series.label}: the command, position or load is missing at '
                                 f't = {series.time[hole]:g} s within the record; identify '
                                 f'needs them in every period')
    time_s = series.time[rows]
    columns = {'commands': series.command[rows], 'loads': series.load[rows],
               'position': series.position[rows], 'reference': series.reference[rows]}
    for name in PRESSURES:
        columns[name] = series.diagnostics[name][rows]
    steps = np.diff(time_s)
    if steps.size and np.all(np.abs(steps - period) < 1e-6 * period):
        return dict(columns, resampled=False, gaps=0, longest_gap=0.0)
    if steps.size and steps.max() > MAX_GAP_PERIODS * period:
        k = int(np.argmax(steps))
        raise IdentifyInputError(
            f'{series.label}: {steps[k]:.3g} s without a state at t = {time_s[k]:g} s (more than '
            f'{MAX_GAP_PERIODS} periods of {period:g} s); identify needs a record without such '
            f'gaps (cut the log, or pass the episode without it with --episode)')
    gaps = steps > 1.5 * period
    grid = time_s[0] + period * np.arange(int(math.floor((time_s[-1] - time_s[0]) / period
                                                         + 1e-9)) + 1)
    held = np.searchsorted(time_s, grid + 1e-9 * period, side='right') - 1
    resampled = {name: columns[name][held] for name in ('commands', 'loads', 'reference')}
    for name in ('position',) + PRESSURES:
        resampled[name] = np.interp(grid, time_s, columns[name])
    return dict(resampled, resampled=True, gaps=int(gaps.sum()),
                longest_gap=float(steps.max()) if steps.size else 0.0)


def _on_ticks(series, period):
    """The rows of a realtime log on the plant's own ticks, or None if too few are recorded.

    Row k is a state; interval k (row k to row k + 1) is what the tick of row k + 1 integrated,
    when the tick numbers are consecutive. An interval without its tick (a diagnostics or state
    message lost on the way) is estimated: the stamps' difference, the command and load of the
    later tick (else held), as many substeps as the ticks take for that time.

    Returns
    -------
    dict or None
        As :func:`_on_grid`, with ``tick_durations`` (s), ``tick_substeps``, ``estimated``
        (intervals estimated) and ``longest_gap`` (s, the longest interval).
    """
    ticks = series.ticks
    if not ticks or series.position.size < 2:
        return None
    number = ticks['tick']
    exact = np.isfinite(number[1:]) & (number[1:] - number[:-1] == 1.0)
    if exact.mean() < TICK_FRACTION:
        return None
    durations = ticks['tick_duration'][1:].copy()
    substeps = ticks['tick_substeps'][1:].copy()
    commands = ticks['applied_command'][1:].copy()
    loads = ticks['applied_load'][1:].copy()
    stamp_steps = np.diff(series.stamp_ns) * 1e-9
    substep = float(np.median(durations[exact] / substeps[exact]))
    for k in np.flatnonzero(~exact):
        durations[k] = stamp_steps[k]
        substeps[k] = max(1, math.ceil(durations[k] / substep - 1e-9))
        for values in (commands, loads):
            if not np.isfinite(values[k]):
                values[k] = values[k - 1] if k else 0.0
    if (~exact).any() and durations[~exact].max() > MAX_GAP_PERIODS * period:
        k = int(np.flatnonzero(~exact)[np.argmax(durations[~exact])])
        raise IdentifyInputError(
            f'{series.label}: {durations[k]:.3g} s without a state or its tick record at t = '
            f'{series.time[k]:g} s (more than {MAX_GAP_PERIODS} periods of {period:g} s); '
            f'identify needs a record without such gaps (cut the log, or pass the episode '
            f'without it with --episode)')
    # The last state's interval is not replayed (no sample follows it).
    columns = {'commands': np.append(commands, commands[-1]),
               'loads': np.append(loads, loads[-1]),
               'tick_durations': np.append(durations, period),
               'tick_substeps': np.append(substeps, substeps[-1]),
               'position': series.position, 'reference': series.reference}
    for name in PRESSURES:
        columns[name] = series.diagnostics[name]
    return dict(columns, estimated=int((~exact).sum()), longest_gap=float(durations.max()))


def _rest_samples(columns):
    """Leading samples at rest: before the reference first moves and the command first acts."""
    commands = columns['commands']
    active = np.abs(commands) > REST_COMMAND_FRACTION * np.max(np.abs(commands))
    ends = [int(np.argmax(active))]
    reference = columns['reference']
    if np.all(np.isfinite(reference)):
        moved = np.abs(reference - reference[0]) > 0.0
        if moved.any():
            ends.append(int(np.argmax(moved)))
    return max(min(ends), 1)


def _check_excitation(label, commands, period):
    largest = float(np.max(np.abs(commands)))
    if largest == 0.0:
        raise IdentifyInputError(f'{label}: the valve command is 0 V throughout: nothing was '
                                 f'excited; identify needs an episode that moves the actuator '
                                 f'(e.g. the identification scenario)')
    saturated = np.abs(commands) >= (1.0 - SATURATION_MARGIN) * largest
    if saturated.mean() > SATURATED_FRACTION:
        raise IdentifyInputError(
            f'{label}: the valve command is saturated at +-{largest:g} V in '
            f'{100 * saturated.mean():.1f} % of the {commands.size} periods; identify needs a '
            f'command that leaves saturation (at most {100 * SATURATED_FRACTION:g} % of the '
            f'periods), e.g. the identification scenario under closed-loop control')
    if commands.size * period < MINIMUM_DURATION:
        raise IdentifyInputError(
            f'{label}: {commands.size} periods ({commands.size * period:g} s) with command, '
            f'position and load; identify needs at least {MINIMUM_DURATION:g} s')


def read_experiment(path, namespace='', episode=None):
    """One :class:`~ehas_plant.identification.Experiment` from a recorded episode.

    Parameters
    ----------
    path : str or pathlib.Path
        MCAP file or rosbag2 bag directory.
    namespace : str
        Graph namespace of the contract topics ('' finds them in any one namespace).
    episode : int, optional
        Episode number in ``episode/status`` (default the last one that started).

    Returns
    -------
    experiment : Experiment
    notes : list of str
        What was done to the log (resampled, the rest samples averaged, pressures used or why
        not), one line each.
    digest : str
        sha256 of the MCAP file (hex).

    Raises
    ------
    IdentifyInputError
        A missing or unreadable file, a log without the needed topics, too short, or with the
        command saturated or zero throughout.
    """
    # Imported here so that --help needs no rclpy (the reader deserialises with it).
    from ehas_log.analysis import load_log
    from ehas_log.bag import BagReader

    label = str(path)
    if not os.path.exists(path):
        raise IdentifyInputError(f'{label}: no such file or directory; identify needs MCAP logs '
                                 f'(files or rosbag2 bag directories) of recorded episodes')
    try:
        reader = BagReader(path)
        diagnostics = _check_topics(label, reader, namespace)
        series = load_log(path, namespace=namespace, episode=episode, label=label)
    except LogError as error:
        raise IdentifyInputError(f'{error}; identify needs readable MCAP logs (a damaged one '
                                 f'can be repaired with scripts/repair)') from None
    period = _control_period(series)
    if not period > 0.0:
        raise IdentifyInputError(f'{label}: {series.position.size} state(s): too short to tell '
                                 f'the control period; identify needs at least '
                                 f'{MINIMUM_DURATION:g} s')
    columns = _on_ticks(series, period)
    if columns is not None:
        notes = [f'{columns["commands"].size} ticks of the realtime plant '
                 f'({float(np.sum(columns["tick_durations"][:-1])):g} s), replayed on the '
                 f'ticks it integrated (actuator/diagnostics {", ".join(TICK_NAMES[1:])}), '
                 f'the longest {1e3 * columns["longest_gap"]:.3g} ms']
        if columns['estimated']:
            notes.append(f'{columns["estimated"]} interval(s) between states without their '
                         f'tick record (messages lost in recording): estimated from the stamps')
        ticks = {name: columns[name] for name in ('tick_durations', 'tick_substeps')}
    else:
        columns = _on_grid(series, period)
        notes = [f'{columns["commands"].size} periods of {period:g} s '
                 f'({columns["commands"].size * period:g} s)'
                 + (', resampled onto the control grid from wall-time stamps'
                    if columns['resampled'] else ', on the control grid (lockstep)')]
        if series.ticks:
            notes.append(f'not replayed on the plant\'s ticks: under {100 * TICK_FRACTION:g} % '
                         f'of the states have their tick record in actuator/diagnostics '
                         f'(record with the plant\'s diagnostics_decimation 1)')
        ticks = {}
    if columns.get('gaps'):
        notes.append(f'{columns["gaps"]} gap(s) of more than 1.5 periods between states, the '
                     f'longest {1e3 * columns["longest_gap"]:.3g} ms: position interpolated, '
                     f'command and load held across them')
    _check_excitation(label, columns['commands'], period)
    pressures = {}
    counts = reader.message_counts
    states = counts.get(_topic(label, reader.topics, 'actuator/state', namespace), 0)
    if diagnostics is not None and all(np.all(np.isfinite(columns[n])) for n in PRESSURES):
        # Decimated diagnostics (the plant's default: every 10th period) would be interpolated
        # across the hydraulic dynamics; a few samples lost on the way are not.
        if counts.get(diagnostics, 0) >= EVERY_PERIOD_FRACTION * states:
            pressures = {name: columns[name] for name in PRESSURES}
            notes.append('chamber pressures fitted (actuator/diagnostics in every period)')
        else:
            notes.append(f'chamber pressures not fitted: actuator/diagnostics has '
                         f'{counts.get(diagnostics, 0)} samples for {states} states '
                         f'(record with the plant\'s diagnostics_decimation 1 to fit them)')
    rest = _rest_samples(columns)
    position = columns['position'].copy()
    position[0] = np.mean(position[:rest])
    for name in pressures:
        pressures[name] = pressures[name].copy()
        pressures[name][0] = np.mean(pressures[name][:rest])
    notes.append(f'first sample: mean of {rest} sample(s) at rest')
    try:
        experiment = Experiment(period, columns['commands'], columns['loads'], position,
                                name=label, **pressures, **ticks)
    except PlantError as error:
        raise IdentifyInputError(str(error)) from None
    return experiment, notes, _sha256(reader.path)


def _sha256(path):
    digest = hashlib.sha256()
    with open(path, 'rb') as stream:
        for block in iter(lambda: stream.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def _parameter_names(text):
    names = tuple(name.strip() for name in text.split(',') if name.strip())
    allowed = identifiable_names()
    unknown = [name for name in names if name not in allowed]
    if unknown or not names:
        raise IdentifyInputError(f'--params {text}: {unknown or "no name"} not allowed; name '
                                 f'one or more of {", ".join(allowed)} (comma-separated)')
    return names


def _initial_parameters(path):
    """The plant to start from: Table 2 changed by a parameter file's ``/**`` or plant entry."""
    if path is None:
        return PlantParameters(), []
    try:
        with open(path) as stream:
            document = parameter_files.load(stream)
    except (OSError, ValueError) as error:
        raise IdentifyInputError(f'--initial {path}: {error}; use a plant parameter file '
                                 f'(/**: ros__parameters: {{field: value}})') from None
    values = {}
    for _, parameters in parameter_files.sections(document or {}):
        values.update(parameter_files.flatten(parameters))
    specs = PlantParameters.specs()
    ignored = sorted(set(values) - set(specs))
    try:
        plant = PlantParameters().replace(**{k: v for k, v in values.items() if k in specs})
    except PlantError as error:
        raise IdentifyInputError(f'--initial {path}: {error}') from None
    notes = [f'--initial {path}: not plant fields, ignored: {", ".join(ignored)}'] if ignored \
        else []
    return plant, notes


def _parser():
    parser = argparse.ArgumentParser(
        prog=PROG, epilog=EXIT_CODES,
        description='Plant parameters from recorded episodes (MCAP logs): an output-error fit '
                    'of the plant model to the recorded command, position, load and pressures '
                    '(docs/identification.md).')
    parser.add_argument('logs', nargs='+', metavar='LOG', help='MCAP file or bag directory')
    parser.add_argument('--params', metavar='NAME,...',
                        default=','.join(DEFAULT_PARAMETER_NAMES),
                        help='parameters to fit (default %(default)s); any of '
                             + ', '.join(identifiable_names()))
    parser.add_argument('--out', type=Path, metavar='DIR', default=Path('identification'),
                        help='output directory (default %(default)s)')
    parser.add_argument('--namespace', metavar='NS', default='',
                        help="graph namespace of the topics ('' finds them in any one)")
    parser.add_argument('--episode', type=int, metavar='N',
                        help='episode number in episode/status (default the last one)')
    parser.add_argument('--initial', metavar='PLANT.yaml',
                        help='plant parameter file to start from (default Table 2)')
    parser.add_argument('--starts', type=int, metavar='N', default=4,
                        help='fit starts (default %(default)s)')
    parser.add_argument('--max-evaluations', type=int, metavar='N', default=60,
                        help='evaluations per least-squares fit (default %(default)s)')
    return parser


def run(args):
    """Identify from ``args`` (parsed options); return the exit code."""
    names = _parameter_names(args.params)
    base, notes = _initial_parameters(args.initial)
    for note in notes:
        _log(note)
    experiments, digests = [], {}
    for path in args.logs:
        start = time.perf_counter()
        _log(f'reading {path}')
        experiment, notes, digest = read_experiment(path, args.namespace, args.episode)
        for note in notes:
            _log(f'{path}: {note}')
        _log(f'{path}: read in {time.perf_counter() - start:.1f} s')
        experiments.append(experiment)
        digests[str(path)] = digest
    _log(f'fitting {", ".join(names)} to {len(experiments)} log(s), {args.starts} start(s)')
    start = time.perf_counter()
    try:
        result = identify(experiments, parameter_names=names, initial_parameters=base,
                          n_starts=args.starts, max_evaluations=args.max_evaluations,
                          progress=_log)
    except PlantError as error:
        if 'did not converge' in str(error):
            print(f'{PROG}: {error}; nothing written to {args.out}', file=sys.stderr, flush=True)
            return 1
        raise IdentifyInputError(str(error)) from None
    seconds = time.perf_counter() - start
    _log(f'fitted in {seconds:.1f} s: cost {result.cost:.6g}, {result.iterations} iterations, '
         + ', '.join(f'{name} fit {value:.2f} %' for name, value in result.fit_percent.items()))
    for name in names:
        if result.identifiable[name]:
            _log(f'{name} = {result.estimates[name]:.6g} +- {result.standard_errors[name]:.3g}')
        else:
            _log(f'{name} is NOT identifiable from these logs: {result.reasons[name]} (not '
                 f'written; the plant file keeps its base value)')
    written = write_outputs(args.out, result, experiments, digests,
                            {'command_line': args.command_line,
                             'fit_wall_time_s': round(seconds, 3)})
    for path in written:
        _log(f'wrote {path}')
    return 0


def main(argv=None):
    """Run the command line; return the exit code (:data:`EXIT_CODES`)."""
    args = _parser().parse_args(argv)
    args.command_line = ' '.join([PROG] + list(sys.argv[1:] if argv is None else argv))
    try:
        return run(args)
    except (TunerError, PlantError) as error:
        print(f'{PROG}: {error}', file=sys.stderr, flush=True)
        return 2


if __name__ == '__main__':
    sys.exit(main())
