"""Closed-loop episode without ROS: scenario -> fuzzy PI controller -> plant.

This module is the single definition of an episode; the tuner's batch evaluation, the tests, the
results and the ROS node graph (which must reproduce it) all follow it. Per control period k,
with ``t_k = k T``:

1. measure ``y_k = x(t_k)`` (the plant's position state);
2. ``e_k = r_k - y_k`` and ``u_k = fuzzy_pi_step(e_k, e_{k-1}, u_{k-1}, ...)`` (paper eqs 29, 36;
   after reset ``e_{-1} = e_0`` and ``u_{-1} = 0``);
3. the plant holds ``F_k`` over ``[t_k, t_{k+1})`` and the command that has reached the valve:
   ``u_k`` in the paper's ideal loop (``loop_delay = 0``). A real loop delivers the command
   ``loop_delay = D`` after its sample (sampling, computation, bus, driver): with
   ``D = q T + m T / n`` the valve sees ``u_{k-q-1}`` over the first m substeps and ``u_{k-q}``
   over the rest (``ehas_plant.loop_delay.loop_delay_split``), 0 V before the first command.

The fitness is eq 37 on the control grid by the rectangle rule,
``ITAE = sum_k t_k |e_k| T`` for k = 0..N-1, the same samples the controller sees. The plant
starts at rest at ``r_0`` (null-pressure equilibrium of ``initial_state``).

One numba kernel (:func:`_lane_kernel`) runs the loop for up to ``ehas_plant.lanes.LANES`` rows
of one plant vector at once, the plant of all of them in one ``advance_lanes`` call per period
(SIMD across the rows); :func:`run_episode` calls it for one row with a trace buffer,
:func:`run_episode_batch` without one from a ``prange`` over tasks of rows. Each lane computes
what ``advance_switching`` computes for its row, so the batch equals one-at-a-time evaluation
and the lockstep graph bit for bit.
"""
import dataclasses
import math

import numba
import numpy as np
from numba import njit, prange

from ehas_fuzzy_controller.control_law import DEFAULT_GAINS, FuzzyPIGains, fuzzy_pi_step
from ehas_fuzzy_controller.fis import LITERAL_RULES, validate_rules
from ehas_load_profile.scenario import sample
from ehas_plant.loop_delay import delay_history_length, delayed_commands, loop_delay_split
from ehas_plant.lanes import LANES, advance_lanes
from ehas_plant.model import (CHAMBER1_PRESSURE, CHAMBER2_PRESSURE, DEFAULT_SUBSTEPS, N_PARAMS,
                              N_STATES, P_STROKE, POSITION, SPOOL_POSITION, VELOCITY,
                              set_initial_state, spool_target)
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner.errors import TunerError, check_integer, check_real

#: The episode ran all N control periods.
STATUS_OK = 0
#: A state entry became non-finite (the integration blew up).
STATUS_DIVERGED = 1
#: The measured position left ``[min_position, max_position]`` (default: the stroke).
STATUS_STROKE_LIMIT = 2
#: ``|e_k|`` exceeded ``error_limit``.
STATUS_ERROR_LIMIT = 3
#: Stopped early: the running cost ``a ITAE + w TV`` exceeded the row's ``cost_bound``; ITAE and
#: total variation are those of the periods run, a lower bound of the whole episode's.
STATUS_PRUNED = 4
#: Stopped early: the command total variation exceeded the row's ``variation_limit``.
STATUS_CHATTERING = 5
STATUS_NAMES = ('ok', 'diverged', 'stroke_limit', 'error_limit', 'pruned', 'chattering')


#: Abort threshold on the tracking error (m): two thirds of the default scenario's 0.15 m travel,
#: far beyond any useful controller, so it only cuts short hopeless particles.
DEFAULT_ERROR_LIMIT = 0.1

# Columns of the trace buffer filled by run_episode.
_TRACE_POSITION = 0
_TRACE_VELOCITY = 1
_TRACE_CHAMBER1_PRESSURE = 2
_TRACE_CHAMBER2_PRESSURE = 3
_TRACE_SPOOL_POSITION = 4
_TRACE_COMMAND = 5
_TRACE_ERROR = 6
_N_TRACE = 7

_JIT = dict(cache=True, error_model='numpy')

#: Doubles per SIMD instruction of the lane loops (AVX2): tasks are made of whole vectors.
_VECTOR_WIDTH = 4


@njit(**_JIT)
def itae_term(step, error, control_period):
    """One rectangle of eq 37 on the control grid, ``t_k |e_k| T`` with ``t_k = k T``.

    Parameters
    ----------
    step : int
        Control step k (t_k = k T from the start of the episode).
    error : float
        Tracking error ``e_k = r_k - y_k`` (m).
    control_period : float
        T (s).

    Returns
    -------
    float
        The step's contribution to the ITAE (m s^2).
    """
    return (step * control_period) * abs(error) * control_period


@njit(**_JIT)
def itae_on_grid(reference, position, control_period):
    """ITAE of eq 37 from sampled reference and position, summed as the episode kernel sums it.

    Parameters
    ----------
    reference, position : numpy.ndarray, shape (N,)
        ``r_k`` and ``y_k`` at ``t_k = k T`` (m).
    control_period : float
        T (s).

    Returns
    -------
    float
        ``sum_k t_k |r_k - y_k| T`` (m s^2), left to right, so a graph episode's ITAE equals
        :func:`run_episode`'s bit for bit when the samples do.
    """
    total = 0.0
    for k in range(reference.shape[0]):
        total += itae_term(k, reference[k] - position[k], control_period)
    return total


@njit(**_JIT)
def _lane_kernel(rows, pvec, gains, output_limit, reference, load, control_period, n_substeps,
                 rules, min_position, max_position, error_limit, itae_scale, variation_weight,
                 variation_limit, cost_bound, itae, status, total_variation, steps, trace):
    """Run the episodes of ``rows`` (at most ``LANES``, one plant vector and profile) together.

    Row ``rows[l]`` runs in lane l of :func:`ehas_plant.lanes.advance_lanes`; a row that stops
    leaves the lanes (the last lane takes its place), so the plant is only integrated for the
    rows still running. Writes ``itae``, ``status``, ``total_variation`` and ``steps`` at each
    row's index: ``steps`` is the number of control periods measured (N when ``status ==
    STATUS_OK``; the aborting step counts). A row stops once its total variation exceeds
    ``variation_limit`` (``STATUS_CHATTERING``, ITAE ``inf``) or its running cost
    ``itae_scale * ITAE + variation_weight * TV`` exceeds ``cost_bound`` (``STATUS_PRUNED``,
    the partial ITAE); with both ``inf`` it never stops early. ``trace`` is ``(N, _N_TRACE)``
    to record the time series of a single row or ``(0, _N_TRACE)`` not to.
    """
    record = trace.shape[0] > 0
    n_steps = reference.shape[0]
    whole_periods, delayed_substeps = loop_delay_split(pvec, control_period, n_substeps)
    n_lanes = rows.shape[0]
    lane_row = rows.copy()
    states = np.empty(N_STATES * LANES)
    stages = (np.empty(N_STATES * LANES), np.empty(N_STATES * LANES), np.empty(N_STATES * LANES))
    first_targets = np.empty(LANES)
    targets = np.empty(LANES)
    row_state = np.empty(N_STATES)
    lane_itae = np.zeros(LANES)
    lane_variation = np.zeros(LANES)
    previous_error = np.zeros(LANES)
    previous_command = np.zeros(LANES)
    history = np.zeros((LANES, delay_history_length(whole_periods)))
    for lane in range(n_lanes):
        set_initial_state(row_state, pvec, reference[0])
        for i in range(N_STATES):
            states[i * LANES + lane] = row_state[i]
    for k in range(n_steps):
        lane = 0
        while lane < n_lanes:
            row = lane_row[lane]
            position = states[POSITION * LANES + lane]
            error = reference[k] - position
            if k == 0:
                # No derivative kick on the first step after reset.
                previous_error[lane] = error
            command = fuzzy_pi_step(error, previous_error[lane], previous_command[lane],
                                    gains[row, 0], gains[row, 1], gains[row, 2], output_limit,
                                    control_period, rules)
            if record:
                trace[k, _TRACE_POSITION] = position
                trace[k, _TRACE_VELOCITY] = states[VELOCITY * LANES + lane]
                trace[k, _TRACE_CHAMBER1_PRESSURE] = states[CHAMBER1_PRESSURE * LANES + lane]
                trace[k, _TRACE_CHAMBER2_PRESSURE] = states[CHAMBER2_PRESSURE * LANES + lane]
                trace[k, _TRACE_SPOOL_POSITION] = states[SPOOL_POSITION * LANES + lane]
                trace[k, _TRACE_COMMAND] = command
                trace[k, _TRACE_ERROR] = error
            stop = STATUS_OK
            result = lane_itae[lane]
            if not (position >= min_position and position <= max_position):
                # The NaN position of a diverged state also lands here; tell the two apart.
                stop = (STATUS_STROKE_LIMIT if _lane_finite(states, lane) else STATUS_DIVERGED)
                result = math.inf
            elif abs(error) > error_limit:
                stop = STATUS_ERROR_LIMIT
                result = math.inf
            else:
                result += itae_term(k, error, control_period)
                lane_itae[lane] = result
                lane_variation[lane] += abs(command - previous_command[lane])
                # Both sums only grow, so a row past either threshold stays past it until the end.
                if lane_variation[lane] > variation_limit[row]:
                    stop = STATUS_CHATTERING
                    result = math.inf
                elif (itae_scale[row] * result + variation_weight * lane_variation[lane]
                      > cost_bound[row]):
                    stop = STATUS_PRUNED
            if stop != STATUS_OK:
                itae[row] = result
                status[row] = stop
                total_variation[row] = lane_variation[lane]
                steps[row] = k + 1
                n_lanes -= 1
                _move_lane(n_lanes, lane, lane_row, states, lane_itae, lane_variation,
                           previous_error, previous_command, history)
                continue
            in_flight, arrived = delayed_commands(history[lane], k, command, whole_periods)
            first_targets[lane] = spool_target(in_flight, pvec)
            targets[lane] = spool_target(arrived, pvec)
            previous_error[lane] = error
            previous_command[lane] = command
            lane += 1
        if n_lanes == 0:
            return
        advance_lanes(states, _padded_lanes(n_lanes, states, first_targets, targets), pvec,
                      first_targets, delayed_substeps, targets, load[k], control_period,
                      n_substeps, stages)
        lane = 0
        while lane < n_lanes:
            if _lane_finite(states, lane):
                lane += 1
                continue
            row = lane_row[lane]
            itae[row] = math.inf
            status[row] = STATUS_DIVERGED
            total_variation[row] = lane_variation[lane]
            steps[row] = k + 1
            n_lanes -= 1
            _move_lane(n_lanes, lane, lane_row, states, lane_itae, lane_variation,
                       previous_error, previous_command, history)
    for lane in range(n_lanes):
        row = lane_row[lane]
        itae[row] = lane_itae[lane]
        status[row] = STATUS_OK
        total_variation[row] = lane_variation[lane]
        steps[row] = n_steps


@njit(**_JIT)
def _padded_lanes(n_lanes, states, first_targets, targets):
    """Lanes to integrate: ``n_lanes``, or up to whole vectors with copies of lane 0.

    A lane in the scalar remainder loop of :func:`ehas_plant.lanes.advance_lanes` costs about
    2.5 vectorised lanes (episode_profile), so two or three left-over lanes are cheaper as a
    whole vector whose extra lanes integrate a copy of lane 0 and are never read.
    """
    left_over = n_lanes % _VECTOR_WIDTH
    if left_over < 2:
        return n_lanes
    padded = n_lanes + _VECTOR_WIDTH - left_over
    for lane in range(n_lanes, padded):
        for i in range(N_STATES):
            states[i * LANES + lane] = states[i * LANES]
        first_targets[lane] = first_targets[0]
        targets[lane] = targets[0]
    return padded


@njit(**_JIT)
def _lane_finite(states, lane):
    for i in range(N_STATES):
        if not math.isfinite(states[i * LANES + lane]):
            return False
    return True


@njit(**_JIT)
def _move_lane(source, destination, lane_row, states, lane_itae, lane_variation,
               previous_error, previous_command, history):
    # A stopped row's lane is refilled with the last running lane, so lanes 0..n-1 stay dense.
    lane_row[destination] = lane_row[source]
    for i in range(N_STATES):
        states[i * LANES + destination] = states[i * LANES + source]
    lane_itae[destination] = lane_itae[source]
    lane_variation[destination] = lane_variation[source]
    previous_error[destination] = previous_error[source]
    previous_command[destination] = previous_command[source]
    history[destination, :] = history[source, :]


@njit(parallel=True, **_JIT)
def _batch_kernel(task_rows, task_start, pvecs, gains, output_limit, references, loads,
                  profile_index, control_period, n_substeps, rules, min_position, max_position,
                  error_limit, itae_scale, variation_weight, variation_limit, cost_bound, itae,
                  status, total_variation, steps):
    empty_trace = np.empty((0, _N_TRACE))
    for task in prange(task_start.shape[0] - 1):
        rows = task_rows[task_start[task]:task_start[task + 1]]
        first = rows[0]
        upper = min(max_position, pvecs[first, P_STROKE])
        _lane_kernel(rows, pvecs[first], gains, output_limit, references[profile_index[first]],
                     loads[profile_index[first]], control_period, n_substeps, rules,
                     min_position, upper, error_limit, itae_scale, variation_weight,
                     variation_limit, cost_bound, itae, status, total_variation, steps,
                     empty_trace)


def _lane_tasks(pvecs, profile_index):
    """Rows grouped into tasks of at most ``LANES`` rows with one plant vector and profile.

    Returns ``(task_rows, task_start)``: task t runs ``task_rows[task_start[t]:task_start[t+1]]``.
    A group's rows are dealt out in whole vectors of ``_VECTOR_WIDTH`` rows, as evenly as
    possible, and the rows left over go to the last task (see :func:`_padded_lanes`). Tasks
    are kept small (``LANES`` = 8) so that the threads stay balanced when rows stop early or
    another job slows one core: with 2 tasks per batch one slowed thread held up the batch.
    """
    groups = {}
    for row in range(pvecs.shape[0]):
        groups.setdefault((pvecs[row].tobytes(), int(profile_index[row])), []).append(row)
    tasks = []
    for rows in groups.values():
        n_tasks = -(-len(rows) // LANES)
        n_vectors, left_over = divmod(len(rows), _VECTOR_WIDTH)
        sizes = [_VECTOR_WIDTH * (n_vectors // n_tasks + (task < n_vectors % n_tasks))
                 for task in range(n_tasks)]
        sizes[-1] += left_over
        tasks += np.split(np.array(rows, dtype=np.int64), np.cumsum(sizes)[:-1])
    task_start = np.cumsum([0] + [task.size for task in tasks]).astype(np.int64)
    return np.concatenate(tasks), task_start


@dataclasses.dataclass(frozen=True, eq=False)
class EpisodeResult:
    """Time series and fitness of one closed-loop episode (SI units, one row per control period).

    Arrays have length N; after an abort the entries past the aborting step are NaN.

    Attributes
    ----------
    time : numpy.ndarray
        ``t_k = k T`` (s).
    reference, load : numpy.ndarray
        ``r_k`` (m) and ``F_k`` (N, positive opposes extension).
    position, velocity : numpy.ndarray
        Measured ``y_k`` (m) and piston velocity (m/s) at ``t_k``.
    chamber1_pressure, chamber2_pressure : numpy.ndarray
        Chamber pressures at ``t_k`` (Pa).
    spool_position : numpy.ndarray
        Spool displacement state at ``t_k`` (m).
    command : numpy.ndarray
        Valve command ``u_k`` (V) held over ``[t_k, t_{k+1})``.
    error : numpy.ndarray
        ``e_k = r_k - y_k`` (m).
    itae : float
        ``sum_k t_k |e_k| T`` (m s^2); ``inf`` if the episode was aborted.
    total_variation : float
        ``sum_k |u_k - u_{k-1}|`` with ``u_{-1} = 0`` (V), over the completed steps.
    status : str
        One of ``STATUS_NAMES``.
    steps : int
        Control periods measured (N unless aborted).
    """

    time: np.ndarray
    reference: np.ndarray
    load: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    chamber1_pressure: np.ndarray
    chamber2_pressure: np.ndarray
    spool_position: np.ndarray
    command: np.ndarray
    error: np.ndarray
    itae: float
    total_variation: float
    status: str
    steps: int


def _check_limits(min_position, max_position, error_limit):
    min_position = check_real('min_position', min_position, unit='m')
    if isinstance(max_position, bool) or not isinstance(max_position, (int, float)) or not (
            max_position > min_position):
        raise TunerError(f'max_position={max_position!r} is not allowed: use a number greater '
                         f'than min_position={min_position!r} m (inf: the stroke)')
    error_limit = check_real('error_limit', error_limit, 0.0, min_inclusive=False, unit='m')
    return min_position, float(max_position), error_limit


def _check_profile(reference, load, ndim=1):
    # Writeable copies, whatever the scenario hands out: a read-only array is another numba type
    # of the episode kernels (one more compilation of tens of seconds).
    reference = np.array(reference, dtype=np.float64, order='C')
    load = np.array(load, dtype=np.float64, order='C')
    if reference.ndim != ndim or reference.size < 1 or load.shape != reference.shape:
        kind = ('two 1-D arrays of the same length N >= 1' if ndim == 1 else
                'two arrays of the same shape (n_profiles, N) with n_profiles, N >= 1')
        raise TunerError(f'reference shape {reference.shape} and load shape {load.shape} are not '
                         f'allowed: use {kind}')
    for name, values in (('reference', reference), ('load', load)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            value = float(values[bad[0]])
            raise TunerError(f'{name}[{bad[0]}]={value!r} is not allowed: use finite samples')
    return reference, load


def _per_row(name, value, n_rows, allow_inf):
    """A scalar or (n_rows,) threshold as n_rows float64 values >= 0 (and +inf if allowed)."""
    array = np.asarray(value, dtype=np.float64)
    if array.shape not in ((), (n_rows,)):
        raise TunerError(f'{name} shape {array.shape} is not allowed: use a number or '
                         f'({n_rows},), one per row')
    # A writeable copy, as in _check_profile (a broadcast view is read-only).
    array = np.array(np.broadcast_to(array, (n_rows,)))
    allowed = array >= 0.0
    if not allow_inf:
        allowed &= np.isfinite(array)
    bad = np.flatnonzero(~allowed)
    if bad.size:
        raise TunerError(f'{name}[{bad[0]}]={float(array[bad[0]])!r} is not allowed: use a '
                         'number >= 0' + (' or inf' if allow_inf else ''))
    return array


def run_episode(plant_params, gains, scenario, duration=None, control_period=None,
                n_substeps=DEFAULT_SUBSTEPS, rules=LITERAL_RULES, min_position=0.0,
                max_position=math.inf, error_limit=DEFAULT_ERROR_LIMIT):
    """Run one closed-loop episode and return its time series and ITAE.

    Parameters
    ----------
    plant_params : ehas_plant.parameters.PlantParameters
        Plant (incl. the leakage opening X0 and the loop delay).
    gains : ehas_fuzzy_controller.control_law.FuzzyPIGains
        KI, KP, KU, output limit (V) and the controller's control period (s).
    scenario : ehas_load_profile.scenario.ExcavatorScenario or FileScenario
        Reference and load, sampled with ``sample(scenario, control_period, duration)``.
    duration : float or None
        Episode length (s); None for ``scenario.duration`` (20 s for the default scenario).
    control_period : float or None
        Control period T (s); None for ``gains.control_period``; must equal it otherwise.
    n_substeps : int
        RK4 substeps of the plant per control period, >= 1.
    rules : numpy.ndarray
        (7, 7) rule table (``fis.LITERAL_RULES`` or ``fis.ODD_SYMMETRIC_RULES``), checked by
        ``fis.validate_rules`` (raises ``FuzzyControllerError``).
    min_position, max_position : float
        Stroke/safety limits on the measured position (m); ``max_position`` is capped at the
        plant's stroke. Leaving them aborts with status ``stroke_limit``.
    error_limit : float
        Abort threshold on ``|e_k|`` (m), > 0.

    Returns
    -------
    EpisodeResult

    Raises
    ------
    TunerError
        On invalid arguments (the message names the argument, its value and what is allowed).
    """
    if not isinstance(plant_params, PlantParameters):
        raise TunerError(f'plant_params={plant_params!r} is not allowed: use a PlantParameters')
    if not isinstance(gains, FuzzyPIGains):
        raise TunerError(f'gains={gains!r} is not allowed: use a FuzzyPIGains')
    if control_period is None:
        control_period = gains.control_period
    control_period = check_real('control_period', control_period, 0.0, min_inclusive=False,
                                unit='s')
    if control_period != gains.control_period:
        raise TunerError(f'control_period={control_period!r} is not allowed: use the gains\' '
                         f'control_period={gains.control_period!r} s (the controller\'s error '
                         f'rate depends on it)')
    n_substeps = check_integer('n_substeps', n_substeps, 1)
    table = validate_rules(rules)
    min_position, max_position, error_limit = _check_limits(min_position, max_position,
                                                            error_limit)
    time, reference, load = sample(scenario, control_period, duration)
    reference, load = _check_profile(reference, load)
    trace = np.full((reference.size, _N_TRACE), np.nan)
    pvec = plant_params.to_vector()
    itae, status, total_variation, steps = (np.empty(1), np.empty(1, dtype=np.int64),
                                            np.empty(1), np.empty(1, dtype=np.int64))
    # One row of the batch's lane kernel, with the same limits, so the results match bit for bit.
    _lane_kernel(np.zeros(1, dtype=np.int64), pvec,
                 np.array([[gains.error_gain, gains.error_rate_gain, gains.output_gain]],
                          dtype=np.float64), float(gains.output_limit), reference, load,
                 control_period, n_substeps, table, min_position,
                 min(max_position, pvec[P_STROKE]), error_limit, np.ones(1), 0.0,
                 np.full(1, math.inf), np.full(1, math.inf), itae, status, total_variation,
                 steps, trace)
    itae, status, total_variation, steps = itae[0], status[0], total_variation[0], steps[0]
    columns = {name: np.ascontiguousarray(trace[:, column]) for name, column in (
        ('position', _TRACE_POSITION), ('velocity', _TRACE_VELOCITY),
        ('chamber1_pressure', _TRACE_CHAMBER1_PRESSURE),
        ('chamber2_pressure', _TRACE_CHAMBER2_PRESSURE),
        ('spool_position', _TRACE_SPOOL_POSITION), ('command', _TRACE_COMMAND),
        ('error', _TRACE_ERROR))}
    return EpisodeResult(time=time, reference=reference, load=load, itae=float(itae),
                         total_variation=float(total_variation), status=STATUS_NAMES[status],
                         steps=int(steps), **columns)


def run_episode_batch(plant_pvecs, gains, reference, load, control_period=1e-3,
                      n_substeps=DEFAULT_SUBSTEPS, rules=LITERAL_RULES, output_limit=10.0,
                      min_position=0.0, max_position=math.inf, error_limit=DEFAULT_ERROR_LIMIT,
                      return_total_variation=False, profile_index=None, itae_scale=1.0,
                      variation_weight=0.0, variation_limit=math.inf, cost_bound=math.inf,
                      return_steps=False):
    """Evaluate B closed-loop episodes in parallel (numba ``prange`` over tasks of rows).

    Row b runs the plant ``plant_pvecs[b]`` with the gains ``gains[b]``; rows are independent,
    so several leakage openings X0 (or any plant variants) are just more rows (see
    :func:`plant_vectors`). Each row equals :func:`run_episode` bit for bit when given the
    same samples. An aborted row gets ITAE ``inf`` and its status; the others go on.

    Parameters
    ----------
    plant_pvecs : array_like, shape (B, N_PARAMS)
        Plant parameter vectors (``PlantParameters.to_vector()``).
    gains : array_like, shape (B, 3)
        Columns ``[KI, KP, KU]`` (error gain 1/m, error-rate gain s/m, output gain V), finite;
        their signs are not checked, so a swarm may probe any value (``FuzzyPIGains`` checks
        the gains of a single controller).
    reference, load : array_like, shape (N,) or (n_profiles, N)
        ``r_k`` (m) and ``F_k`` (N) on the control grid (from ``scenario.sample``): one profile
        for every row, or one per scenario variant, selected per row by ``profile_index``.
    control_period : float
        T (s), > 0.
    n_substeps : int
        RK4 substeps per control period, >= 1.
    rules : numpy.ndarray
        (7, 7) rule table, checked by ``fis.validate_rules``.
    output_limit : float
        Command saturation ``u_max`` (V), > 0.
    min_position, max_position : float
        Stroke/safety limits on the measured position (m), ``max_position`` capped at each
        row's stroke.
    error_limit : float
        Abort threshold on ``|e_k|`` (m), > 0.
    return_total_variation : bool
        Also return ``sum_k |u_k - u_{k-1}|`` per row (V), for an anti-chattering penalty.
    profile_index : array_like of int, shape (B,), optional
        Row of ``reference``/``load`` that each row runs; required with 2-D profiles, not
        allowed with 1-D ones.
    itae_scale, variation_limit, cost_bound : float or array_like, shape (B,)
        Early stops (exact pruning, ``fitness.BatchEvaluator.evaluate``): a row stops with
        ``STATUS_CHATTERING`` once its total variation exceeds ``variation_limit`` (V), and with
        ``STATUS_PRUNED`` once its running cost ``itae_scale * ITAE + variation_weight * TV``
        exceeds ``cost_bound`` (the cost's unit). ``itae_scale`` finite >= 0 (1/(m s^2) or 1),
        ``variation_limit`` and ``cost_bound`` >= 0 or ``inf``: ``inf`` (the defaults) never
        stops, and the rows are then bit for bit those without the checks.
    variation_weight : float
        Weight of the total variation in the running cost (cost unit per V), >= 0.
    return_steps : bool
        Also return the control periods each row ran (N unless it stopped early).

    Returns
    -------
    itae : numpy.ndarray, shape (B,)
        ITAE (m s^2), ``inf`` for aborted rows; the ITAE so far for a pruned row.
    status : numpy.ndarray of int64, shape (B,)
        ``STATUS_OK``, ``STATUS_DIVERGED``, ``STATUS_STROKE_LIMIT``, ``STATUS_ERROR_LIMIT``,
        ``STATUS_PRUNED`` or ``STATUS_CHATTERING``.
    total_variation : numpy.ndarray, shape (B,)
        Only if ``return_total_variation``.
    steps : numpy.ndarray of int64, shape (B,)
        Only if ``return_steps``.

    Raises
    ------
    TunerError
        On invalid arguments.
    """
    pvecs = np.ascontiguousarray(plant_pvecs, dtype=np.float64)
    if pvecs.ndim != 2 or pvecs.shape[1] != N_PARAMS or pvecs.shape[0] < 1:
        raise TunerError(f'plant_pvecs shape {pvecs.shape} is not allowed: use (B, {N_PARAMS}) '
                         f'with B >= 1 (rows of PlantParameters.to_vector())')
    gains = np.ascontiguousarray(gains, dtype=np.float64)
    if gains.shape != (pvecs.shape[0], 3) or not np.all(np.isfinite(gains)):
        raise TunerError(f'gains shape {gains.shape} is not allowed: use finite ({pvecs.shape[0]},'
                         f' 3) columns [KI, KP, KU], one row per plant row')
    if profile_index is None:
        references, loads = (profile[None, :] for profile in _check_profile(reference, load))
        profile_index = np.zeros(pvecs.shape[0], dtype=np.int64)
    else:
        references, loads = _check_profile(reference, load, ndim=2)
        profile_index = np.ascontiguousarray(profile_index, dtype=np.int64)
        if profile_index.shape != (pvecs.shape[0],) or np.any(profile_index < 0) or np.any(
                profile_index >= references.shape[0]):
            raise TunerError(f'profile_index (shape {profile_index.shape}) is not allowed: use '
                             f'{pvecs.shape[0]} integers in [0, {references.shape[0]}), one '
                             'profile row per plant row')
    control_period = check_real('control_period', control_period, 0.0, min_inclusive=False,
                                unit='s')
    n_substeps = check_integer('n_substeps', n_substeps, 1)
    table = validate_rules(rules)
    output_limit = check_real('output_limit', output_limit, 0.0, min_inclusive=False, unit='V')
    min_position, max_position, error_limit = _check_limits(min_position, max_position,
                                                            error_limit)
    n_rows = pvecs.shape[0]
    itae_scale = _per_row('itae_scale', itae_scale, n_rows, False)
    variation_weight = check_real('variation_weight', variation_weight, 0.0)
    variation_limit = _per_row('variation_limit', variation_limit, n_rows, True)
    cost_bound = _per_row('cost_bound', cost_bound, n_rows, True)
    itae = np.empty(n_rows)
    status = np.empty(n_rows, dtype=np.int64)
    total_variation = np.empty(n_rows)
    steps = np.empty(n_rows, dtype=np.int64)
    task_rows, task_start = _lane_tasks(pvecs, profile_index)
    # Hand out tasks one at a time: tasks whose rows stop early free their thread for the others
    # (numba's default splits the tasks into one fixed block per thread).
    previous_chunksize = numba.set_parallel_chunksize(1)
    try:
        _batch_kernel(task_rows, task_start, pvecs, gains, output_limit, references, loads,
                      profile_index, control_period, n_substeps, table, min_position,
                      max_position, error_limit, itae_scale, variation_weight, variation_limit,
                      cost_bound, itae, status, total_variation, steps)
    finally:
        numba.set_parallel_chunksize(previous_chunksize)
    return (itae, status) + ((total_variation,) if return_total_variation else ()) + (
        (steps,) if return_steps else ())


def plant_vectors(plant_params, leakage_openings):
    """Parameter vectors of one plant at several leakage openings X0 (rows for the batch).

    Parameters
    ----------
    plant_params : ehas_plant.parameters.PlantParameters
        Base plant.
    leakage_openings : sequence of float
        X0 values (m), validated by ``PlantParameters``.

    Returns
    -------
    numpy.ndarray, shape (len(leakage_openings), N_PARAMS)

    Raises
    ------
    TunerError
        If ``leakage_openings`` is empty; ``PlantError`` for an invalid X0.
    """
    openings = list(leakage_openings)
    if not openings:
        raise TunerError('leakage_openings=[] is not allowed: use at least one X0 value (m)')
    return np.array([plant_params.replace(leakage_opening=x0).to_vector() for x0 in openings])
