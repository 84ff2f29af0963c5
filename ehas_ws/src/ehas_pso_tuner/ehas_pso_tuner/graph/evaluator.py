"""Evaluate gain sets on the live node graph: the tuner's graph evaluator.

:class:`GraphEvaluator` has the evaluator interface of :func:`ehas_pso_tuner.tuning.run_tuning`,
``evaluate(particles (n, 3)) -> fitness (n,)``. For each particle and each leakage opening X0 of
the fitness settings it sets KI, KP, KU on the live controller (and X0 on the plant) through
``SetParameters``, resets the graph, runs one episode and scores it from the feedback it
received, with the same ITAE (eq 37) and the same fitness combination
(:func:`ehas_pso_tuner.fitness.combine_fitness`) as the batch evaluator. A timed-out, aborted or
diverged episode, or gains the controller refuses, score ``+inf`` and the run goes on.

Several namespaced copies of the graph are driven at once: one
:class:`~ehas_pso_tuner.graph.client.GraphClient` per namespace, all sharing one rclpy node, the
episodes of a swarm dealt out over them in waves (DDS carries the traffic, so a copy may run on
another host of the same ROS domain). In sim mode the episodes of a wave run concurrently; in
real-time mode, against a real actuator, each episode runs through a
:class:`~ehas_pso_tuner.graph.episode_run.GainRollback` (an episode that breaks the tracking-
error or stroke limit is aborted at once and the last good gains go back on the controller), one
copy after the other, so that only one rig moves on untried gains at a time.

:func:`verify_gains` re-runs one gain set through the graph and compares its fitness with the
batch evaluator's (lockstep: relative difference <= 1e-6, see docs/demo.md for measured values).
Episodes are logged to MCAP as the graph published them (``GraphEpisode.write_log``: the messages
the client received in the episode), with the tuner's metadata (iteration, particle, gains, ITAE).
"""
import dataclasses
import math
from pathlib import Path

import numpy as np

from ehas_fuzzy_controller.fis import builtin_table_name, rules_sha256
from ehas_graph.contract import CONTROLLER, LOAD_PROFILE
from ehas_load_profile.scenario import SCENARIO_NAMES, load_scenario
from ehas_log import analysis
from ehas_pso_tuner.errors import (GraphError, TunerError, check_choice, check_integer,
                                   check_real)
from ehas_pso_tuner.fitness import combine_fitness
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.graph.episode_run import GainRollback, run_episodes
from ehas_pso_tuner.outputs import GAIN_NAMES
from ehas_pso_tuner.tuning_settings import RECORD_MODES, TuningSettings

#: Graph episodes that end in a service or transport failure (not a limit abort) in a row after
#: which the graph is taken to be gone: the run stops with a GraphError instead of scoring
#: every remaining particle +inf.
DEFAULT_MAX_CONSECUTIVE_ERRORS = 10

#: Sim episodes the plant aborts because a lockstep message did not arrive in time (its reason
#: names ``lockstep_timeout``), and sim episodes that time out or lose samples on the way to
#: this client, say nothing about the gains: they are run again, up to ``transport_retries``
#: times, before the particle is scored +inf.
TRANSPORT_ABORT_MARK = 'lockstep_timeout'
DEFAULT_TRANSPORT_RETRIES = 2


def _transport_abort(episode):
    """True if the plant aborted a sim episode because a message never came (not the gains)."""
    return (episode.mode == 'sim' and episode.status == 'aborted'
            and TRANSPORT_ABORT_MARK in episode.reason)


def _relative_difference(value, reference):
    if value == reference:
        return 0.0
    if not (math.isfinite(value) and math.isfinite(reference)) or reference == 0.0:
        return math.inf
    return abs(value - reference) / abs(reference)


def _discard_logs(run):
    """Free the messages of a gain set's episodes that will not be logged."""
    for episode in run.episodes:
        if episode is not None and episode.log is not None:
            episode.log.discard()


@dataclasses.dataclass(frozen=True, eq=False)
class GainsRun:
    """One gain set run through the graph at every leakage opening of the fitness.

    Attributes
    ----------
    gains : tuple of float
        ``(KI, KP, KU)``.
    fitness : float
        Fitness of the episodes (m s^2), ``+inf`` if one failed.
    episodes : list
        One :class:`~ehas_pso_tuner.graph.episode_run.GraphEpisode` per leakage opening, or None
        where the episode failed before it produced one (refused gains, timeout).
    errors : list of str
        Per leakage opening the failure message, ``''`` when the episode produced a result.
    """

    gains: tuple
    fitness: float
    episodes: list
    errors: list

    def outcomes(self):
        """What each episode ended with, for the records (``verification.yaml``, the main job's
        ``summary.yaml``): lists, one entry per leakage opening, under ``graph_status``
        (``'failed'`` where no episode resulted), ``graph_ending``
        (``ehas_graph.contract.EPISODE_ENDINGS``; None where none resulted), ``graph_reason``
        (the episode's reason or the failure) and ``graph_latency`` (realtime:
        :attr:`GraphEpisode.latency <ehas_pso_tuner.graph.episode_run.GraphEpisode>`, else
        None)."""
        pairs = list(zip(self.episodes, self.errors))
        return {'graph_status': [e.status if e is not None else 'failed' for e, _ in pairs],
                'graph_ending': [e.ending if e is not None else None for e, _ in pairs],
                'graph_reason': [e.reason if e is not None else error for e, error in pairs],
                'graph_latency': [e.latency if e is not None else None for e, _ in pairs]}


class GraphEvaluator:
    """Score particles ``(KI, KP, KU)`` with episodes on one or more live graph copies.

    Parameters
    ----------
    clients : sequence of GraphClient
        One per graph copy (namespace); they must share one rclpy node. All copies must run in
        the same time mode.
    settings : TuningSettings
        Episode length, control period, substeps, rule table, output limit, error limit,
        scenario and fitness (leakage openings, aggregate, variation weight) of the run; the
        graph is configured from them (see :meth:`configure`).
    record_dir : str or pathlib.Path, optional
        Directory for the MCAP logs of evaluated episodes; None records nothing.
    record : str
        ``'initial_and_best'`` (default): the episodes of ``settings.initial_gains`` when the
        swarm first evaluates them, and the best gain set's (written by
        :meth:`write_best_episodes`); ``'all'``: every episode as it ends.
    timeout : float, optional
        Wall seconds to wait for one episode (default: the GraphClient's, 30 s plus ten times
        the episode length).
    max_consecutive_errors : int
        Episodes in a row that fail with a service or transport error (not a limit abort) after
        which :meth:`evaluate` raises GraphError: the graph is gone.
    transport_retries : int
        Re-runs of a sim episode the plant aborted for a lockstep timeout (see
        :data:`TRANSPORT_ABORT_MARK`) or that timed out or lost samples on the way here.
    logger : object, optional
        Has ``warning(str)`` and ``info(str)`` (an rclpy logger or ``logging.Logger``); default
        the clients' node logger.

    Attributes
    ----------
    iteration : int
        Number of the next :meth:`evaluate` call (1 = the first swarm); set it after resuming
        from a checkpoint so that recordings carry the right iteration.
    mode : str
        ``'sim'`` or ``'realtime'``.
    best : GainsRun or None
        Best gain set evaluated so far and its episodes.
    episodes_run : int
        Episodes run so far.
    progress : callable or None
        ``progress(done, total)`` while sim episodes run (see ``episode_run.run_episodes``),
        e.g. a :class:`~ehas_pso_tuner.progress.EpisodeProgress`; None (default): silent.

    Raises
    ------
    TunerError
        If the graph's fixed settings (control period, substeps) differ from ``settings``.
    GraphError
        If a graph node does not answer or refuses the configuration.
    """

    #: Live episodes are not cut short: an episode stopped on a cost bound would leave the
    #: graph mid-cycle, and the recorded episodes are what a user inspects.
    prunes = False
    #: Live nodes report no control-period counts to the tuning history.
    last_periods = None

    def __init__(self, clients, settings, record_dir=None, record='initial_and_best',
                 timeout=None, max_consecutive_errors=DEFAULT_MAX_CONSECUTIVE_ERRORS,
                 transport_retries=DEFAULT_TRANSPORT_RETRIES, logger=None):
        self.clients = list(clients)
        if not self.clients or not all(isinstance(c, GraphClient) for c in self.clients):
            raise TunerError(f'clients={clients!r} is not allowed: use a non-empty list of '
                             'GraphClient, one per graph copy')
        if len({id(c.executor) for c in self.clients}) > 1:
            raise TunerError('clients are not allowed to use different nodes: create every '
                             'GraphClient on one shared rclpy node')
        namespaces = [c.namespace for c in self.clients]
        if len(set(namespaces)) != len(namespaces):
            raise TunerError(f'clients namespaces={namespaces!r} are not allowed: use one '
                             'client per graph copy (distinct namespaces)')
        if not isinstance(settings, TuningSettings):
            raise TunerError(f'settings={settings!r} is not allowed: use a TuningSettings')
        self.settings = settings
        self.record_dir = None if record_dir is None else Path(record_dir)
        self.record = check_choice('record', record, RECORD_MODES)
        self.timeout = None if timeout is None else check_real('timeout', timeout, 0.0,
                                                               min_inclusive=False, unit='s')
        self.max_consecutive_errors = check_integer('max_consecutive_errors',
                                                    max_consecutive_errors, 1)
        self.transport_retries = check_integer('transport_retries', transport_retries, 0, 100)
        self.logger = logger if logger is not None else self.clients[0].node.get_logger()
        self.iteration = 1
        self.best = None
        self.progress = None
        self.episodes_run = 0
        self._consecutive_errors = 0
        self._initial_recorded = False
        self._leakage = {}
        self._rollbacks = {}
        self.configure()
        modes = {c.namespace: c.mode for c in self.clients}
        if len(set(modes.values())) > 1:
            raise TunerError(f'graph copies with time modes {modes} are not allowed: run every '
                             'copy in the same time_mode')
        self.mode = next(iter(modes.values()))
        if self.mode == 'realtime':
            self._rollbacks = {c.namespace: GainRollback(c, settings.initial_gains)
                               for c in self.clients}
        self.limits = {c.namespace: c.actuator.limits(self.settings.error_limit)
                       for c in self.clients}

    # --- configuration ----------------------------------------------------------------------

    def configure(self):
        """Put the settings of the run onto every graph copy.

        Sets the controller's ``output_limit`` and ``rule_table``, the load profile's
        ``scenario`` and the plant's ``initial_position`` (the scenario's first reference, where
        the ROS-free episode starts); checks the read-only ``control_period`` and ``n_substeps``
        of the plant and ``control_rate`` of the controller against the settings, and that
        the controller runs the settings' rule table (:meth:`_match_rules`: its read-only
        ``rules_file`` cannot be set from here).
        """
        settings = self.settings
        for client in self.clients:
            actuator = client.actuator
            actuator.check_fixed(settings.control_period, settings.n_substeps)
            fixed_opening = actuator.fixed_leakage_opening(settings.leakage_openings)
            if fixed_opening is not None:
                self._leakage[client.namespace] = fixed_opening
            rate = client.get_parameters(CONTROLLER, ['control_rate'])['control_rate']
            if abs(rate * settings.control_period - 1.0) > 1e-9:
                raise TunerError(f'control_period={settings.control_period!r} is not allowed: '
                                 f'the controller in namespace {client.namespace!r} runs at '
                                 f'control_rate={rate!r} Hz (read-only)')
            client.set_parameters(CONTROLLER, output_limit=settings.output_limit,
                                  **self._match_rules(client))
            scenario = settings.scenario if settings.scenario in SCENARIO_NAMES else str(
                Path(settings.scenario).resolve())
            if client.get_parameters(LOAD_PROFILE, ['scenario'])['scenario'] != scenario:
                client.set_parameters(LOAD_PROFILE, scenario=scenario)
            actuator.set_initial_position(self._initial_position())

    def _match_rules(self, client):
        """The controller parameters that make ``client``'s controller run the settings' rule
        table (``{'rule_table': name}`` or none); raise TunerError if it cannot, since graph
        and batch fitness of two tables are not comparable.

        A controller with a ``rules_file`` is compared by the hash of the table it answers on
        its ``rules`` service, never by reading its path here (a relative path, another host,
        a file edited since the controller started)."""
        settings = self.settings
        rules_file = client.get_parameters(CONTROLLER, ['rules_file'])['rules_file']
        if not rules_file:
            name = builtin_table_name(settings.rules)
            if name is not None:
                return {'rule_table': name}
            graph = "rule_table (no rules_file, which is read-only: it is set at start-up)"
        else:
            running = client.running_rules()
            if running.sha256 == rules_sha256(settings.rules):
                return {}
            graph = running.rule_base
        raise TunerError(
            f'the controller in namespace {client.namespace!r} runs {graph}, the batch '
            f'evaluation {settings.rule_base}: graph and batch fitness of different rule tables '
            f'cannot be compared; start the controller with rules_file set to a file of the '
            f"batch's table (or give the tuner the controller's file as its rules_file)")

    def _initial_position(self):
        return float(load_scenario(self.settings.scenario).reference(0.0))

    # --- evaluation -------------------------------------------------------------------------

    @property
    def episodes_per_particle(self):
        """Episodes per particle: one per leakage opening of the settings."""
        return len(self.settings.leakage_openings)

    def close(self):
        """Nothing to release: the clients and their node belong to the caller."""

    def evaluate(self, particles, bounds=None):
        """Fitness of each particle from graph episodes.

        Parameters
        ----------
        particles : array_like, shape (n_particles, 3)
            Columns ``[KI, KP, KU]``: error gain (1/m), error-rate gain (s/m), output gain (V).
        bounds : None
            The graph evaluator does not prune (:attr:`prunes`); anything else is refused.

        Returns
        -------
        numpy.ndarray, shape (n_particles,)
            Fitness (m s^2), ``+inf`` for a particle with a failed episode.

        Raises
        ------
        GraphError
            After ``max_consecutive_errors`` episodes in a row failed with a service or
            transport error.
        """
        if bounds is not None:
            raise TunerError('bounds are not allowed with the graph evaluator: it runs every '
                             'episode in full (set pruning false)')
        particles = np.asarray(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != 3 or particles.shape[0] < 1:
            raise TunerError(f'particles shape {particles.shape} is not allowed: use '
                             '(n_particles, 3) columns [KI, KP, KU]')
        runs = self._run_particles([tuple(float(g) for g in row) for row in particles],
                                   iteration=self.iteration, scored=self._keep_best)
        self.iteration += 1
        return np.array([run.fitness for run in runs])

    def _keep_best(self, run, particle):
        # Called as each gain set is scored, so that only the best one's messages (about
        # 80 000 per 20 s episode) stay in memory, not a whole swarm's.
        previous = self.best
        if previous is None or run.fitness < previous.fitness:
            self.best = run
        self._record_initial(run, particle)
        for other in (previous, run):
            if other is not None and other is not self.best:
                _discard_logs(other)

    def run_gains(self, gains, record_path=None, metadata=None):
        """Run one gain set through the graph (every leakage opening) and score it.

        Parameters
        ----------
        gains : sequence of float
            ``(KI, KP, KU)``.
        record_path : str or pathlib.Path, optional
            MCAP log of the episode (with several leakage openings, ``_x0-<j>`` is added
            before the suffix for opening j > 0).
        metadata : dict, optional
            Extra metadata for the log (e.g. ``label``).

        Returns
        -------
        GainsRun
        """
        gains = tuple(float(g) for g in gains)
        if len(gains) != 3:
            raise TunerError(f'gains={gains!r} is not allowed: use (KI, KP, KU)')
        run = self._run_particles([gains], iteration=None)[0]
        if record_path is not None:
            self._write(run, record_path, dict(metadata or {}))
            _discard_logs(run)
        return run

    def write_best_episodes(self, path=None):
        """Write the episodes of the best gain set evaluated so far (``record_dir/best.mcap``).

        Returns
        -------
        list of pathlib.Path
            Written logs (empty without a best or without episodes).
        """
        if self.best is None:
            return []
        if path is None:
            if self.record_dir is None:
                return []
            path = self.record_dir / 'best.mcap'
        return self._write(self.best, path, {'label': 'best of the search'})

    def _run_particles(self, gain_sets, iteration, scored=None):
        """Run and score ``gain_sets``; ``scored(run, index)`` once each one's episodes ended."""
        openings = self.settings.leakage_openings
        jobs = [(i, j) for i in range(len(gain_sets)) for j in range(len(openings))]
        episodes = [[None] * len(openings) for _ in gain_sets]
        errors = [[''] * len(openings) for _ in gain_sets]
        runs = [None] * len(gain_sets)
        width = len(self.clients)
        for start in range(0, len(jobs), width):
            wave = list(zip(self.clients, jobs[start:start + width]))
            results = (self._run_wave_sim(wave, gain_sets) if self.mode == 'sim'
                       else self._run_wave_realtime(wave, gain_sets))
            for (client, (i, j)), (episode, error) in zip(wave, results):
                episodes[i][j], errors[i][j] = episode, error
                self._count(client, episode, error)
                if self.record == 'all' and self.record_dir is not None and episode is not None:
                    episode.write_log(self._all_path(iteration, i, j),
                                      self._metadata(gain_sets[i], iteration, i, j, episode))
                if j == len(openings) - 1:
                    runs[i] = self._score(gain_sets[i], episodes[i], errors[i])
                    if scored is not None:
                        scored(runs[i], i)
        return runs

    def _prepare(self, client, gains, opening):
        if self._leakage.get(client.namespace) != opening:
            client.set_plant_parameters(leakage_opening=opening)
            self._leakage[client.namespace] = opening
        client.set_gains(*gains)

    def _run_wave_sim(self, wave, gain_sets):
        openings = self.settings.leakage_openings
        results = [(None, '')] * len(wave)

        def prepared(indices):
            ready = []
            for index in indices:
                client, (i, j) = wave[index]
                try:
                    self._prepare(client, gain_sets[i], openings[j])
                    ready.append(index)
                except GraphError as error:
                    results[index] = (None, str(error))
            return ready

        pending = prepared(range(len(wave)))
        for attempt in range(1 + self.transport_retries):
            if not pending:
                break
            try:
                episodes = self._run_concurrently([wave[index][0] for index in pending])
            except GraphError as error:
                # A timeout or samples lost on the way to this client: the episode itself is
                # deterministic, so the wave runs again.
                self._leakage.clear()
                for index in pending:
                    results[index] = (None, str(error))
                if attempt < self.transport_retries:
                    self.logger.warning(f'graph episodes failed ({error}); running the wave '
                                        'again')
                    pending = prepared(pending)
                    continue
                break
            retry = []
            for index, episode in zip(pending, episodes):
                results[index] = (episode, '')
                if _transport_abort(episode) and attempt < self.transport_retries:
                    self.logger.warning(
                        f'episode {episode.episode} in namespace {episode.namespace!r} '
                        f'aborted by the transport ({episode.reason}); the lockstep episode is '
                        'deterministic, so it runs again')
                    retry.append(index)
            pending = retry
        return results

    def _run_concurrently(self, clients):
        limits = [self.limits[c.namespace] for c in clients]
        if any(other != limits[0] for other in limits):
            return [run_episodes([c], self.settings.duration, self.timeout, own, self.progress)[0]
                    for c, own in zip(clients, limits)]
        return run_episodes(clients, self.settings.duration, self.timeout, limits[0],
                            self.progress)

    def _run_wave_realtime(self, wave, gain_sets):
        openings = self.settings.leakage_openings
        results = []
        for client, (i, j) in wave:
            rollback = self._rollbacks[client.namespace]
            try:
                if self._leakage.get(client.namespace) != openings[j]:
                    client.set_plant_parameters(leakage_opening=openings[j])
                    self._leakage[client.namespace] = openings[j]
                episode = rollback.evaluate(gain_sets[i], self.settings.duration, self.timeout,
                                            self.limits[client.namespace])
                results.append((episode, ''))
            except GraphError as error:
                self._leakage.pop(client.namespace, None)
                results.append((None, str(error)))
        return results

    def _count(self, client, episode, error):
        self.episodes_run += 1
        if error:
            self._consecutive_errors += 1
            self.logger.warning(f'graph episode in namespace {client.namespace!r} failed, '
                                f'fitness +inf: {error}')
            if self._consecutive_errors >= self.max_consecutive_errors:
                raise GraphError(f'{self._consecutive_errors} graph episodes in a row failed '
                                 f'(last: {error}); the graph is not answering, so the run '
                                 'stops (the checkpoint keeps the completed iterations)')
            return
        self._consecutive_errors = 0
        if not episode.ok:
            self.logger.info(f'graph episode {episode.episode} in namespace '
                             f'{client.namespace!r} {episode.status} ({episode.ending}), '
                             f'fitness +inf: {episode.reason}')

    def _score(self, gains, episodes, errors):
        itae = np.array([[math.inf if e is None else e.itae for e in episodes]])
        variation = None
        if self.settings.variation_weight > 0.0:
            values = []
            for e in episodes:
                if e is None or not e.ok or not np.all(np.isfinite(e.command)):
                    values.append(math.nan)
                else:
                    values.append(analysis.total_variation(e.command))
            variation = np.array([values])
            # A completed episode whose commands were not all recorded cannot be scored.
            itae = np.where(np.isnan(variation), math.inf, itae)
        fitness = float(combine_fitness(itae, variation, self.settings.fitness_settings())[0])
        return GainsRun(gains=gains, fitness=fitness, episodes=episodes, errors=errors)

    # --- recording --------------------------------------------------------------------------

    def _metadata(self, gains, iteration, particle, opening_index, episode):
        settings = self.settings
        return {
            'iteration': iteration, 'particle': particle,
            'gains': dict(zip(GAIN_NAMES, gains)),
            **dict(zip(GAIN_NAMES, gains)),
            'leakage_opening': settings.leakage_openings[opening_index],
            'scenario': settings.scenario, 'duration': settings.duration,
            'control_period': settings.control_period, 'rule_table': settings.rule_table,
            'rules': settings.rule_base,
            'output_limit': settings.output_limit, 'seed': settings.seed,
            'algorithm': settings.algorithm, 'evaluator': 'graph',
            'itae': episode.itae,
        }

    def _all_path(self, iteration, particle, opening_index):
        name = 'verify' if iteration is None else f'iter{iteration:04d}'
        return self.record_dir / f'{name}_particle{particle:03d}_x0-{opening_index}.mcap'

    def _record_initial(self, run, particle):
        if (self._initial_recorded or self.record != 'initial_and_best'
                or self.record_dir is None):
            return
        if run.gains == tuple(self.settings.initial_gains):
            self._initial_recorded = True
            if (self.record_dir / 'initial.mcap').exists():
                # Already recorded (by the tuner node before the search, or before a resume).
                return
            self._write(run, self.record_dir / 'initial.mcap',
                        {'label': 'initial gains', 'iteration': self.iteration,
                         'particle': particle})

    def _write(self, run, path, extra):
        path = Path(path)
        written = []
        for j, episode in enumerate(run.episodes):
            if episode is None or episode.steps == 0:
                continue
            target = path if j == 0 else path.with_name(f'{path.stem}_x0-{j}{path.suffix}')
            metadata = self._metadata(run.gains, extra.get('iteration'),
                                      extra.get('particle'), j, episode)
            metadata.update(extra, fitness=run.fitness)
            written.append(episode.write_log(target, metadata))
        return written


@dataclasses.dataclass(frozen=True, eq=False)
class Verification:
    """A gain set scored by the graph and by the batch evaluator.

    Attributes
    ----------
    gains : tuple of float
        ``(KI, KP, KU)``.
    graph_fitness, batch_fitness : float
        Fitness from the graph episodes and from the ROS-free batch episodes (m s^2).
    relative_difference : float
        ``|graph - batch| / |batch|`` (0 when equal, ``inf`` if only one is finite).
    run : GainsRun
        The graph episodes.
    """

    gains: tuple
    graph_fitness: float
    batch_fitness: float
    relative_difference: float
    run: GainsRun


def verify_gains(graph_evaluator, batch_evaluator, gains, record_path=None, metadata=None):
    """Run ``gains`` through the graph and the batch evaluator and compare the fitness.

    Parameters
    ----------
    graph_evaluator : GraphEvaluator
    batch_evaluator : ehas_pso_tuner.fitness.BatchEvaluator
        Built from the same settings (``tuning.make_batch_evaluator``).
    gains : sequence of float
        ``(KI, KP, KU)``.
    record_path : str or pathlib.Path, optional
        MCAP log of the graph episode.
    metadata : dict, optional
        Extra log metadata (e.g. ``label``).

    Returns
    -------
    Verification
    """
    run = graph_evaluator.run_gains(gains, record_path, metadata)
    batch = float(batch_evaluator.evaluate(np.array([run.gains]))[0])
    return Verification(gains=run.gains, graph_fitness=run.fitness, batch_fitness=batch,
                        relative_difference=_relative_difference(run.fitness, batch), run=run)
