"""A running graph episode: its end, its limits, its record; several at once; gain rollback."""
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from ehas_graph.accounting import DEGRADED_MISSED_FRACTION
from ehas_graph.contract import CONTROLLER, LOAD_PROFILE, PLANT, RELIABLE_REPAIR_S, STATE_TOPIC
from ehas_graph.diagnostics import DIAGNOSTICS_PERIOD
from ehas_graph.stamps import seconds_to_ns
from ehas_pso_tuner.episode import itae_on_grid
from ehas_pso_tuner.errors import GraphError
from ehas_pso_tuner.graph.loop_report import abort_ending, disarm_ending, has_silence, \
    latency_summary
from ehas_pso_tuner.graph.recording import RecordingIncomplete

# Executor wait between recorder drains (s). Every executor pass costs tens of microseconds of
# Python, so a shorter wait only burns the CPU the lockstep needs; the readers' depth holds
# what arrives in between, and an episode's end is seen at most this late.
POLL_S = 0.005
#: Sim episodes re-run when samples were lost on the way to this recorder (they are
#: deterministic, so a re-run records the same episode).
RECORD_RETRIES = 2
#: Realtime episodes: longest wait (s) after the end for the controller's next ``/diagnostics``
#: status, which holds its latency over the whole episode (it reports once a second; with 1.5 s
#: a client at a load of 12 on 2 cores missed it twice in five episodes).
REPORT_WAIT_S = DIAGNOSTICS_PERIOD + 1.5


@dataclasses.dataclass(frozen=True, eq=False)
class GraphEpisode:
    """One episode recorded from the graph (SI units, one row per control period).

    Attributes
    ----------
    namespace : str
        Graph copy it ran on.
    episode : int
        Episode number announced by the plant (-1 without a plant node).
    status : str
        ``'completed'``, ``'aborted'`` (by the plant) or the ending this client aborted it for
        (``'error_limit'``, ``'stroke_limit'``, ``'watchdog_disarm'``, ``'driver_silence'``,
        ``'interrupted'``).
    reason : str
        Why it was aborted (``''`` when completed).
    ending : str
        Why it ended, one of ``ehas_graph.contract.EPISODE_ENDINGS``, from the nodes' own
        accounting: ``'completed'``, a limit of this client, the controller's disarm (realtime:
        its ``/diagnostics``; a fault of its safety core is ``'watchdog_disarm'``, or
        ``'driver_silence'`` when this client's record has the same feedback silence; on
        request or at its stop ``'interrupted'``), the plant's abort (``'interrupted'`` for a
        reset or shutdown by someone else, else ``'aborted'``).
    mode : str
        ``'sim'`` or ``'realtime'``.
    control_period : float
        T (s).
    time : numpy.ndarray
        ``t_k = k T`` (s).
    reference, reference_rate : numpy.ndarray
        ``r_k`` (m), its rate (m/s).
    position, velocity, hydraulic_force : numpy.ndarray
        Feedback ``y_k`` (m), piston velocity (m/s), hydraulic force (N).
    command : numpy.ndarray
        Valve command answering the feedback of step k (V); NaN where none was recorded.
    load : numpy.ndarray
        Load force (N, positive opposes extension).
    steps : int
        Sim mode: control periods with feedback recorded. Realtime mode: ``actuator/state``
        samples received in the episode window (the grid columns interpolate between them, so
        their length says nothing about what ran).
    itae : float
        ``sum_k t_k |r_k - y_k| T`` (m s^2); ``inf`` unless completed within the limits.
    executed_steps : dict
        What really happened in the episode window, by source: ``'plant'`` the periods the
        plant integrated (its own count in episode/status), ``'fuzzy_controller'`` the
        commands this client received (realtime, when commands are recorded),
        ``'actuator/state'`` the feedback samples it received (realtime).
    missed_fraction : float
        Largest ``1 - executed / steps_total`` of the plant's and the controller's entries of
        ``executed_steps`` (0 in sim mode; a driver's sample rate is its own choice).
    degraded : bool
        A completed realtime episode whose ``missed_fraction`` exceeds
        ``ehas_graph.accounting.DEGRADED_MISSED_FRACTION`` (1e-2): its ITAE measures the
        machine as much as the gains.
    latency : dict or None
        Realtime mode: the loop's latencies in the episode, each a ``LatencyStatistics``
        summary (``median_s``, ``p99_s``, ``max_s``, ``samples``, ``negative``) or None where
        no node reported it: ``'sample_to_command'`` (the controller: a sample's stamp to the
        publish of the command computed from it, from its arming to its report after the end),
        ``'sample_to_apply'`` and ``'arrival_to_apply'`` (the plant in this episode, or a
        driver since its start-up: the sample's stamp, and the command's arrival, to its
        application). None in sim mode (a lockstep has no latency).
    log : ehas_log.bag.capture.MessageLog or None
        The episode's messages as this client received them (bytes, reception and publish
        times, the publishers' offered QoS), from the reset to the end of the record (without a
        plant node: from the episode's start); :meth:`write_log` writes its MCAP log. The
        arrays above were decoded from exactly these messages.
    """

    namespace: str
    episode: int
    status: str
    reason: str
    mode: str
    control_period: float
    time: np.ndarray
    reference: np.ndarray
    reference_rate: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    hydraulic_force: np.ndarray
    command: np.ndarray
    load: np.ndarray
    steps: int
    itae: float
    executed_steps: dict
    missed_fraction: float
    degraded: bool
    ending: str = 'completed'
    latency: object = None
    log: object = None

    @property
    def ok(self):
        """bool: completed and within the limits (the ITAE is finite)."""
        return self.status == 'completed'

    def write_log(self, path, metadata):
        """Write the episode's MCAP log: its messages as the graph published them.

        The log holds every message the client received in the episode (the contract topics of
        the graph copy's namespace and its clock: the bytes, logged at their reception time with
        their source timestamp as publish time, and each topic's offered QoS), so
        ``analysis.load_log`` of it gives this episode's arrays. It is written to
        ``.NAME.part`` and renamed over ``path`` once finalised, so an interrupted write leaves
        no partial log.

        Parameters
        ----------
        path : str or pathlib.Path
            Output ``.mcap`` (replaced if it exists; its directory is created).
        metadata : dict
            The caller's settings (label, iteration, particle, gains, ...), stored in the log's
            ``ehas`` metadata record together with the episode's number, status, reason,
            ending, mode, namespace, ITAE and (realtime) latencies.

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        GraphError
            If the episode has no log (not recorded from a graph, or its messages were dropped,
            e.g. by the graph evaluator once its gain set could no longer be the best).
        """
        path = Path(path)
        if self.log is None or self.log.discarded:
            raise GraphError(f'episode {self.episode} in namespace {self.namespace!r} has no '
                             'messages to log (its log was not kept)')
        settings = dict(metadata, episode=self.episode, status=self.status, reason=self.reason,
                        ending=self.ending, mode=self.mode, namespace=self.namespace,
                        itae=self.itae, latency=self.latency)
        path.parent.mkdir(parents=True, exist_ok=True)
        return self.log.write(path, settings)

    def summary(self):
        """One line: status, the steps that really ran out of those due, degraded, ITAE."""
        due = self.time.size
        executed = ', '.join(f'{name} {count}' for name, count in self.executed_steps.items())
        text = (f'episode {self.episode} {self.status}'
                + (f' ({self.ending})' if self.ending != self.status else '')
                + f': {self.steps} of {due} steps' + (f' ({executed})' if executed else ''))
        if self.degraded:
            text += (f'; DEGRADED: {self.missed_fraction:.1%} of the periods missed (more '
                     f'than {DEGRADED_MISSED_FRACTION:.0%})')
        text += f', ITAE {self.itae:.6g} m s^2'
        text += f' ({self.reason})' if self.reason else ''
        return text + ''.join(f'; {line}' for line in self.latency_lines())

    def latency_lines(self):
        """One phrase per reported latency, e.g. ``sample_to_command median 0.41 ms, p99
        1.2 ms (19890 commands)``; empty in sim mode."""
        lines = []
        for name, summary in (self.latency or {}).items():
            if summary and summary['samples']:
                lines.append(f"{name} median {summary['median_s'] * 1e3:.3g} ms, p99 "
                             f"{summary['p99_s'] * 1e3:.3g} ms ({summary['samples']} commands)")
        return lines


def spin_until(clients, predicate, timeout, what):
    """Spin the clients' shared executor and drain their recorders until ``predicate()``."""
    deadline = time.monotonic() + timeout
    while True:
        for client in clients:
            client.poll_recorder()
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise GraphError(f'timed out after {timeout:g} s waiting for {what} (namespaces '
                             f'{[client.namespace for client in clients]})')
        clients[0].executor.spin_once(timeout_sec=POLL_S)


class EpisodeRun:
    """One running episode of a GraphClient: its announcement, recorder and abort monitor."""

    def __init__(self, client, ready, duration, limits, fallback_gains, recorder):
        self.client = client
        self.recorder = recorder
        self.limits = limits
        self.fallback_gains = fallback_gains
        self.episode = ready.get('episode', -1)
        self.control_period = float(ready.get('control_period') or 0.0) or \
            1.0 / client.get_parameters(CONTROLLER, ['control_rate'])['control_rate']
        self.period_ns = seconds_to_ns(self.control_period)
        self.duration = float(duration if duration is not None else ready['duration'])
        self.steps_total = round(self.duration / self.control_period)
        self.start_ns = ready.get('start_time_ns')
        self.mode = ready.get('mode') or client.mode
        self.abort_reason = ''
        self.abort_status = ''
        #: Stamp (ns) of the sample or the controller status that made this client abort.
        self.abort_ns = None
        self.end_status = None
        self.ended_at = None
        #: Realtime: the client's clock (ns) when the end was seen, and the wall deadline for
        #: the controller's report after it.
        self.ended_ns = None
        self._report_deadline = None

    @property
    def steps_recorded(self):
        """int: control periods whose feedback this client has recorded so far (<= total)."""
        return min(len(self.recorder.state), self.steps_total)

    def poll(self):
        """Check new samples against the limits; return True once the episode has ended."""
        if self.end_status is None and self.mode == 'realtime':
            self._check_controller()
        if self.end_status is None:
            self._check_limits()
        if self.end_status is None:
            self.client.actuator.poll_end(self)
        if self.end_status is None:
            return False
        if self.mode == 'realtime' and not self._reported():
            return False
        # Every sample the result needs must have arrived before it is built; result() reports
        # what is still missing after the grace period.
        if self.abort_status or self.end_status.get('status') != 'completed':
            return True
        if self.mode == 'sim':
            # A lockstep faster than this client completes before every sample was checked;
            # the record must still end where the batch episode would have stopped.
            self._check_limits()
            if self.abort_status:
                return True
        if self.ended_at is None:
            self.ended_at = time.monotonic()
        # Samples lost on the way come back by a reliable repair, which may take a heartbeat.
        if time.monotonic() - self.ended_at > RELIABLE_REPAIR_S:
            return True
        return self._sim_complete() if self.mode == 'sim' else self._realtime_covered()

    def _reported(self):
        # The controller's status after the end holds its latency over the whole episode; the
        # end is the window's end at the latest (a lagging client sees it late).
        if self.ended_ns is None:
            now_ns = self.client.node.get_clock().now().nanoseconds
            self.ended_ns = now_ns if self.start_ns is None else min(
                now_ns, self.start_ns + self.steps_total * self.period_ns)
            self._report_deadline = time.monotonic() + REPORT_WAIT_S
        return (self.client.loop_reports.controller_status_after(self.ended_ns) is not None
                or time.monotonic() > self._report_deadline)

    def _disarm_ending(self, until_ns):
        # (ending, reason) if the controller disarmed between the start and until_ns.
        disarm = self.client.loop_reports.controller_disarm(self.start_ns, until_ns)
        if disarm is None:
            return None
        stamp, cause, reason, feedback_timeout = disarm
        # The watchdog's timeout when it fired (it may be changed at run time).
        silent = has_silence(sorted(self.recorder.state), self.start_ns, stamp,
                             seconds_to_ns(feedback_timeout))
        ending = disarm_ending(cause, silent)
        return ending, f'{ending}: {CONTROLLER} disarmed ({cause}): {reason}'

    def _check_controller(self):
        if self.start_ns is None:
            return
        # A disarm after the window's end (e.g. the controller stopped) ends nothing.
        ending = self._disarm_ending(min(self.client.node.get_clock().now().nanoseconds,
                                         self.start_ns + self.steps_total * self.period_ns))
        if ending is not None:
            self._abort(*ending)

    def _realtime_covered(self):
        last = self.start_ns + (self.steps_total - 1) * self.period_ns
        recorder = self.recorder
        return (recorder.state and max(recorder.state) >= last and recorder.reference
                and recorder.latest_reference[0] >= last)

    def _sim_complete(self):
        steps = self.end_status.get('steps', self.steps_total)
        window = range(self.start_ns, self.start_ns + steps * self.period_ns, self.period_ns)
        tables = [self.recorder.state, self.recorder.reference]
        if self.client.record_command_and_load:
            tables += [self.recorder.command, self.recorder.load]
        return all(s in table for table in tables for s in window)

    def _check_limits(self):
        if self.start_ns is None:
            return
        recorder = self.recorder
        done = 0
        for stamp in recorder.unchecked:
            if stamp < self.start_ns:
                done += 1
                continue
            reference = self._reference_at(stamp)
            if reference is None:
                break
            done += 1
            reason = self.limits.violation(reference, recorder.state[stamp][0])
            if reason:
                self.abort_ns = stamp
                self._abort(reason.split(':', 1)[0], reason)
                break
        del recorder.unchecked[:done]

    def _reference_at(self, stamp):
        if self.mode == 'sim':
            sample = self.recorder.reference.get(stamp)
            return None if sample is None else sample[0]
        # Real time: the reference in effect when the sample was measured. The newest one
        # received would charge this client's own lag (a burst of late samples checked at once)
        # times the reference rate to the controller.
        return self.recorder.reference_held(stamp)

    def _abort(self, ending, reason):
        client = self.client
        self.abort_status, self.abort_reason = ending, reason
        if self.fallback_gains is not None:
            client.set_gains(*self.fallback_gains)
        # Hold the reference at the scenario start, and stop the plant's episode if it has one.
        client.trigger(f'{LOAD_PROFILE}/reset')
        client.actuator.stop()
        self.end_status = {'status': self.abort_status, 'reason': reason}
        client.node.get_logger().warning(
            f'episode {self.episode} in namespace {client.namespace!r} aborted: {reason}')

    def result(self):
        """Build the GraphEpisode from the recorded samples."""
        self.client.stop_recording()
        n = self.steps_total
        period = self.control_period
        time_grid = np.arange(n) * period
        status = self.abort_status or self.end_status.get('status', 'aborted')
        reason = self.abort_reason or self.end_status.get('reason', '')
        if self.mode == 'realtime' and status in ('completed', 'error_limit', 'stroke_limit'):
            # A limit broken after the controller disarmed (0 V) is the disarm's doing.
            disarmed = self._disarm_ending(self.start_ns + n * self.period_ns
                                           if self.abort_ns is None else self.abort_ns)
            if disarmed is not None:
                status, reason = disarmed
        ending = abort_ending(reason) if status == 'aborted' else status
        columns = self._sim_columns(n) if self.mode == 'sim' else self._realtime_columns(n)
        executed = self._executed_steps(n)
        steps = (int(np.count_nonzero(np.isfinite(columns['position']))) if self.mode == 'sim'
                 else executed[STATE_TOPIC])
        # The loops' own periods; a driver's sample rate is its own (docs/driver.md).
        missed = 0.0 if self.mode == 'sim' else max(
            [max(0.0, 1.0 - count / n) for name, count in executed.items()
             if name in (PLANT, CONTROLLER)], default=0.0)
        if status == 'completed' and self.mode == 'sim' and self.recorder.conflicts:
            raise GraphError(f'episode {self.episode}: {self.recorder.conflicts} samples arrived '
                             f'twice with the same stamp and different values; the lockstep is '
                             f'broken')
        itae = math.inf
        if status == 'completed':
            # Sim mode: every signal of every step exists; real time: the ITAE's two.
            needed = ('position', 'reference', 'command', 'load') if (
                self.mode == 'sim' and self.client.record_command_and_load) \
                else ('position', 'reference')
            missing = {name: int(np.count_nonzero(np.isnan(columns[name]))) for name in needed}
            missing = {name: count for name, count in missing.items() if count}
            if missing:
                raise RecordingIncomplete(
                    f'episode {self.episode} in namespace {self.client.namespace!r}: samples '
                    f'{missing} of {n} control periods never reached this client (a reliable '
                    f'writer drops what its history depth cannot hold while a reader lags); '
                    f'the episode record would be wrong')
            itae = itae_on_grid(np.ascontiguousarray(columns['reference'], dtype=float),
                                np.ascontiguousarray(columns['position'], dtype=float), period)
        return GraphEpisode(namespace=self.client.namespace, episode=self.episode,
                            status=status, reason=reason, mode=self.mode,
                            control_period=period, time=time_grid, steps=steps, itae=itae,
                            executed_steps=executed, missed_fraction=missed,
                            degraded=status == 'completed' and missed > DEGRADED_MISSED_FRACTION,
                            ending=ending, latency=self._latency(),
                            log=self.client.actuator.episode_log(self), **columns)

    def _latency(self):
        if self.mode == 'sim':
            return None
        controller = self.client.loop_reports.controller_status_after(self.ended_ns)
        applied = self.client.actuator.applied_latency(self) or {}
        return {'sample_to_command': None if controller is None else latency_summary(
                    controller, 'episode_sample_to_command'),
                'sample_to_apply': applied.get('sample_to_apply'),
                'arrival_to_apply': applied.get('arrival_to_apply')}

    def _executed_steps(self, n):
        executed = {}
        if self.end_status.get('steps') is not None:
            executed[PLANT] = int(self.end_status['steps'])
        if self.mode == 'sim':
            return executed
        end_ns = self.start_ns + n * self.period_ns
        if self.client.record_command_and_load:
            executed[CONTROLLER] = sum(1 for stamp in self.recorder.command_stamps
                                       if self.start_ns <= stamp < end_ns)
        executed[STATE_TOPIC] = sum(1 for stamp in self.recorder.state
                                    if self.start_ns <= stamp < end_ns)
        return executed

    def _sim_columns(self, n):
        recorder = self.recorder
        columns = {name: np.full(n, np.nan) for name in
                   ('reference', 'reference_rate', 'position', 'velocity', 'hydraulic_force',
                    'command', 'load')}
        for table, names in ((recorder.state, ('position', 'velocity', 'hydraulic_force')),
                             (recorder.reference, ('reference', 'reference_rate')),
                             (recorder.command, ('command',)), (recorder.load, ('load',))):
            for stamp, value in table.items():
                offset = stamp - self.start_ns
                k, rest = divmod(offset, self.period_ns)
                if rest or not 0 <= k < n:
                    continue
                values = value if isinstance(value, tuple) else (value,)
                for name, v in zip(names, values):
                    columns[name][k] = v
        # Reference and feedback of a step must both exist; a gap would bias the ITAE.
        gaps = np.isnan(columns['reference']) & np.isfinite(columns['position'])
        columns['position'][gaps] = np.nan
        return columns

    def _realtime_columns(self, n):
        recorder = self.recorder
        grid = self.start_ns + np.arange(n) * self.period_ns
        columns = {}
        for table, names in ((recorder.state, ('position', 'velocity', 'hydraulic_force')),
                             (recorder.reference, ('reference', 'reference_rate')),
                             (recorder.command, ('command',)), (recorder.load, ('load',))):
            stamps = np.array(sorted(table), dtype=np.int64)
            values = np.array([table[s] if isinstance(table[s], tuple) else (table[s],)
                               for s in stamps], float).reshape(len(stamps), len(names))
            for i, name in enumerate(names):
                column = np.full(n, np.nan)
                if stamps.size:
                    inside = (grid >= stamps[0]) & (grid <= stamps[-1])
                    column[inside] = np.interp(grid[inside], stamps, values[:, i])
                columns[name] = column
        gaps = np.isnan(columns['reference']) & np.isfinite(columns['position'])
        columns['position'][gaps] = np.nan
        return columns


def run_episodes(clients, duration=None, timeout=None, limits=None, progress=None):
    """Run one episode on each graph copy at the same time.

    Parameters
    ----------
    clients : sequence of GraphClient
        One per namespace; they must share one node (one executor spins them all).
    duration, timeout, limits
        As for :meth:`GraphClient.run_episode`.
    progress : callable, optional
        ``progress(done, total)`` at every poll (every few milliseconds: it must be cheap):
        control periods recorded so far and in all, summed over the copies.

    Returns
    -------
    list of GraphEpisode
        In the order of ``clients``.
    """
    clients = list(clients)
    if len({id(c.executor) for c in clients}) > 1:
        raise GraphError('clients must share one node/executor to run episodes concurrently')
    results = [None] * len(clients)
    pending = list(range(len(clients)))
    for attempt in range(RECORD_RETRIES + 1):
        runs = [clients[i].start_episode(duration, limits) for i in pending]
        deadline_s = max(run.client.episode_timeout(run, timeout) for run in runs)

        def ended():
            # Every run is polled each round (no short-circuit): each one checks its limits.
            done = all([run.poll() for run in runs])
            if progress is not None:
                progress(sum(run.steps_recorded for run in runs),
                         sum(run.steps_total for run in runs))
            return done

        spin_until(clients, ended, deadline_s, f'episodes {[run.episode for run in runs]} to end')
        retry = []
        for i, run in zip(pending, runs):
            try:
                results[i] = run.result()
            except RecordingIncomplete as exc:
                if run.mode != 'sim' or attempt == RECORD_RETRIES:
                    raise
                run.client.node.get_logger().warning(f'{exc}; re-running the episode')
                retry.append(i)
        if not retry:
            break
        pending = retry
    return results


class GainRollback:
    """Evaluate gains on a live graph, putting the last good gains back after an abort.

    The tuner's real-time evaluator: a particle whose episode breaks a limit (tracking error or
    stroke) is aborted at once and the controller gets the last gains that completed an episode,
    so a real actuator is never left running on gains known to be bad.

    Parameters
    ----------
    client : GraphClient
        The graph copy to use.
    last_good : tuple of float, optional
        Known-good (KI, KP, KU); default: the controller's current gains.
    """

    def __init__(self, client, last_good=None):
        self.client = client
        self.last_good = tuple(client.get_gains() if last_good is None else last_good)

    def evaluate(self, gains, duration=None, timeout=None, limits=None):
        """Run one episode with ``gains`` = (KI, KP, KU); return its :class:`GraphEpisode`.

        A completed episode makes ``gains`` the new last good set; an aborted one (by a limit
        or by the plant) or a failed one leaves the controller on the last good set. Refused
        gains raise :class:`ParameterRefused` and change nothing.
        """
        try:
            episode = self.client.run_episode(duration, timeout, limits, self.last_good, gains)
        except GraphError:
            self.client.set_gains(*self.last_good)
            raise
        if episode.ok:
            self.last_good = tuple(float(g) for g in gains)
        else:
            self.client.set_gains(*self.last_good)
        return episode
