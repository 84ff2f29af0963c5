"""The main job (``scripts/run_demo.sh``): FLC against PSO-FLC, tuned for a rig and verified on one.

Steps: start the node graph (plant, fuzzy controller, load profile) in sim mode on an isolated
ROS domain, the plant holding each command back by the nominal loop delay (``--loop-delay``,
default one control period); run the default gains through it (recorded); tune KI, KP, KU with
accelerated PSO on the ROS-free batch evaluator over the rig-like uncertainty set of
:mod:`ehas_pso_tuner.rig` (worst case of the ITAE relative to the default gains, chattering
counted as infeasible), checkpointing every iteration; run the best gains through the graph
(recorded) and compare its ITAE with the batch ITAE of the same nominal plant (equal bit for
bit); then start the graph in realtime mode and run the default and the tuned gains alternately
(``--realtime-episodes`` each, recorded), the verification that decides whether the tuned gains
are presented as better. Logs, results, the parameter file and the figures go to ``--out DIR``
with a summary table. ``--paper`` runs the paper's own tuning instead: plain ITAE in the ideal
loop (no delay, static valve), 25 x 500, labelled as such.

Ctrl-C (or SIGTERM) stops every node process by its PID and leaves only complete files: logs,
results and figures are written to a temporary name and renamed; the checkpoint is kept, so
``--resume`` continues the tuning where it stopped.

Run: ``scripts/run_demo.sh [--out DIR] [--paper] [--resume] ...`` (``--help`` lists the options).
"""
import argparse
import datetime
import json
import math
import os
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.signals import SignalHandlerOptions
import yaml

from ehas_bringup import launcher
from ehas_graph import ros_domain
from ehas_graph.errors import GraphSetupError
from ehas_graph.runtime import stop_signals
from ehas_log import analysis
from ehas_log.errors import LogError
from ehas_pso_tuner import rig
from ehas_pso_tuner.checkpoint import atomic_write_text
from ehas_pso_tuner.episode import DEFAULT_GAINS
from ehas_pso_tuner.errors import GraphError, TunerError, os_error_reason
from ehas_pso_tuner.fitness import PAPER_TUNING_LEAKAGE_OPENING
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.graph.evaluator import GraphEvaluator, verify_gains
from ehas_pso_tuner.progress import EpisodeProgress
from ehas_pso_tuner.tuning import (ProgressBar, TuningSettings, make_batch_evaluator, run_tuning,
                                   write_outputs)

#: Default budget: the paper's swarm of 25 particles for 30 iterations on the 16 variants of
#: the rig set (12,000 episodes; the paper runs 25 x 500 on one). With gamma = 0.95 the random
#: step has shrunk to 21 % of alpha0 after 30 iterations; more iterations found no better worst
#: case (docs/rig-tuning.md), and the whole job stays within 6 minutes on the 2-core machine.
DEFAULT_PARTICLES = 25
DEFAULT_ITERATIONS = 30
PAPER_PARTICLES = 25
PAPER_ITERATIONS = 500
DEFAULT_LOG = 'flc_default.mcap'
BEST_LOG = 'pso_flc_best.mcap'
REALTIME_DIR = 'realtime'
SUMMARY = 'summary.yaml'
CHECKPOINT = 'checkpoint.json'


def _parse(argv):
    parser = argparse.ArgumentParser(
        prog='run_demo.sh', description='Tune the fuzzy PI controller of the electro-hydraulic '
        'actuator with accelerated PSO for a rig (loop delay, valve dynamics, X0 from 8e-5 to '
        '300e-5 m), verify the gains in lockstep and on the realtime graph, and compare FLC '
        'with PSO-FLC at X0 = 235e-5 m.')
    parser.add_argument('--out', type=Path,
                        help='output directory (default out/demo-<UTC timestamp> in the repo; '
                             'with --resume the newest out/demo-* that has a checkpoint)')
    parser.add_argument('--paper', action='store_true',
                        help=f'the paper\'s tuning: plain ITAE in the ideal loop (no delay, '
                             f'static valve), {PAPER_PARTICLES} particles x '
                             f'{PAPER_ITERATIONS} iterations')
    parser.add_argument('--particles', type=int, help=f'swarm size (default {DEFAULT_PARTICLES})')
    parser.add_argument('--iterations', type=int,
                        help=f'iterations (default {DEFAULT_ITERATIONS})')
    parser.add_argument('--duration', type=float, default=20.0,
                        help='episode length in s (default 20, the paper\'s)')
    parser.add_argument('--seed', type=int, default=0, help='optimiser seed (default 0)')
    parser.add_argument('--leakage-opening', type=float, default=PAPER_TUNING_LEAKAGE_OPENING,
                        help='X0 in m (default 235e-5, the paper\'s tuning case)')
    parser.add_argument('--loop-delay', type=float,
                        help=f'loop delay of the lockstep graph and batch episodes in s (default '
                             f'{rig.NOMINAL_LOOP_DELAY:g}, one control period; 0 with --paper)')
    parser.add_argument('--realtime-episodes', type=int, default=rig.REALTIME_EPISODES,
                        help='realtime verification episodes per gain set (default '
                             f'{rig.REALTIME_EPISODES}; 0 skips it and leaves the gains '
                             'unverified)')
    parser.add_argument('--evaluator', choices=('batch', 'graph'), default='batch',
                        help='score particles with ROS-free episodes over the rig set (default) '
                             'or on the graph (plain ITAE of its one nominal plant)')
    parser.add_argument('--copies', type=int, default=1,
                        help='graph copies (namespaces copy1..copyN) for --evaluator graph')
    parser.add_argument('--separate-processes', action='store_true',
                        help='run the sim graph\'s plant and controller in two processes (for '
                             'inspecting or signalling one of them) instead of the composed '
                             'lockstep pair')
    parser.add_argument('--record-all', action='store_true',
                        help='with --evaluator graph, record every episode of the search')
    parser.add_argument('--resume', action='store_true',
                        help='continue the interrupted run in --out from its checkpoint')
    parser.add_argument('--domain-id', type=int,
                        help='ROS_DOMAIN_ID of the graph, 0..232 (default: the exported '
                             'ROS_DOMAIN_ID, else a free id, printed)')
    parser.add_argument('--quiet', action='store_true',
                        help='no progress bar and no episode progress line')
    args = parser.parse_args(argv)
    if args.paper and (args.particles is not None or args.iterations is not None):
        parser.error('--paper fixes the budget; drop --particles/--iterations')
    if args.copies < 1:
        parser.error(f'--copies={args.copies} is not allowed: use 1 or more')
    if args.copies > 1 and args.evaluator != 'graph':
        parser.error('--copies > 1 needs --evaluator graph (the batch evaluator runs no graph '
                     'episodes during the search)')
    if args.realtime_episodes < 0:
        parser.error(f'--realtime-episodes={args.realtime_episodes} is not allowed: use 0 or '
                     'more')
    if args.loop_delay is None:
        args.loop_delay = 0.0 if args.paper else rig.NOMINAL_LOOP_DELAY
    elif not 0.0 <= args.loop_delay <= 1.0:
        parser.error(f'--loop-delay={args.loop_delay!r} is not allowed: use 0 to 1 s')
    return args


def _output_dir(args):
    if args.out is not None:
        return args.out.resolve()
    # The working directory, not the source tree: a colcon install has no repository around it.
    base = Path.cwd() / 'out'
    if args.resume:
        candidates = sorted(p for p in base.glob('demo-*') if (p / CHECKPOINT).is_file())
        if not candidates:
            raise TunerError(f'--resume needs an interrupted run: no {base}/demo-*/{CHECKPOINT} '
                             'found; pass --out DIR')
        return candidates[-1]
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    return base / f'demo-{stamp}'


def tuning_mode(args):
    """What the tuning optimises: ``'rig'``, ``'paper'`` or ``'graph'`` (see ``--help``)."""
    if args.paper:
        return 'paper'
    return 'graph' if args.evaluator == 'graph' else 'rig'


def _settings(args, out):
    """The tuning settings and the nominal settings of the verification episodes."""
    if args.paper:
        particles, iterations = PAPER_PARTICLES, PAPER_ITERATIONS
    else:
        particles = DEFAULT_PARTICLES if args.particles is None else args.particles
        iterations = DEFAULT_ITERATIONS if args.iterations is None else args.iterations
    common = dict(n_particles=particles, n_iterations=iterations, seed=args.seed,
                  duration=args.duration, evaluator=args.evaluator, output_dir=str(out),
                  record_episodes='all' if args.record_all else 'initial_and_best')
    # The nominal plant of the lockstep episodes; the graph's plant node gets the same delay.
    nominal = TuningSettings(duration=args.duration, leakage_openings=(args.leakage_opening,),
                             plant=f'loop_delay {args.loop_delay!r}' if args.loop_delay else '')
    if tuning_mode(args) == 'rig':
        try:
            tuning = TuningSettings(**rig.rig_settings(**common))
        except TunerError as error:
            raise TunerError(f'the rig tuning cannot run with these options: {error}') from None
    else:
        # The paper's ideal loop, or the graph's own nominal plant (its delay is the node's).
        tuning = TuningSettings(leakage_openings=(args.leakage_opening,), **common)
    return tuning, nominal


def _gains_text(gains):
    return 'KI={:.6g} KP={:.6g} KU={:.6g}'.format(*gains)


def _row_metrics(series):
    metrics = series.metrics()
    return {
        'overshoot_m': metrics['overshoot'], 'overshoot_percent': metrics['overshoot_percent'],
        'max_error_m': metrics['max_error'], 'steady_state_error_m':
        metrics['steady_state_error'], 'total_variation_V': metrics['total_variation'],
        'chattering_s': [list(interval) for interval in metrics['chattering']],
        'chattering_time_s': metrics['chattering_time'],
    }


def _format_number(value, spec):
    return 'n/a' if value is None or (isinstance(value, float) and math.isnan(value)) else \
        format(value, spec)


def _format_table(summary):
    rows = summary['runs']
    header = ('run', 'KI 1/m', 'KP s/m', 'KU V', 'ITAE batch', 'ITAE graph', 'rel diff',
              'overshoot', 'max error', 'chattering (s)', 'RT ITAE median', 'RT chatter s',
              'RT TV V', 'RT delay ms')
    verification = summary['realtime_verification']
    lines = []
    for label, row in rows.items():
        gains = row['gains']
        chatter = ', '.join(f'{a:.2f}-{b:.2f}' for a, b in row['chattering_s']) or 'none'
        realtime = verification.get(label, {})
        lines.append((label, f"{gains['error_gain']:.5g}", f"{gains['error_rate_gain']:.5g}",
                      f"{gains['output_gain']:.5g}", f"{row['itae_batch']:.6e}",
                      f"{row['itae_graph']:.6e}", f"{row['itae_relative_difference']:.1e}",
                      f"{row['overshoot_percent']:.2f} %", f"{row['max_error_m'] * 1e6:.3f} um",
                      chatter, _format_number(realtime.get('itae_median'), '.4e'),
                      _format_number(realtime.get('chattering_time_median'), '.2f'),
                      _format_number(realtime.get('total_variation_median'), '.1f'),
                      _format_number(1e3 * realtime.get('sample_to_apply_median_s', math.nan),
                                     '.2f')))
    widths = [max(len(str(c)) for c in column) for column in zip(header, *lines)]
    text = ['  '.join(str(c).ljust(w) for c, w in zip(line, widths)) for line in [header] + lines]
    text.insert(1, '  '.join('-' * w for w in widths))
    text.append(f"(ITAE batch/graph: lockstep at X0 = {summary['leakage_opening_m']:g} m, loop "
                f"delay {summary['loop_delay_s']:g} s; RT: the realtime graph, median of "
                f"{verification['episodes_per_gain_set']} episodes per gain set; RT delay: "
                "its measured sample-to-valve latency)")
    times = summary['wall_times_s']
    text.append('')
    text.append('wall times: ' + ', '.join(f'{name} {value:.1f} s' for name, value in
                                            times.items()))
    tuning = summary['tuning']
    text.append(f"tuning ({tuning['description']}): {tuning['algorithm']} "
                f"{tuning['n_particles']} particles x {tuning['iterations']} iterations on "
                f"{tuning['n_variants']} variant(s), {tuning['evaluator']} evaluator, best "
                f"fitness {tuning['best_fitness']:.6e} (lockstep ITAE improved by "
                f"{tuning['lockstep_improvement_percent']:.1f} %)")
    if verification['tuned_better'] is None:
        text.append(f"realtime verification: {verification['reason']}")
    else:
        text.append(f"realtime verification: tuned gains {'BETTER' if verification['tuned_better'] else 'NOT better'} "
                    f"than the default: {verification['reason']}")
    return '\n'.join(text)


_MODE_TEXT = {
    'rig': 'robust over the rig set: worst case of the ITAE relative to the default gains, '
           'chattering infeasible',
    'paper': "the paper's: plain ITAE in the ideal loop (no delay, static valve)",
    'graph': "plain ITAE of the graph's one nominal plant",
}


def _check_graph_run(verification, what):
    failed = [(episode, error) for episode, error in zip(verification.run.episodes,
                                                         verification.run.errors)
              if episode is None or not episode.ok]
    if failed:
        episode, error = failed[0]
        reason = error if episode is None else f'{episode.status}: {episode.reason}'
        raise GraphError(f'the graph episode of {what} {_gains_text(verification.gains)} '
                         f'failed ({reason}); the node logs are in logs/ of the output '
                         'directory')


def _verify(graph, batch, gains, path, label, quiet):
    """verify_gains with a live progress line on stderr (none with ``quiet``)."""
    progress = None if quiet else EpisodeProgress(f'demo: {label}: graph episode')
    graph.progress = progress
    try:
        return verify_gains(graph, batch, gains, path, {'label': label})
    finally:
        graph.progress = None
        if progress is not None:
            progress.finish()


def _start(out, name, namespaces, env, settings, args, time_mode):
    processes = []
    plant = {'leakage_opening': args.leakage_opening, 'episode_duration': settings.duration}
    if time_mode == 'sim':
        plant['loop_delay'] = args.loop_delay
    # Sim mode: plant and controller in one process, the lockstep's fast path (bit for bit the
    # separate processes; docs/performance-log.md); realtime mode keeps them apart.
    composed = time_mode == 'sim' and not args.separate_processes
    for namespace in namespaces:
        processes += launcher.start_graph(out / 'logs' / (namespace or name), namespace, env,
                                          time_mode=time_mode, plant=plant, composed=composed)
    for proc in processes:
        print(f'demo: started {proc.description} pid {proc.pid} (log {proc.log_path})',
              flush=True)
    return processes


class _Graph:
    """One started graph: its processes, an rclpy context and node, and a client per copy."""

    def __init__(self, processes, env, namespaces, name):
        self.processes = processes
        self.context = Context()
        self.node = None
        self.clients = []
        # Python's own SIGINT handling (KeyboardInterrupt) stays in charge of Ctrl-C.
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context,
                                      start_parameter_services=False)
        self.clients = [GraphClient(self.node, namespace, timeout=30.0)
                        for namespace in namespaces]
        for client in self.clients:
            client.wait_for_graph(120.0)

    def close(self):
        for client in self.clients:
            client.close()
        if self.node is not None:
            self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        # Load profile and controller first: the controller publishes 0 V on its way out.
        launcher.stop_all(reversed(self.processes))


def _open_graph(out, name, namespaces, env, settings, args, time_mode):
    processes = _start(out, name, namespaces, env, settings, args, time_mode)
    try:
        print(f'demo: waiting for the {time_mode} graph (services and endpoints; usually 3-8 s)',
              flush=True)
        return _Graph(processes, env, namespaces, f'ehas_demo_{time_mode}')
    except BaseException:
        launcher.stop_all(reversed(processes))
        raise


def _realtime_verification(out, env, nominal, args, gain_sets):
    """Alternating realtime episodes of each gain set; returns the runs by label."""
    if args.realtime_episodes == 0:
        print('demo: WARNING: --realtime-episodes 0: the gains are not verified on the '
              'realtime graph', file=sys.stderr, flush=True)
        return None
    started = time.perf_counter()
    graph = _open_graph(out, REALTIME_DIR, [''], env, nominal, args, 'realtime')
    try:
        evaluator = GraphEvaluator(graph.clients, nominal)
        print(f'demo: realtime graph up after {time.perf_counter() - started:.1f} s; '
              f'{args.realtime_episodes} episodes of {nominal.duration:g} s per gain set, '
              'alternating', flush=True)
        return rig.run_alternating(
            evaluator, gain_sets, args.realtime_episodes, out / REALTIME_DIR,
            announce=None if args.quiet else lambda text: print(f'demo: {text}', flush=True))
    finally:
        graph.close()


def _realtime_rows(runs, label):
    if runs is None:
        return {}
    episodes = runs[label]
    return {'realtime_itae': [run.itae for run in episodes],
            'realtime_status': [run.status for run in episodes],
            'realtime_ending': [run.ending for run in episodes],
            'realtime_reason': [run.reason for run in episodes],
            'realtime_latency': [run.latency for run in episodes],
            'realtime_total_variation_V': [run.total_variation for run in episodes],
            'realtime_chattering_time_s': [run.chattering_time for run in episodes],
            'realtime_missed_fraction': [run.missed_fraction for run in episodes],
            'realtime_logs': [f'{REALTIME_DIR}/{run.log}' for run in episodes if run.log]}


def run(args):
    """Run the main job with parsed ``args``; return the exit code."""
    out = args.out = _output_dir(args)
    settings, nominal = _settings(args, out)
    mode = tuning_mode(args)
    checkpoint = out / CHECKPOINT
    if checkpoint.exists() and not args.resume:
        raise TunerError(f'--out {out} holds the checkpoint of an unfinished run: pass --resume '
                         'to continue it or choose another --out')
    if args.resume and not checkpoint.exists():
        raise TunerError(f'--resume is not allowed: {checkpoint} does not exist')
    batch = make_batch_evaluator(settings) if settings.evaluator == 'batch' else None
    nominal_batch = make_batch_evaluator(nominal)
    env = ros_domain.isolated_ros_env(args.domain_id)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise TunerError(f'--out {str(out)!r} is not allowed: {error.filename!r}: '
                         f'{os_error_reason(error)}; use a path in a writable directory') from None
    settings.to_yaml(out / 'settings.yaml')
    print(f'demo: output {out}, ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]}', flush=True)
    # The in-process client joins the children's isolated domain.
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        os.environ[key] = env[key]
    os.environ.pop('ROS_STATIC_PEERS', None)

    namespaces = [f'copy{i + 1}' for i in range(args.copies)] if args.copies > 1 else ['']
    wall = {}
    started = time.perf_counter()
    graph = _open_graph(out, 'graph', namespaces, env, settings, args, 'sim')
    try:
        evaluator = GraphEvaluator(graph.clients, settings if mode == 'graph' else nominal,
                                   record_dir=out / 'episodes', record=settings.record_episodes)
        wall['graph_startup'] = time.perf_counter() - started
        print(f"demo: graph up after {wall['graph_startup']:.1f} s", flush=True)

        default_gains = (DEFAULT_GAINS.error_gain, DEFAULT_GAINS.error_rate_gain,
                         DEFAULT_GAINS.output_gain)
        print(f'demo: FLC with the default gains {_gains_text(default_gains)} through the '
              f'graph ({settings.duration:g} s lockstep episode, loop delay '
              f'{args.loop_delay:g} s, typically 7-40 s of wall time)', flush=True)
        t0 = time.perf_counter()
        default = _verify(evaluator, nominal_batch, default_gains, out / DEFAULT_LOG,
                          'FLC (default gains)', args.quiet)
        _check_graph_run(default, 'the default gains')
        wall['default_graph_episode'] = time.perf_counter() - t0
        print(f"demo: FLC episode done in {wall['default_graph_episode']:.1f} s, ITAE "
              f'{default.graph_fitness:.6e} m s^2', flush=True)

        print(f'demo: tuning ({_MODE_TEXT[mode]}) with {settings.algorithm.upper()}, '
              f'{settings.n_particles} particles x {settings.n_iterations} iterations, '
              f'{settings.evaluator} evaluator', flush=True)
        if args.resume:
            state = json.loads(checkpoint.read_text())['optimizer']
            evaluator.iteration = int(state['iteration']) + 1
        t0 = time.perf_counter()
        result = run_tuning(settings, evaluator if mode == 'graph' else batch,
                            progress=None if args.quiet else ProgressBar(),
                            checkpoint_path=checkpoint)
        wall['tuning'] = time.perf_counter() - t0
        paths = write_outputs(result, out)
        if result.best_gains is None:
            raise TunerError('every particle of the run failed (+inf): no gains to verify')
        if mode == 'graph':
            evaluator.write_best_episodes()

        print(f'demo: PSO-FLC with the tuned gains {_gains_text(result.best_gains)} through '
              f"the graph (the FLC episode took {wall['default_graph_episode']:.0f} s)",
              flush=True)
        t0 = time.perf_counter()
        best = _verify(evaluator, nominal_batch, result.best_gains, out / BEST_LOG,
                       'PSO-FLC (tuned gains)', args.quiet)
        _check_graph_run(best, 'the tuned gains')
        wall['best_graph_episode'] = time.perf_counter() - t0
        print(f"demo: PSO-FLC episode done in {wall['best_graph_episode']:.1f} s, ITAE "
              f'{best.graph_fitness:.6e} m s^2', flush=True)
    finally:
        graph.close()

    t0 = time.perf_counter()
    realtime = _realtime_verification(out, env, nominal, args, {
        'FLC': default_gains, 'PSO-FLC': tuple(result.best_gains)})
    wall['realtime_verification'] = time.perf_counter() - t0
    judgement = None if realtime is None else rig.verdict(realtime)

    t0 = time.perf_counter()
    series = {}
    for label, name in (('FLC', DEFAULT_LOG), ('PSO-FLC', BEST_LOG)):
        print(f'demo: analysis: loading {name} (typically 3-8 s per 20 s episode)', flush=True)
        series[label] = analysis.load_log(out / name, label=label)
    print('demo: analysis: drawing the figures', flush=True)
    figures = _plot(list(series.values()), out / 'figures', result.history, realtime)
    wall['analysis_and_figures'] = time.perf_counter() - t0
    wall['total'] = time.perf_counter() - started
    runs = {}
    for (label, verification), wall_s in zip(
            (('FLC', default), ('PSO-FLC', best)),
            (wall['default_graph_episode'], wall['best_graph_episode'])):
        runs[label] = {
            'gains': dict(zip(('error_gain', 'error_rate_gain', 'output_gain'),
                              verification.gains)),
            'itae_batch': verification.batch_fitness, 'itae_graph': verification.graph_fitness,
            'itae_relative_difference': verification.relative_difference,
            **verification.run.outcomes(),
            'graph_wall_s': wall_s, **_row_metrics(series[label]),
            **_realtime_rows(realtime, label)}
    improvement = 100.0 * (1.0 - best.batch_fitness / default.batch_fitness) if math.isfinite(
        default.batch_fitness) else math.nan
    summary = {
        'leakage_opening_m': args.leakage_opening, 'duration_s': settings.duration,
        'loop_delay_s': args.loop_delay,
        'runs': runs,
        'tuning': {'mode': mode, 'description': _MODE_TEXT[mode],
                   'fitness': settings.fitness_settings().describe(),
                   'uncertainty': settings.uncertainty, 'n_variants':
                   batch.episodes_per_particle if batch is not None else 1,
                   'algorithm': settings.algorithm, 'n_particles': settings.n_particles,
                   'iterations': result.iterations, 'evaluator': settings.evaluator,
                   'seed': settings.seed, 'best_fitness': result.best_fitness,
                   'resumed_at': result.resumed_at, 'tuning_elapsed_s': result.elapsed_s,
                   'pruning_saved_fraction': result.pruning_saved_fraction,
                   'lockstep_improvement_percent': improvement},
        'realtime_verification': (
            {'episodes_per_gain_set': 0, 'tuned_better': None,
             'reason': 'not run (--realtime-episodes 0): the gains are unverified'}
            if judgement is None else
            {'episodes_per_gain_set': args.realtime_episodes, **judgement}),
        'wall_times_s': wall,
        'files': {'results': str(paths['results'].name),
                  'parameters': str(paths['parameters'].name),
                  'logs': [DEFAULT_LOG, BEST_LOG] + runs['PSO-FLC'].get('realtime_logs', [])
                  + runs['FLC'].get('realtime_logs', []),
                  'figures': [str(p.relative_to(out)) for p in figures]},
        'ros_domain_id': int(env['ROS_DOMAIN_ID']),
    }
    atomic_write_text(out / SUMMARY, yaml.safe_dump(summary, sort_keys=False))
    # The run is complete: a later --resume must not pick it up again.
    checkpoint.unlink(missing_ok=True)
    print()
    print(_format_table(summary))
    if judgement is not None and not judgement['tuned_better']:
        print(f"\ndemo: WARNING: the tuned gains are NOT better than the default gains on the "
              f"realtime graph: {judgement['reason']}; keep the default gains (or tune for a "
              'wider rig set)', file=sys.stderr, flush=True)
    print(f'\ndemo: wrote {out} ({SUMMARY}, results.yaml, best_gains.yaml, {DEFAULT_LOG}, '
          f'{BEST_LOG}, {REALTIME_DIR}/, figures/)')
    return 0


def _plot_convergence(history, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    best = [record['best_fitness'] for record in history]
    swarm = [record['iteration_best_fitness'] for record in history]
    figure, axes = plt.subplots(figsize=(8.0, 4.0))
    axes.semilogy(range(len(best)), best, label='best so far (PSO-FLC)')
    axes.semilogy(range(len(swarm)), swarm, linestyle='none', marker='.', markersize=3,
                  label='best of the iteration\'s swarm')
    axes.set_xlabel('iteration')
    axes.set_ylabel('fitness')
    axes.set_title('APSO convergence: best fitness per iteration')
    axes.grid(True, which='both', alpha=0.3)
    axes.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def _plot_realtime(runs, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from matplotlib.ticker import MaxNLocator

    figure, (itae_axes, chatter_axes) = plt.subplots(1, 2, figsize=(9.0, 3.8))
    longest = 0.0
    for offset, (label, episodes) in enumerate(runs.items()):
        itae = [run.itae for run in episodes]
        finite = [value for value in itae if math.isfinite(value)]
        numbers = range(1, len(episodes) + 1)
        itae_axes.semilogy([n for n, v in zip(numbers, itae) if math.isfinite(v)], finite,
                           marker='o', linestyle='none', label=label)
        if len(finite) == len(itae):
            itae_axes.axhline(sorted(finite)[len(finite) // 2], linestyle=':',
                              color=f'C{offset}')
        chatter_axes.bar([n + 0.35 * offset for n in numbers],
                         [run.chattering_time for run in episodes], width=0.35, label=label)
        longest = max([longest] + [run.chattering_time for run in episodes])
    itae_axes.set_xlabel('realtime episode')
    itae_axes.set_ylabel('ITAE (m s^2)')
    itae_axes.set_title('realtime ITAE (dotted: median)')
    itae_axes.grid(True, which='both', alpha=0.3)
    itae_axes.legend(fontsize='small')
    chatter_axes.set_xlabel('realtime episode')
    chatter_axes.set_ylabel('chattering time (s)')
    chatter_axes.set_title('command chattering')
    # A duration: from 0, and a visible scale when no episode chattered.
    chatter_axes.set_ylim(0.0, max(0.1, 1.1 * longest))
    chatter_axes.legend(fontsize='small')
    for axes in (itae_axes, chatter_axes):
        axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def _plot(series, directory, history, realtime=None):
    from ehas_log.bag.plot import plot_runs
    # Figures go to a temporary directory first, so an interrupted run leaves none half-drawn.
    temporary = directory.with_name(f'.{directory.name}.part')
    temporary.mkdir(parents=True, exist_ok=True)
    names = [Path(p).name for p in plot_runs(series, temporary)]
    names.append(Path(_plot_convergence(history, temporary / 'convergence.png')).name)
    if realtime is not None:
        names.append(Path(_plot_realtime(realtime, temporary / 'realtime.png')).name)
    directory.mkdir(parents=True, exist_ok=True)
    for name in names:
        os.replace(temporary / name, directory / name)
    temporary.rmdir()
    return [directory / name for name in names]


def main(argv=None):
    """Entry point of ``scripts/run_demo.sh``; returns the exit code."""
    args = _parse(argv)
    try:
        with stop_signals():
            return run(args)
    except (TunerError, LogError, GraphSetupError) as error:
        print(f'demo: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.out is not None and (args.out / CHECKPOINT).exists():
            hint = (f'the checkpoint is kept; continue with: scripts/run_demo.sh --resume '
                    f'--out {args.out} (and the same options)')
        else:
            hint = 'the search had not started; run the same command again'
        print(f'\ndemo: interrupted; every node stopped; {hint}', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
