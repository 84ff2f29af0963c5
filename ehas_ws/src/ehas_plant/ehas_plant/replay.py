"""Replay of recorded valve commands through the plant model, and the experiments it fits.

A recorded episode gives, per control period ``t_k = k T``, the valve command ``u_k`` (V), the
load ``F_k`` (N) and the measured position ``y_k`` (m), optionally pressures (Pa).
:func:`simulate_recorded` replays the commands through the plant exactly as the plant node and
the batch episode step it (``ehas_pso_tuner.episode``: sample the state at ``t_k``, then
:func:`~ehas_plant.loop_delay.delayed_commands` and
:func:`~ehas_plant.model.advance_switching` over the period), so the loop delay acts on the
recorded commands as it acted on the live ones and, with the parameters of the recording, the
replay equals the recording bit for bit. A realtime plant integrates instead whatever wall
time each timer tick found elapsed, with the command and load it held then; given those ticks
(``tick_durations``, ``tick_substeps``) the replay steps exactly as the ticks did
(:func:`_tick_replay_kernel`), so it sees the piecewise-constant input the plant saw and not
a resampling of it onto the grid. :class:`Experiment` holds one recording for
:func:`ehas_plant.identification.identify`.
"""
import dataclasses
import math

import numpy as np
from numba import njit

from ehas_plant import model
from ehas_plant.errors import PlantError, check_number
from ehas_plant.loop_delay import delay_history_length, delayed_commands, loop_delay_split
from ehas_plant.parameters import PlantParameters

#: Signals an experiment may hold, position first (the only one required); ``load_pressure``
#: is ``P1 - P2`` (what a differential transducer or the plant node's hydraulic force gives).
SIGNALS = ('position', 'chamber1_pressure', 'chamber2_pressure', 'load_pressure')
#: Shortest experiment (s): one step of the loop and its settling.
MINIMUM_DURATION = 0.5

_JIT = dict(cache=True, error_model='numpy', nogil=True)


@njit(**_JIT)
def _replay_kernel(state, pvec, commands, loads, control_period, n_substeps, trace):
    """Replay ``commands`` from ``state`` (modified in place), one row of ``trace`` per period.

    Row k holds the :data:`SIGNALS` at ``t_k``; the stepping is that of the episode kernel
    (``ehas_pso_tuner.episode``). Returns the periods simulated before the state became
    non-finite (N if it never did); later rows are untouched.
    """
    whole_periods, delayed_substeps = loop_delay_split(pvec, control_period, n_substeps)
    history = np.zeros(delay_history_length(whole_periods))
    for k in range(commands.shape[0]):
        trace[k, 0] = state[model.POSITION]
        trace[k, 1] = state[model.CHAMBER1_PRESSURE]
        trace[k, 2] = state[model.CHAMBER2_PRESSURE]
        trace[k, 3] = state[model.CHAMBER1_PRESSURE] - state[model.CHAMBER2_PRESSURE]
        in_flight, arrived = delayed_commands(history, k, commands[k], whole_periods)
        model.advance_switching(state, pvec, in_flight, delayed_substeps, arrived, loads[k],
                                control_period, n_substeps)
        for i in range(state.shape[0]):
            if not math.isfinite(state[i]):
                return k + 1
    return commands.shape[0]


@njit(**_JIT)
def _tick_replay_kernel(state, pvec, commands, loads, durations, substeps, control_period,
                        n_substeps, trace):
    """Replay recorded ticks from ``state`` (modified in place), one row of ``trace`` per sample.

    Row k holds the :data:`SIGNALS` at sample k; then ``durations[k]`` (s) are integrated in
    ``substeps[k]`` RK4 steps with ``loads[k]``, as the realtime plant node's tick that led to
    sample k + 1 did (``model.advance``). The command ``commands[k]`` of that interval reaches the
    valve the loop delay D later (rounded to ``control_period / n_substeps`` as on the grid):
    each substep sees the command of the interval that holds its midpoint moved back by D, 0 V
    before the first sample. With D = 0 a tick is one ``model.advance`` call, bit for bit the
    node's; on uniform ticks of ``control_period`` and ``n_substeps`` the replay is the grid
    replay's, bit for bit. Returns the samples simulated before the state became non-finite
    (N if it never did).
    """
    whole_periods, delayed_substeps = loop_delay_split(pvec, control_period, n_substeps)
    delay = (whole_periods * n_substeps + delayed_substeps) * (control_period / n_substeps)
    count = commands.shape[0]
    starts = np.empty(count + 1)
    starts[0] = 0.0
    for k in range(count):
        starts[k + 1] = starts[k] + durations[k]
    source = -1   # the interval holding the delayed time of the current substep (-1: before)
    for k in range(count):
        trace[k, 0] = state[model.POSITION]
        trace[k, 1] = state[model.CHAMBER1_PRESSURE]
        trace[k, 2] = state[model.CHAMBER2_PRESSURE]
        trace[k, 3] = state[model.CHAMBER1_PRESSURE] - state[model.CHAMBER2_PRESSURE]
        n = substeps[k]
        step = durations[k] / n
        # The delayed time grows with the substep, so the source interval only moves forward;
        # count where it changes within this interval.
        first_source = source
        switch = 0
        changes = 0
        for j in range(n):
            seen = starts[k] + (j + 0.5) * step - delay
            previous = source
            while source < k and starts[source + 1] <= seen:
                source += 1
            if j == 0:
                first_source = source
            elif source != previous:
                changes += 1
                if changes == 1:
                    switch = j
        if changes <= 1:
            # One switch at most (always without a delay): the kernel of the lockstep and the
            # node, so the replay is theirs bit for bit.
            model.advance_switching(state, pvec, _command(commands, first_source), switch,
                                    _command(commands, source), loads[k], durations[k], n)
        else:
            _advance_runs(state, pvec, commands, loads[k], starts, k, n, step, delay,
                          first_source)
        for i in range(state.shape[0]):
            if not math.isfinite(state[i]):
                return k + 1
    return count


@njit(**_JIT)
def _command(commands, source):
    """The command of interval ``source`` (V); 0 V before the first sample (``source < 0``)."""
    return commands[source] if source >= 0 else 0.0


@njit(**_JIT)
def _advance_runs(state, pvec, commands, load, starts, k, n, step, delay, source):
    """Interval k whose substeps see three or more commands (ticks shorter than the delay's
    remainder): each run of substeps that see one command is a ``model.advance`` of its own;
    ``source`` is the interval the first substep sees."""
    j = 0
    while j < n:
        length = 1
        while (j + length < n and not (source < k and starts[source + 1]
                                       <= starts[k] + (j + length + 0.5) * step - delay)):
            length += 1
        model.advance(state, pvec, _command(commands, source), load, length * step, length)
        j += length
        if j < n:
            source += 1
            while source < k and starts[source + 1] <= starts[k] + (j + 0.5) * step - delay:
                source += 1


def _samples(name, values, length=None):
    """``values`` as a read-only finite 1-D float64 array, or raise PlantError naming it."""
    try:
        array = np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise PlantError(f'{name} = {values!r} is not allowed; use an array of numbers, one '
                         f'sample per control period') from None
    if array.ndim != 1:
        raise PlantError(f'{name} has shape {array.shape}; use one sample per control period '
                         f'(1-D)')
    if length is not None and array.size != length:
        raise PlantError(f'{name} has {array.size} samples and commands {length}; use arrays '
                         f'of the same length, one sample per control period')
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise PlantError(f'{name}[{bad[0]}] = {float(array[bad[0]])!r} is not allowed; use finite '
                         f'samples (a gap in a log must be cut out, not passed as NaN)')
    array.flags.writeable = False
    return array


def _sample_times(control_period, size, durations=None):
    """Time (s) of each of ``size`` samples from the first, and of the end of the last interval:
    ``k T``, or the sums of the tick ``durations``."""
    if durations is None:
        return np.arange(size + 1) * control_period
    return np.concatenate(([0.0], np.cumsum(durations)))


def _ticks(label, durations, substeps, size):
    """Validated ``(durations, substeps)`` of a realtime plant's ticks (read-only float64 s and
    int64), ``(None, None)`` without them, or raise PlantError naming what is wrong."""
    if (durations is None) != (substeps is None):
        raise PlantError(f'{label}: tick_durations and tick_substeps are given together or not '
                         f'at all (the ticks of a realtime plant)')
    if durations is None:
        return None, None
    durations = _samples(f'{label}: tick_durations', durations, size)
    substeps = _samples(f'{label}: tick_substeps', substeps, size)
    bad = np.flatnonzero((durations <= 0.0) | (substeps < 1) | (substeps != np.round(substeps)))
    if bad.size:
        k = int(bad[0])
        raise PlantError(f'{label}: tick {k} integrates {float(durations[k])!r} s in '
                         f'{float(substeps[k])!r} substeps; use durations > 0 s and whole '
                         f'substep counts >= 1')
    counts = substeps.astype(np.int64)
    counts.flags.writeable = False
    return durations, counts


@dataclasses.dataclass(frozen=True, eq=False)
class Experiment:
    """One recorded experiment: on the control grid ``t_k = k T``, or on the ticks of a
    realtime plant (``tick_durations``); validated on construction.

    Parameters
    ----------
    control_period : float
        T (s), > 0.
    commands : array_like, shape (N,)
        Valve command ``u_k`` computed from the sample at ``t_k`` (V); on ticks, the command
        the plant integrated from sample k to sample k + 1 with.
    loads : array_like, shape (N,)
        Load ``F_k`` held over ``[t_k, t_{k+1})`` (N, positive opposes extension).
    position : array_like, shape (N,)
        Measured position ``y_k`` at ``t_k`` (m).
    chamber1_pressure, chamber2_pressure : array_like, shape (N,), optional
        Measured chamber pressures at ``t_k`` (Pa); fitted when given.
    load_pressure : array_like, shape (N,), optional
        Measured ``P1 - P2`` at ``t_k`` (Pa; the plant node's hydraulic force divided by the
        piston area); fitted when given.
    name : str
        Label used in messages (e.g. the log file).
    tick_durations : array_like, shape (N,), optional
        Time the plant integrated from sample k to sample k + 1 (s, > 0): a realtime plant's
        ticks (the last entry is not replayed). Without it the samples are ``T`` apart.
    tick_substeps : array_like of int, shape (N,), optional
        RK4 steps of each of those integrations (>= 1); given with ``tick_durations``.

    Raises
    ------
    PlantError
        Arrays of different lengths, not 1-D, non-finite, or shorter than
        :data:`MINIMUM_DURATION`; a non-positive control period, tick duration or substep
        count; only one of the tick arrays.
    """

    control_period: float
    commands: np.ndarray
    loads: np.ndarray
    position: np.ndarray
    chamber1_pressure: np.ndarray = None
    chamber2_pressure: np.ndarray = None
    load_pressure: np.ndarray = None
    name: str = 'experiment'
    tick_durations: np.ndarray = None
    tick_substeps: np.ndarray = None

    def __post_init__(self):
        label = f'experiment {self.name!r}'
        period = check_number(f'{label}: control_period', self.control_period, 's')
        if period <= 0.0:
            raise PlantError(f'{label}: control_period = {period!r} s is not allowed; use > 0 s')
        object.__setattr__(self, 'control_period', period)
        commands = _samples(f'{label}: commands', self.commands)
        object.__setattr__(self, 'commands', commands)
        for field in ('loads',) + SIGNALS:
            values = getattr(self, field)
            if values is not None or field in ('loads', 'position'):
                object.__setattr__(self, field, _samples(f'{label}: {field}', values,
                                                         commands.size))
        ticks = _ticks(label, self.tick_durations, self.tick_substeps, commands.size)
        object.__setattr__(self, 'tick_durations', ticks[0])
        object.__setattr__(self, 'tick_substeps', ticks[1])
        needed = math.ceil(MINIMUM_DURATION / period - 1e-9)
        if commands.size < needed:
            raise PlantError(f'{label} has {commands.size} periods ({commands.size * period:g} '
                             f's); identification needs at least {needed} periods '
                             f'({MINIMUM_DURATION:g} s at T = {period:g} s)')

    @property
    def on_ticks(self):
        """True for a realtime plant's ticks, False for the control grid."""
        return self.tick_durations is not None

    @property
    def time(self):
        """Time of each sample from the first (s): ``k T``, or the sum of the ticks before."""
        return _sample_times(self.control_period, self.commands.size, self.tick_durations)[:-1]

    @property
    def signals(self):
        """The measured signals, name to array (position first, then the pressures given)."""
        return {name: getattr(self, name) for name in SIGNALS if getattr(self, name) is not None}


def initial_state(parameters, position, chamber1_pressure=None, chamber2_pressure=None,
                  load_pressure=None):
    """Plant state at the first recorded sample: at rest, pressures as recorded or at null.

    Parameters
    ----------
    parameters : PlantParameters
        Plant.
    position : float
        Recorded position at ``t_0`` (m), within the stroke.
    chamber1_pressure, chamber2_pressure : float, optional
        Recorded chamber pressures at ``t_0`` (Pa); without them the null-pressure
        equilibrium of :func:`ehas_plant.model.set_initial_state`, as the plant node resets.
    load_pressure : float, optional
        Recorded ``P1 - P2`` at ``t_0`` (Pa), used without the chamber pressures: split
        evenly about the null pressure, as the symmetric valve holds a load at rest.

    Returns
    -------
    numpy.ndarray, shape (model.N_STATES,)
    """
    position = check_number('position', position, 'm')
    if not 0.0 <= position <= parameters.stroke:
        raise PlantError(f'position = {position!r} m is outside the stroke '
                         f'[0, {parameters.stroke:g}] m')
    state = model.initial_state(parameters.to_vector(), position)
    if load_pressure is not None and chamber1_pressure is None and chamber2_pressure is None:
        half = 0.5 * check_number('load_pressure', load_pressure, 'Pa')
        state[model.CHAMBER1_PRESSURE] += half
        state[model.CHAMBER2_PRESSURE] -= half
    for index, name, value in ((model.CHAMBER1_PRESSURE, 'chamber1_pressure', chamber1_pressure),
                               (model.CHAMBER2_PRESSURE, 'chamber2_pressure', chamber2_pressure)):
        if value is not None:
            state[index] = check_number(name, value, 'Pa')
    return state


@dataclasses.dataclass(frozen=True, eq=False)
class SimulatedRecord:
    """Replayed signals, one sample per recorded sample (SI units).

    Attributes
    ----------
    time : numpy.ndarray
        Time of each sample from the first (s): ``t_k = k T`` on the grid.
    position : numpy.ndarray
        Simulated position (m).
    chamber1_pressure, chamber2_pressure : numpy.ndarray
        Simulated chamber pressures (Pa).
    load_pressure : numpy.ndarray
        ``chamber1_pressure - chamber2_pressure`` (Pa).
    """

    time: np.ndarray
    position: np.ndarray
    chamber1_pressure: np.ndarray
    chamber2_pressure: np.ndarray
    load_pressure: np.ndarray

    @classmethod
    def from_trace(cls, trace, time):
        """Record of a :func:`replay_trace` trace (columns in :data:`SIGNALS` order) at the
        sample times ``time`` (s)."""
        columns = {name: trace[:, i] for i, name in enumerate(SIGNALS)}
        return cls(time=time, **columns)


def replay_trace(pvec, control_period, commands, loads, state, substeps, ticks=(None, None)):
    """Replay without checks: ``(trace, periods)``, trace (N, len(SIGNALS)) in SIGNALS order
    (NaN after a divergence), samples simulated before it (N if none); ``ticks``: the
    ``(durations, substeps)`` of a realtime plant, else the grid."""
    trace = np.full((commands.size, len(SIGNALS)), np.nan)
    durations, tick_substeps = ticks
    if durations is None:
        periods = _replay_kernel(state, pvec, commands, loads, control_period, substeps, trace)
    else:
        periods = _tick_replay_kernel(state, pvec, commands, loads, durations, tick_substeps,
                                      control_period, substeps, trace)
    return trace, periods


def simulate_recorded(parameters, control_period, commands, loads, initial_state,
                      substeps=model.DEFAULT_SUBSTEPS, tick_durations=None, tick_substeps=None):
    """Replay recorded valve commands and loads through the plant model.

    Each command is held over its period (zero-order hold) and reaches the valve
    ``parameters.loop_delay`` after its sample, at substep resolution, exactly as in the plant
    node and the batch episode; given a realtime plant's ticks, each interval between samples
    is integrated as its tick was (:func:`_tick_replay_kernel`).

    Parameters
    ----------
    parameters : PlantParameters
        Plant, including its loop delay (s).
    control_period : float
        T (s), > 0.
    commands : array_like, shape (N,)
        Valve commands ``u_k`` (V), one per period.
    loads : array_like, shape (N,)
        Loads ``F_k`` (N, positive opposes extension), one per period.
    initial_state : array_like, shape (model.N_STATES,)
        State at ``t_0`` (see :func:`initial_state`).
    substeps : int
        RK4 substeps per period, >= 1 (the loop delay is resolved to ``T / substeps``).
    tick_durations, tick_substeps : array_like, shape (N,), optional
        Time (s) and RK4 steps the plant integrated from each sample to the next (as
        :class:`Experiment`); without them the grid.

    Returns
    -------
    SimulatedRecord

    Raises
    ------
    PlantError
        Bad arguments, or the integration diverged (the message says when).
    """
    if not isinstance(parameters, PlantParameters):
        raise PlantError(f'parameters = {parameters!r} must be a PlantParameters')
    control_period = check_number('control_period', control_period, 's')
    substeps = check_number('substeps', substeps, 'RK4 steps per period', integer=True)
    if control_period <= 0.0 or substeps < 1:
        raise PlantError(f'control_period = {control_period!r} s and substeps = {substeps!r} '
                         f'are not allowed; use > 0 s and >= 1')
    commands = _samples('commands', commands)
    loads = _samples('loads', loads, commands.size)
    state = np.array(initial_state, dtype=np.float64)
    if state.shape != (model.N_STATES,) or not np.all(np.isfinite(state)):
        raise PlantError(f'initial_state must be {model.N_STATES} finite values '
                         f'{list(model.STATE_NAMES)}')
    ticks = _ticks('simulate_recorded', tick_durations, tick_substeps, commands.size)
    trace, periods = replay_trace(parameters.to_vector(), control_period, commands, loads,
                                  state, substeps, ticks)
    times = _sample_times(control_period, commands.size, ticks[0])
    if periods < commands.size:
        raise PlantError(f'the integration diverged at t = {times[periods]:g} s with '
                         f'substeps = {substeps}; use more substeps')
    return SimulatedRecord.from_trace(trace, times[:-1])


def fit_percent(measured, simulated):
    """NRMSE fit ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` (%; 100 is a perfect fit).

    Parameters
    ----------
    measured, simulated : sequence of numpy.ndarray
        The signal of each experiment (same unit); each experiment uses its own mean.

    Returns
    -------
    float
        Fit (%), -inf for a measured signal that is constant.
    """
    error = math.sqrt(sum(float(np.sum((y - s) ** 2)) for y, s in zip(measured, simulated)))
    spread = math.sqrt(sum(float(np.sum((y - y.mean()) ** 2)) for y in measured))
    return 100.0 * (1.0 - error / spread) if spread > 0.0 else -math.inf
