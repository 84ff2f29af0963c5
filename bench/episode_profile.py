"""Where the time of a control period goes (``scripts/bench.sh episode_profile``).

numba-compiled microbenchmarks, one thread, each part called on the inputs of a recorded 20 s
episode (default scenario, ``DEFAULT_GAINS``, X0 = 8e-5 m), so branches and magnitudes are those
of a real episode. Best of five runs of each, in CPU time of the process (the machine is shared:
wall time would count the periods in which other jobs had the core).
"""
import math
import time

import numpy as np
import numba
from numba import njit

from ehas_fuzzy_controller.control_law import DEFAULT_GAINS, fuzzy_pi_step
from ehas_fuzzy_controller.fis import LITERAL_RULES, evaluate
from ehas_load_profile.scenario import ExcavatorScenario, sample
from ehas_plant.loop_delay import delayed_commands
from ehas_plant.lanes import LANES, advance_lanes
from ehas_plant.model import (N_STATES, advance_switching, rates, set_initial_state,
                              spool_target, stribeck_force)
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner.episode import itae_term, run_episode, run_episode_batch

#: Lanes of the lane benchmark, a full task (a 25-particle batch runs as tasks of 8, 8, 4, 5).
PROFILE_LANES = LANES


@njit
def _rates_loop(states, targets, loads, pvec):
    total = 0.0
    for k in range(states.shape[0]):
        rate = rates(states[k, 0], states[k, 1], states[k, 2], states[k, 3], states[k, 4],
                     states[k, 5], states[k, 6], targets[k], loads[k], pvec)
        total += rate[1] + rate[2] + rate[3] + rate[4]
    return total


@njit
def _stribeck_loop(states, pvec):
    total = 0.0
    for k in range(states.shape[0]):
        total += stribeck_force(states[k, 1], pvec)
    return total


@njit
def _advance_loop(states, commands, loads, pvec, n_substeps):
    state = np.empty(N_STATES)
    total = 0.0
    for k in range(states.shape[0]):
        state[:] = states[k]
        advance_switching(state, pvec, commands[k], 0, commands[k], loads[k], 1e-3, n_substeps)
        total += state[0]
    return total


@njit
def _lanes_loop(start, commands, loads, pvec, n_lanes, n_substeps):
    states = np.empty(N_STATES * LANES)
    stages = (np.empty(N_STATES * LANES), np.empty(N_STATES * LANES), np.empty(N_STATES * LANES))
    targets = np.empty(LANES)
    state = np.empty(N_STATES)
    set_initial_state(state, pvec, start)
    for lane in range(LANES):
        for i in range(N_STATES):
            states[i * LANES + lane] = state[i]
    for k in range(commands.shape[0]):
        for lane in range(n_lanes):
            # Slightly different commands per lane, so that the lanes do not stay identical.
            targets[lane] = spool_target(commands[k] * (1.0 + 1e-3 * lane), pvec)
        advance_lanes(states, n_lanes, pvec, targets, 0, targets, loads[k], 1e-3, n_substeps,
                      stages)
    return states[0]


@njit
def _fuzzy_loop(errors, rules):
    total = 0.0
    for k in range(1, errors.shape[0]):
        total += fuzzy_pi_step(errors[k], errors[k - 1], 0.0, 2000.0, 10.0, 0.5, 10.0, 1e-3,
                               rules)
    return total


@njit
def _evaluate_loop(errors, rules):
    total = 0.0
    for k in range(1, errors.shape[0]):
        total += evaluate(2000.0 * errors[k], 10.0 * (errors[k] - errors[k - 1]) / 1e-3, rules)
    return total


@njit
def _bookkeeping_loop(errors, commands, pvec):
    history = np.zeros(2)
    total = 0.0
    for k in range(errors.shape[0]):
        total += itae_term(k, errors[k], 1e-3) + abs(commands[k])
        in_flight, arrived = delayed_commands(history, k, commands[k], 0)
        total += spool_target(in_flight, pvec) + spool_target(arrived, pvec)
    return total


def _best_ns(function, *args, per=1):
    function(*args)
    best = math.inf
    for _ in range(5):
        start = time.process_time()
        function(*args)
        best = min(best, time.process_time() - start)
    return 1e9 * best / per


def profile_figures():
    """Cost of each part of a control period, one thread.

    Returns
    -------
    list of (str, float, str)
        ``profile_rates_ns`` (one ``rates``), ``profile_stribeck_exp_ns`` (its ``exp``),
        ``profile_advance_switching_ns`` (one scalar period, 16 ``rates``),
        ``profile_advance_lanes_ns_per_lane`` (one period of 8 lanes, per lane),
        ``profile_fuzzy_pi_step_ns`` and ``profile_fis_evaluate_ns`` (its inference),
        ``profile_bookkeeping_ns`` (ITAE term, total variation, delay ring buffer, spool
        targets), ``profile_episode_row_period_ns`` (an 8-row batch on one thread per row and
        period) and ``profile_scenario_sample_ns`` (sampling the scenario, once per batch, per
        period).
    """
    scenario = ExcavatorScenario()
    plant = PlantParameters(leakage_opening=8e-5)
    pvec = plant.to_vector()
    result = run_episode(plant, DEFAULT_GAINS, scenario)
    n_steps = result.time.size
    states = np.zeros((n_steps, N_STATES))
    states[:, 0], states[:, 1] = result.position, result.velocity
    states[:, 2], states[:, 3] = result.chamber1_pressure, result.chamber2_pressure
    states[:, 5] = result.spool_position
    targets = np.array([spool_target(u, pvec) for u in result.command])
    _, reference, load = sample(scenario, 1e-3)
    rows = PROFILE_LANES
    pvecs = np.tile(pvec, (rows, 1))
    gains = np.tile([DEFAULT_GAINS.error_gain, DEFAULT_GAINS.error_rate_gain,
                     DEFAULT_GAINS.output_gain], (rows, 1))
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        episode = _best_ns(run_episode_batch, pvecs, gains, reference, load, per=rows * n_steps)
    finally:
        numba.set_num_threads(threads)
    figures = {
        'profile_rates_ns': _best_ns(_rates_loop, states, targets, result.load, pvec,
                                     per=n_steps),
        'profile_stribeck_exp_ns': _best_ns(_stribeck_loop, states, pvec, per=n_steps),
        'profile_advance_switching_ns': _best_ns(_advance_loop, states, result.command,
                                                 result.load, pvec, 4, per=n_steps),
        'profile_advance_lanes_ns_per_lane': _best_ns(
            _lanes_loop, reference[0], result.command, result.load, pvec, PROFILE_LANES, 4,
            per=n_steps * PROFILE_LANES),
        'profile_fuzzy_pi_step_ns': _best_ns(_fuzzy_loop, result.error, LITERAL_RULES,
                                             per=n_steps - 1),
        'profile_fis_evaluate_ns': _best_ns(_evaluate_loop, result.error, LITERAL_RULES,
                                            per=n_steps - 1),
        'profile_bookkeeping_ns': _best_ns(_bookkeeping_loop, result.error, result.command,
                                           pvec, per=n_steps),
        'profile_episode_row_period_ns': episode,
        'profile_scenario_sample_ns': _best_ns(sample, scenario, 1e-3, per=n_steps),
    }
    return [(name, round(value, 1), 'ns') for name, value in figures.items()]
