"""Tuning run of the fuzzy PI gains: evaluators, the ask/tell loop, the command line.

``run_tuning(settings, evaluator)`` drives a swarm optimiser (:mod:`ehas_pso_tuner.apso`) with
an :class:`~ehas_pso_tuner.evaluators.Evaluator`: the ROS-free
:class:`~ehas_pso_tuner.fitness.BatchEvaluator` (:func:`make_batch_evaluator`), the same
episodes on a Dask cluster (:func:`make_evaluator` with ``evaluator: dask``) or a graph
evaluator that runs episodes on live nodes; an evaluator that ``prunes`` gets the optimiser's
``bounds`` and stops hopeless episodes (``pruning``, docs/tuner.md). The settings are
:class:`~ehas_pso_tuner.tuning_settings.TuningSettings`. After every iteration it writes a
checkpoint (:mod:`ehas_pso_tuner.checkpoint`) atomically; started again with the same checkpoint
it continues with the next iteration, so a crash or Ctrl-C loses nothing and repeats nothing.
:func:`write_outputs` writes the results file and a controller parameter file that loads with
``--params-file`` (:mod:`ehas_pso_tuner.outputs`).

Run without ROS: ``python -m ehas_pso_tuner.tuning --config tuning.yaml --output-dir DIR``.
"""
import argparse
import dataclasses
import functools
import sys
import time
from pathlib import Path

from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.scenario import load_scenario
from ehas_log.errors import LogError
from ehas_pso_tuner.apso import SwarmOptimizer, make_optimizer
from ehas_pso_tuner.checkpoint import read_checkpoint, write_checkpoint
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.evaluators import Evaluator
from ehas_pso_tuner.fitness import BatchEvaluator
from ehas_pso_tuner.outputs import gain_mapping, write_outputs
from ehas_pso_tuner.progress import ProgressBar, ProgressInfo
from ehas_pso_tuner.tuning_settings import TuningSettings
from ehas_pso_tuner.uncertainty import check_something_moves, variant_table

__all__ = ['ProgressBar', 'ProgressInfo', 'TuningResult', 'TuningSettings', 'main',
           'make_batch_evaluator', 'make_evaluator', 'run_tuning', 'write_outputs']


def _variants(settings, plant_params):
    # The scenario and variant table of a run (the ROS-free episodes' inputs).
    try:
        scenario = load_scenario(settings.scenario)
        return scenario, variant_table(plant_params, scenario, settings.control_period,
                                       settings.duration, settings.leakage_openings,
                                       settings.uncertainty_set(),
                                       settings.include_nominal_plant)
    except ScenarioError as error:
        raise TunerError(f'scenario={settings.scenario!r} is not allowed: {error}') from None


def make_batch_evaluator(settings, plant_params=None):
    """Build the ROS-free batch evaluator described by ``settings``.

    Parameters
    ----------
    settings : TuningSettings
    plant_params : ehas_plant.parameters.PlantParameters, optional
        Base plant (default ``settings.plant_parameters()``: Table 2 with the settings'
        ``plant`` changes); each X0 of ``settings.leakage_openings`` replaces its
        ``leakage_opening``, each variant of the uncertainty set the quantities it names.

    Returns
    -------
    ehas_pso_tuner.fitness.BatchEvaluator
    """
    if plant_params is None:
        plant_params = settings.plant_parameters()
    _, variants = _variants(settings, plant_params)
    return BatchEvaluator(plant_params, None, None, settings.fitness_settings(),
                          control_period=settings.control_period,
                          n_substeps=settings.n_substeps, rules=settings.rules,
                          output_limit=settings.output_limit, error_limit=settings.error_limit,
                          variants=variants, reference_gains=settings.initial_gains
                          if settings.fitness_settings().needs_reference else None)


def make_evaluator(settings, plant_params=None):
    """Build the ROS-free evaluator that ``settings.evaluator`` names.

    Parameters
    ----------
    settings : TuningSettings
        ``evaluator`` 'batch' or 'dask' (the tuner node builds 'graph').
    plant_params : ehas_plant.parameters.PlantParameters, optional
        Base plant (default ``settings.plant_parameters()``).

    Returns
    -------
    BatchEvaluator or ehas_pso_tuner.dask_evaluator.DaskEvaluator
        Call ``close()`` on a DaskEvaluator when done (it stops a cluster it started).
    """
    if settings.evaluator == 'dask':
        from ehas_pso_tuner.dask_evaluator import DaskEvaluator
        return DaskEvaluator(functools.partial(make_batch_evaluator, settings, plant_params),
                             scheduler_address=settings.scheduler_address,
                             timeout=settings.scheduler_timeout, chunk_rows=settings.chunk_rows)
    if settings.evaluator != 'batch':
        raise TunerError(f'evaluator={settings.evaluator!r} is not allowed here: use batch or '
                         'dask (the tuner node builds the graph evaluator)')
    return make_batch_evaluator(settings, plant_params)


@dataclasses.dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`run_tuning`.

    Attributes
    ----------
    best_gains : tuple of float or None
        ``(KI, KP, KU)`` with the best fitness; None if every episode failed.
    best_fitness : float
        Its fitness (``inf`` if every episode failed).
    history : list of dict
        One record per iteration (see :attr:`~ehas_pso_tuner.apso.SwarmOptimizer.history`).
    iterations : int
        Completed iterations.
    evaluations : int
        Particles evaluated (``iterations * n_particles``).
    elapsed_s : float
        Wall time (s), resumed sessions included.
    resumed_at : int or None
        Iteration the run was resumed at, None for a fresh run.
    settings : TuningSettings
    """

    best_gains: tuple
    best_fitness: float
    history: list
    iterations: int
    evaluations: int
    elapsed_s: float
    resumed_at: object
    settings: TuningSettings

    @property
    def best_fitness_per_iteration(self):
        """Best fitness so far after each iteration (list of float)."""
        return [record['best_fitness'] for record in self.history]

    @property
    def periods_run(self):
        """Control periods the evaluations ran (int; 0 for an evaluator that does not say)."""
        return sum(record.get('periods_run', 0) for record in self.history)

    @property
    def periods_saved(self):
        """Control periods pruned episodes did not run (int)."""
        return sum(record.get('periods_saved', 0) for record in self.history)

    @property
    def pruning_saved_fraction(self):
        """``periods_saved`` over the periods the run would have run without pruning."""
        return _saved_fraction(self.periods_run, self.periods_saved)


def _saved_fraction(periods_run, periods_saved):
    full = periods_run + periods_saved
    return periods_saved / full if full else 0.0


def run_tuning(settings, evaluator, progress=None, checkpoint_path=None):
    """Run (or resume) a tuning run.

    Parameters
    ----------
    settings : TuningSettings
    evaluator : ehas_pso_tuner.evaluators.Evaluator
        ``fitness`` (n_particles,) to minimise, ``+inf`` for a failed episode. Where it
        ``prunes`` and ``settings.pruning`` is on, it gets the optimiser's
        :meth:`~ehas_pso_tuner.apso.SwarmOptimizer.fitness_bounds`; its ``last_periods``
        (``periods_run``, ``periods_saved``) go into each iteration's history record.
    progress : callable, optional
        Called with a :class:`ProgressInfo` after each iteration (e.g. :class:`ProgressBar`).
    checkpoint_path : str or pathlib.Path, optional
        JSON checkpoint written atomically after every iteration. If the file exists the run
        resumes from it (its settings must equal ``settings`` except ``output_dir`` and
        ``record_episodes``); a finished checkpoint returns its result without evaluating.

    Returns
    -------
    TuningResult

    Raises
    ------
    TunerError
        Also before any evaluation when no episode of the settings would move (the reference
        holds and no load acts for the whole ``duration``): every gain would score 0.

    Notes
    -----
    An exception from the evaluator (also ``KeyboardInterrupt``) propagates; the checkpoint
    then holds the last completed iteration, and the interrupted one is evaluated again, in
    full, after resuming.
    """
    if not isinstance(settings, TuningSettings):
        raise TunerError(f'settings={settings!r} is not allowed: use a TuningSettings')
    if not isinstance(evaluator, Evaluator):
        raise TunerError(f'evaluator={evaluator!r} is not allowed: use an Evaluator '
                         '(ehas_pso_tuner.evaluators: evaluate, close, episodes_per_particle, '
                         'prunes, last_periods)')
    # Whatever the evaluator, the settings' episodes must have something to score.
    scenario, variants = _variants(settings, settings.plant_parameters())
    check_something_moves(variants, scenario, settings.control_period, settings.duration)
    elapsed_before = 0.0
    resumed_at = None
    if checkpoint_path is not None and Path(checkpoint_path).exists():
        checkpoint = read_checkpoint(checkpoint_path, settings)
        optimizer = SwarmOptimizer.from_state(checkpoint['optimizer'])
        elapsed_before = float(checkpoint['elapsed_s'])
        resumed_at = optimizer.iteration
    else:
        initial = settings.initial_gains if settings.include_initial_gains else None
        optimizer = make_optimizer(settings.bounds, settings.swarm_settings(), settings.seed,
                                   initial)
    total = settings.n_iterations
    episodes_per_iteration = settings.n_particles * evaluator.episodes_per_particle
    prune = settings.pruning and evaluator.prunes
    session_start = time.perf_counter()
    session_iterations = 0
    while not optimizer.done:
        particles = optimizer.ask()
        if prune:
            fitness = evaluator.evaluate(particles, bounds=optimizer.fitness_bounds())
        else:
            fitness = evaluator.evaluate(particles)
        periods = evaluator.last_periods
        optimizer.tell(fitness, notes=None if periods is None else dict(periods))
        if optimizer.best_position is None and (settings.include_initial_gains or optimizer.done):
            # Not even the initial gains held the error within error_limit: the scenario (or
            # error_limit), not the gains, is wrong, and searching on cannot fix it.
            raise TunerError(
                f'scenario={settings.scenario!r} is not allowed with error_limit='
                f'{settings.error_limit!r} m: every episode failed (fitness +inf for all '
                f'{settings.n_particles} particles'
                + (', the initial gains included)' if settings.include_initial_gains else ')')
                + ': use a load and reference the actuator can follow, or a larger error_limit')
        session_iterations += 1
        session_elapsed = time.perf_counter() - session_start
        elapsed = elapsed_before + session_elapsed
        if checkpoint_path is not None:
            write_checkpoint(checkpoint_path, settings, elapsed, optimizer)
        if progress is not None:
            record = optimizer.history[-1]
            best = optimizer.best_position
            progress(ProgressInfo(
                iteration=optimizer.iteration, total=total,
                best_fitness=optimizer.best_fitness,
                best_gains=None if best is None else tuple(best.tolist()),
                iteration_best_fitness=record['iteration_best_fitness'],
                n_infinite=record['n_infinite'], elapsed_s=elapsed,
                eta_s=session_elapsed / session_iterations * (total - optimizer.iteration),
                episodes_per_s=episodes_per_iteration * session_iterations / session_elapsed,
                periods_saved=0 if periods is None else periods['periods_saved'],
                pruning_saved_fraction=0.0 if periods is None else _saved_fraction(
                    periods['periods_run'], periods['periods_saved'])))
    best = optimizer.best_position
    elapsed = elapsed_before + (time.perf_counter() - session_start)
    return TuningResult(
        best_gains=None if best is None else tuple(best.tolist()),
        best_fitness=optimizer.best_fitness, history=optimizer.history,
        iterations=optimizer.iteration, evaluations=optimizer.iteration * settings.n_particles,
        elapsed_s=elapsed, resumed_at=resumed_at, settings=settings)


def main(argv=None):
    """Command line: tune (batch or Dask evaluator), resume from the checkpoint, write outputs."""
    parser = argparse.ArgumentParser(
        prog='python -m ehas_pso_tuner.tuning',
        description='Tune KI, KP, KU of the fuzzy PI controller with ROS-free episodes.')
    parser.add_argument('--config', help='settings YAML (plain or ROS parameter file)')
    parser.add_argument('--output-dir', help='override output_dir')
    parser.add_argument('--evaluator', choices=('batch', 'dask'), help='override evaluator')
    parser.add_argument('--scheduler-address',
                        help='override scheduler_address (evaluator dask; tcp://host:8786)')
    parser.add_argument('--restart', action='store_true',
                        help='ignore (and replace) an existing checkpoint')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    checkpoint = None
    evaluator = None
    try:
        settings = TuningSettings.from_yaml(args.config) if args.config else TuningSettings()
        overrides = {name: value for name, value in (
            ('output_dir', args.output_dir), ('evaluator', args.evaluator),
            ('scheduler_address', args.scheduler_address)) if value is not None}
        settings = settings.replace(**overrides)
        if settings.evaluator == 'graph':
            raise TunerError("evaluator='graph' is not allowed here: this command runs "
                             "evaluator 'batch' or 'dask'; use the tuner node for 'graph'")
        checkpoint = Path(settings.output_dir) / 'checkpoint.json'
        if args.restart:
            checkpoint.unlink(missing_ok=True)
        evaluator = make_evaluator(settings)
        settings.to_yaml(Path(settings.output_dir) / 'settings.yaml')
        result = run_tuning(settings, evaluator, progress=None if args.quiet else ProgressBar(),
                            checkpoint_path=checkpoint)
        paths = write_outputs(result)
    except (TunerError, LogError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        where = f' from {checkpoint}' if checkpoint is not None else ''
        print(f'\ninterrupted: run the same command again to resume{where}', file=sys.stderr)
        return 130
    finally:
        if evaluator is not None:
            evaluator.close()
    gains = gain_mapping(result.best_gains)
    print(f'best fitness {result.best_fitness!r} with {gains}; wrote {paths["results"]}'
          + (f' and {paths["parameters"]}' if paths['parameters'] else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
