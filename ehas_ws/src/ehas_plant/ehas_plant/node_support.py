"""Lockstep helpers and node settings of the plant node (ROS-free, unit-testable without rclpy).

The controller package has its own copy of :class:`StampBuffer` and :func:`spin_lockstep`: the
controller never imports plant code and both packages are independent of each other
(docs/architecture.md).
"""
import dataclasses
import math
import numbers
import os
import time

from ehas_plant import model
from ehas_plant.errors import PlantError

#: Stamp-keyed samples kept at most before old ones are pruned (4x the largest lookahead window
#: of the load profile, docs/interfaces.md).
DEFAULT_BUFFER_CAPACITY = 1000


def stamp_to_ns(stamp):
    """Integer nanoseconds of a builtin_interfaces/Time-like ``stamp`` (``sec``, ``nanosec``)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(stamp, nanoseconds):
    """Write integer ``nanoseconds`` into a builtin_interfaces/Time-like ``stamp``."""
    stamp.sec, stamp.nanosec = divmod(nanoseconds, 1_000_000_000)


def joint_value(names, values, joint):
    """Value of ``joint`` in a JointState field (``names`` parallel to ``values``); NaN if absent.

    A missing joint or a field shorter than the name list reads as NaN, which the safety layer
    refuses like any other non-finite feedback.
    """
    if names and names[0] == joint:
        index = 0
    else:
        try:
            index = list(names).index(joint)
        except ValueError:
            return math.nan
    return float(values[index]) if index < len(values) else math.nan


class StampBuffer:
    """Samples keyed by their stamp (integer ns), each served exactly once, in stamp order.

    A sample whose stamp is not newer than the last served one is stale (left over from an
    aborted episode) and refused; a second sample with a stamp already buffered is a duplicate
    and refused. Nothing is ever served for a stamp other than its own.

    Parameters
    ----------
    capacity : int
        Buffered samples beyond which those older than the served stamp are pruned.
    """

    def __init__(self, capacity=DEFAULT_BUFFER_CAPACITY):
        self.capacity = capacity
        self._samples = {}
        self.last_served = None

    def __len__(self):
        return len(self._samples)

    def put(self, stamp, value):
        """Buffer ``value`` for ``stamp``; return None, or why it was refused."""
        if self.last_served is not None and stamp <= self.last_served:
            return (f'stale sample stamped {stamp} ns (already served up to '
                    f'{self.last_served} ns)')
        if stamp in self._samples:
            return f'duplicate sample stamped {stamp} ns'
        self._samples[stamp] = value
        return None

    def take(self, stamp):
        """Remove and return the sample stamped ``stamp``, or None if it has not arrived."""
        value = self._samples.pop(stamp, None)
        if value is None:
            return None
        self.last_served = stamp
        if len(self._samples) > self.capacity:
            self._samples = {s: v for s, v in self._samples.items() if s > stamp}
        return value

    def __contains__(self, stamp):
        return stamp in self._samples

    def clear(self):
        """Forget all samples and the served stamp (a reset)."""
        self._samples.clear()
        self.last_served = None


def spin_lockstep(executor, polled, is_hot, service_interval=0.005, spin_budget=1e-3,
                  idle_timeout=0.1):
    """Spin until interrupted; while lockstep traffic flows, take its messages directly.

    rclpy's executor costs a few hundred microseconds per message (docs/interfaces.md,
    measurements), more than the whole lockstep budget of a control period. While ``is_hot()``
    this loop instead polls ``take_message`` on the lockstep subscriptions for ``spin_budget``
    seconds, yielding the CPU between polls (the peer usually answers within that), and then
    blocks in a wait set on just those subscriptions, so a slow peer costs no CPU. Services,
    parameters and timers are still served through the executor, every ``service_interval``
    seconds while hot and continuously while idle.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    polled : list of (subscription, callback)
        Lockstep subscriptions and the callbacks they were created with (the executor may also
        deliver to the same callbacks).
    is_hot : callable
        Returns True while the node expects lockstep messages.
    service_interval : float
        Wall seconds between executor passes while hot (bounds the delay of a parameter change
        or a service call during an episode).
    spin_budget : float
        Seconds of busy polling before blocking.
    idle_timeout : float
        Executor wait (s) while not hot; bounds the reaction to a signal.
    """
    # The low-level wait set is what rclpy.wait_for_message uses; the executor's would add the
    # node's services and timers to every wait.
    from rclpy.impl.implementation_singleton import rclpy_implementation
    wait_set = rclpy_implementation.WaitSet(len(polled), 0, 0, 0, 0, 0, executor.context.handle)
    handles = [(sub.handle, sub.msg_type, sub.raw, callback) for sub, callback in polled]
    next_service = 0.0
    while executor.context.ok():
        if not is_hot():
            executor.spin_once(timeout_sec=idle_timeout)
            continue
        now = time.monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = time.monotonic() + service_interval
        spin_until = now + spin_budget
        while True:
            took = False
            for handle, msg_type, raw, callback in handles:
                taken = handle.take_message(msg_type, raw)
                if taken is not None:
                    callback(taken[0])
                    took = True
            if took:
                spin_until = time.monotonic() + spin_budget
                continue
            now = time.monotonic()
            if now >= spin_until or now >= next_service or not is_hot():
                break
            # On 2 cores both peers poll; yielding lets the DDS receive threads (and the peer)
            # run instead of waiting for the end of a time slice.
            os.sched_yield()
        if now < next_service and is_hot():
            wait_set.clear_entities()
            for handle, _, _, _ in handles:
                wait_set.add_subscription(handle)
            wait_set.wait(int((next_service - now) * 1e9))

def spin_periodic(executor, period, polled, on_tick, service_interval=0.005):
    """Spin until interrupted, calling ``on_tick()`` every ``period`` seconds (realtime mode).

    A deadline loop on the monotonic clock instead of an executor timer: rclpy's executor costs a
    few hundred microseconds per timer or subscription callback, which at 1 kHz would take most
    of a core per node. Before each tick the lockstep subscriptions are drained with
    ``take_message`` (so the tick sees the newest samples); services, parameters and timers are
    served through the executor every ``service_interval`` seconds. Ticks are scheduled at
    ``t_0 + n period``; after an overrun the missed ticks are skipped, not made up in a burst.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    period : float
        Tick period (s), > 0.
    polled : list of (subscription, callback)
        Subscriptions to drain before each tick and the callbacks they were created with.
    on_tick : callable
        Called once per period.
    service_interval : float
        Wall seconds between executor passes.
    """
    handles = [(sub.handle, sub.msg_type, sub.raw, callback) for sub, callback in polled]
    next_tick = time.monotonic()
    next_service = next_tick
    while executor.context.ok():
        now = time.monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = now + service_interval
            now = time.monotonic()
        if now < next_tick:
            time.sleep(min(next_tick, next_service) - now)
            continue
        for handle, msg_type, raw, callback in handles:
            while True:
                taken = handle.take_message(msg_type, raw)
                if taken is None:
                    break
                callback(taken[0])
        on_tick()
        next_tick += period
        if next_tick < now:
            next_tick += period * math.ceil((now - next_tick) / period)



def _number(name, value, unit, integer=False):
    kinds = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value):
        kind = 'an integer' if integer else 'a finite number'
        raise PlantError(f'{name} = {value!r} is not allowed; use {kind} ({unit})')
    return int(value) if integer else float(value)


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
        >= 1.
    lockstep_timeout : float
        Sim mode: wall seconds to wait for a matching command or load before aborting, > 0.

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
    clock_decimation: int = 10
    lockstep_timeout: float = 5.0

    def __post_init__(self):
        for name, unit in (('control_period', 's'), ('initial_position', 'm'),
                           ('episode_duration', 's'), ('lockstep_timeout', 's')):
            object.__setattr__(self, name, _number(name, getattr(self, name), unit))
        for name in ('n_substeps', 'diagnostics_decimation', 'clock_decimation'):
            object.__setattr__(self, name, _number(name, getattr(self, name), 'steps', True))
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
        if self.steps < 1:
            raise PlantError(f'episode_duration = {self.episode_duration!r} s is not allowed; '
                             f'use at least half a control_period ({self.control_period!r} s)')

    @property
    def control_period_ns(self):
        """T in integer nanoseconds."""
        return round(self.control_period * 1e9)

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


class LockstepEpisode:
    """One sim-mode episode: step k waits for the command and the load stamped ``s_k``.

    ``s_k = start_time_ns + k * control_period_ns``. :meth:`try_advance` integrates one control
    period with exactly the command and load of the current stamp, in the order of
    ``ehas_pso_tuner.episode.run_episode`` (measure, command, advance).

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
    """

    def __init__(self, number, state, start_time_ns, settings):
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
        self.last_load = 0.0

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

    def try_advance(self, pvec):
        """Advance one control period if its command and load have arrived; return True if so."""
        stamp = self.stamp
        if self.done or stamp not in self.commands or stamp not in self.loads:
            return False
        self.last_command = self.commands.take(stamp)
        self.last_load = self.loads.take(stamp)
        model.advance(self.state, pvec, self.last_command, self.last_load, self.control_period,
                      self.n_substeps)
        self.step += 1
        return True
