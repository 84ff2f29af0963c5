"""Node settings and the lockstep episode of the plant node (ROS-free, testable without rclpy).

The stamps, :class:`~ehas_graph.stamps.StampBuffer` and the node runtime the three nodes share
are in the ``ehas_graph`` package.
"""
import dataclasses

import numpy as np

from ehas_graph.stamps import StampBuffer, seconds_to_ns
from ehas_plant import loop_delay, model
from ehas_plant.errors import PlantError, check_number


@dataclasses.dataclass(frozen=True)
class SimulationSettings:
    """How the plant node runs the model (everything that is not a physical parameter).

    Parameters
    ----------
    control_period : float
        T (s): one lockstep step (sim) or the integration timer period (realtime); it must be a
        whole number of nanoseconds so that stamps ``start + k T`` are exact.
    n_substeps : int
        RK4 substeps per control period, >= 1.
    initial_position : float
        Position the plant is reset to (m), within the stroke.
    episode_duration : float
        Episode length (s); ``round(episode_duration / T)`` >= 1 steps.
    diagnostics_decimation : int
        Publish ``actuator/diagnostics`` every this many steps; 0 never.
    clock_decimation : int
        Sim mode: publish ``/clock`` every this many steps (and at every episode start and end),
        >= 1. The load profile refills its lookahead window on ``/clock``: a decimation of
        ``lookahead_steps`` or more stalls the lockstep until ``lockstep_timeout``.
    lockstep_timeout : float
        Sim mode: wall seconds to wait for a matching command or load before aborting, > 0.
    state_retransmit_interval : float
        Sim mode: wall seconds without the current step's command after which the plant sends
        that step's state again, > 0. The lockstep readers are best effort (a reliable reader
        costs every publish a wake-up of the writer's event thread); re-sending the state by
        its stamp is what makes the exchange lossless.

    Raises
    ------
    PlantError
        If a value is out of range or of the wrong type; the message names it.
    """

    control_period: float = 1e-3
    n_substeps: int = model.DEFAULT_SUBSTEPS
    initial_position: float = 0.05
    episode_duration: float = 20.0
    diagnostics_decimation: int = 10
    clock_decimation: int = 50
    lockstep_timeout: float = 5.0
    state_retransmit_interval: float = 0.1

    def __post_init__(self):
        for name, unit in (('control_period', 's'), ('initial_position', 'm'),
                           ('episode_duration', 's'), ('lockstep_timeout', 's'),
                           ('state_retransmit_interval', 's')):
            object.__setattr__(self, name, check_number(name, getattr(self, name), unit))
        for name in ('n_substeps', 'diagnostics_decimation', 'clock_decimation'):
            object.__setattr__(self, name, check_number(name, getattr(self, name), 'steps',
                                                        integer=True))
        period_ns = self.control_period * 1e9
        if not (self.control_period > 0.0 and abs(period_ns - round(period_ns)) < 1e-6):
            raise PlantError(f'control_period = {self.control_period!r} s is not allowed; use a '
                             f'positive whole number of nanoseconds')
        if self.n_substeps < 1:
            raise PlantError(f'n_substeps = {self.n_substeps} is not allowed; use >= 1')
        if self.clock_decimation < 1:
            raise PlantError(f'clock_decimation = {self.clock_decimation} is not allowed; '
                             f'use >= 1')
        if self.diagnostics_decimation < 0:
            raise PlantError(f'diagnostics_decimation = {self.diagnostics_decimation} is not '
                             f'allowed; use >= 0 (0: never)')
        if self.lockstep_timeout <= 0.0:
            raise PlantError(f'lockstep_timeout = {self.lockstep_timeout!r} s is not allowed; '
                             f'use > 0')
        if self.state_retransmit_interval <= 0.0:
            raise PlantError(f'state_retransmit_interval = {self.state_retransmit_interval!r} s '
                             f'is not allowed; use > 0')
        if self.steps < 1:
            raise PlantError(f'episode_duration = {self.episode_duration!r} s is not allowed; '
                             f'use at least half a control_period ({self.control_period!r} s)')

    @property
    def control_period_ns(self):
        """T in integer nanoseconds."""
        return seconds_to_ns(self.control_period)

    @property
    def steps(self):
        """Control periods per episode, ``round(episode_duration / control_period)``."""
        return round(self.episode_duration / self.control_period)

    def replace(self, **changes):
        """Validated copy with ``changes`` applied (raises PlantError)."""
        names = [f.name for f in dataclasses.fields(self)]
        unknown = sorted(set(changes) - set(names))
        if unknown:
            raise PlantError(f'unknown plant node setting(s) {unknown}; known: {names}')
        return dataclasses.replace(self, **changes)


def check_initial_position(initial_position, parameters):
    """Raise PlantError unless ``initial_position`` (m) is within the stroke of ``parameters``."""
    if not 0.0 <= initial_position <= parameters.stroke:
        raise PlantError(f'initial_position = {initial_position!r} m is not allowed; use a '
                         f'position within the stroke [0, {parameters.stroke!r}] m')


def check_loop_delay(time_mode, parameters):
    """Raise PlantError unless the plant's ``loop_delay`` fits ``time_mode``.

    In sim mode the plant holds each command back by ``loop_delay`` (an emulated rig loop). In
    realtime mode the loop has its own latency, which the nodes measure and report, so an
    emulated delay on top of it would be counted twice: only 0 is allowed there.
    """
    if time_mode == 'realtime' and parameters.loop_delay != 0.0:
        raise PlantError(f'loop_delay = {parameters.loop_delay!r} s is not allowed in realtime '
                         f'mode: the realtime loop has its own latency (measured on '
                         f'/diagnostics); use 0, or sim mode to emulate a delay')


class LockstepEpisode:
    """One sim-mode episode: step k waits for the command and the load stamped ``s_k``.

    ``s_k = start_time_ns + k * control_period_ns``. :meth:`try_advance` integrates one control
    period with exactly the command and load of the current stamp, in the order of
    ``ehas_pso_tuner.episode.run_episode`` (measure, command, advance); the plant's
    ``loop_delay`` (fixed for the episode) holds each command back as that episode does, with
    the same kernels, so a lockstep episode with a delay equals the batch episode with it.

    When the plant re-sends a state (its command did not arrive in time), the controller answers
    again with the very command it sent for that stamp, and it may then arrive twice:
    :meth:`put_command` drops such a repeat, and refuses a different value for a stamp it
    already has.

    Parameters
    ----------
    number : int
        Episode number.
    state : numpy.ndarray
        Plant state at step 0 (modified in place).
    start_time_ns : int
        Stamp of step 0 (ns).
    settings : SimulationSettings
        Period, substeps and length of the episode (fixed for the episode).
    pvec : numpy.ndarray
        Plant parameter vector at the reset; its loop delay is fixed for the episode.
    """

    def __init__(self, number, state, start_time_ns, settings, pvec):
        self.number = number
        self.state = state
        self.start_time_ns = start_time_ns
        self.control_period = settings.control_period
        self.control_period_ns = settings.control_period_ns
        self.n_substeps = settings.n_substeps
        self.steps_total = settings.steps
        self.duration = settings.episode_duration
        self.step = 0
        self.commands = StampBuffer()
        self.loads = StampBuffer()
        self.last_command = 0.0
        #: Command the valve saw at the end of the last period (``last_command`` delayed).
        self.applied_command = 0.0
        self.last_load = 0.0
        self._whole_periods, self._delayed_substeps = loop_delay.loop_delay_split(
            pvec, self.control_period, self.n_substeps)
        self._history = np.zeros(loop_delay.delay_history_length(self._whole_periods))
        #: States re-sent (``state_retransmit_interval``) and repeated commands dropped.
        self.retransmissions = 0
        self.repeated_commands = 0

    @property
    def stamp(self):
        """Stamp of the current step (ns)."""
        return self.start_time_ns + self.step * self.control_period_ns

    @property
    def end_time_ns(self):
        """Stamp one period after the last step (ns): where the next episode starts."""
        return self.start_time_ns + self.steps_total * self.control_period_ns

    @property
    def done(self):
        """True after the last control period."""
        return self.step >= self.steps_total

    def missing(self):
        """What the current step still waits for (for a timeout message)."""
        stamp = self.stamp
        names = [name for name, buffer in (('actuator/valve_command', self.commands),
                                           ('scenario/load', self.loads)) if stamp not in buffer]
        return f'{" and ".join(names) or "nothing"} stamped {stamp} ns (step {self.step})'

    def repeats_applied_command(self, stamp, command):
        """True if ``command`` (V) stamped ``stamp`` (ns) is the command last applied."""
        return stamp == self.commands.last_served and command == self.last_command

    def put_command(self, stamp, command):
        """File the command ``command`` (V) stamped ``stamp`` (ns); return None, or why it was
        refused (see the class docstring for repeats)."""
        if stamp == self.commands.last_served:
            known = self.last_command
        elif stamp in self.commands:
            known = self.commands.get(stamp)
        else:
            return self.commands.put(stamp, command)
        if command == known:
            self.repeated_commands += 1
            return None
        return (f'command {command!r} V stamped {stamp} ns conflicts with the {known!r} V '
                f'already received for that stamp')

    def try_advance(self, pvec):
        """Advance one control period if its command and load have arrived; return True if so."""
        stamp = self.stamp
        if self.done or stamp not in self.commands or stamp not in self.loads:
            return False
        self.last_command = self.commands.take(stamp)
        self.last_load = self.loads.take(stamp)
        in_flight, self.applied_command = loop_delay.delayed_commands(
            self._history, self.step, self.last_command, self._whole_periods)
        model.advance_switching(self.state, pvec, in_flight, self._delayed_substeps,
                                self.applied_command, self.last_load, self.control_period,
                                self.n_substeps)
        self.step += 1
        return True
