"""Several plants of one parameter vector integrated together, SIMD across the plants (numba).

The tuner's batch episodes (``ehas_pso_tuner.episode``) step the plants of up to :data:`LANES`
rows in one :func:`advance_lanes` call per control period. It runs the integration of
:func:`ehas_plant.model.advance_switching` with the same kernels of :mod:`ehas_plant.model` in
the same order, over arrays of lanes that LLVM turns into four-lane AVX2 code, so each lane
equals the scalar integration bit for bit (docs/model.md).
"""
from numba import njit

from ehas_plant.model import (INTEGRATOR_EULER, N_STATES, P_INTEGRATOR, P_VALVE_MODE,
                              VALVE_STATIC, rates, rk4_update, stage_point)

_JIT = dict(cache=True, error_model='numpy', nogil=True)

#: Capacity of the lane buffers of :func:`advance_lanes` (plants stepped together).
LANES = 8


@njit(inline='always', **_JIT)
def _lane_stage_point_rates(x, k, step, lane, target, load_force, pvec):
    # The rates at lane ``lane``'s stage point x + step k (lane arrays of advance_lanes).
    return rates(stage_point(x[lane], k[lane], step),
                 stage_point(x[LANES + lane], k[LANES + lane], step),
                 stage_point(x[2 * LANES + lane], k[2 * LANES + lane], step),
                 stage_point(x[3 * LANES + lane], k[3 * LANES + lane], step),
                 stage_point(x[4 * LANES + lane], k[4 * LANES + lane], step),
                 stage_point(x[5 * LANES + lane], k[5 * LANES + lane], step),
                 stage_point(x[6 * LANES + lane], k[6 * LANES + lane], step),
                 target[lane], load_force, pvec)


@njit(inline='always', **_JIT)
def _lane_stage_rates(x, k, step, target, load_force, pvec, out, n_lanes):
    # An RK4 middle stage over the lanes: ``out`` = the rates at x + step k.
    for lane in range(n_lanes):
        rate = _lane_stage_point_rates(x, k, step, lane, target, load_force, pvec)
        for i in range(N_STATES):
            out[i * LANES + lane] = rate[i]


@njit(**_JIT)
def advance_lanes(states, n_lanes, pvec, first_targets, first_substeps, targets, load_force,
                  control_period, n_substeps, stages):
    """Advance ``n_lanes`` plants of one parameter vector over one control period, in place.

    The same integration as :func:`ehas_plant.model.advance_switching` (the same ``rates``,
    ``stage_point`` and ``rk4_update`` in the same order), so each lane equals an
    ``advance_switching`` call on that plant bit for bit. The plants are stored structure of
    arrays, state entry i of lane l at ``states[i * LANES + l]``, and every loop runs over the
    lanes, which LLVM turns into SIMD code (four lanes per AVX2 instruction, the ``exp`` of the
    Stribeck curve included: :mod:`ehas_plant.exponential`).

    Parameters
    ----------
    states : ndarray, shape (N_STATES * LANES,)
        Lane states (SI units), overwritten with the states at the end of the period.
    n_lanes : int
        Lanes in use, ``0..LANES`` (the first ``n_lanes`` of each state entry).
    pvec : ndarray
        Parameter vector shared by all lanes.
    first_targets : ndarray, shape (LANES,)
        Spool targets (``model.spool_target``, m) over the first ``first_substeps`` substeps.
    first_substeps : int
        Substeps in ``[0, n_substeps]`` that see ``first_targets``.
    targets : ndarray, shape (LANES,)
        Spool targets over the remaining substeps, m.
    load_force : float
        Load held over the period, shared by all lanes, N (positive opposes extension).
    control_period : float
        Period, s.
    n_substeps : int
        Integration steps per period.
    stages : tuple of three ndarray, each shape (N_STATES * LANES,)
        Scratch for the rates of the first three RK4 stages (three separate arrays),
        overwritten.
    """
    h = control_period / n_substeps
    half = 0.5 * h
    sixth = h / 6.0
    euler = pvec[P_INTEGRATOR] == INTEGRATOR_EULER
    x = states
    # Three arrays for RK4's rates a, b, c: with offsets into one array LLVM cannot tell that a
    # stage never writes what it reads, and with rows of one 2-D array it needs more run-time
    # overlap checks than it allows; either way it would not vectorise the middle stages.
    a, b, c = stages
    for substep in range(n_substeps):
        target = first_targets if substep < first_substeps else targets
        for lane in range(n_lanes):
            rate = rates(x[lane], x[LANES + lane], x[2 * LANES + lane], x[3 * LANES + lane],
                         x[4 * LANES + lane], x[5 * LANES + lane], x[6 * LANES + lane],
                         target[lane], load_force, pvec)
            for i in range(N_STATES):
                a[i * LANES + lane] = rate[i]
        if euler:
            for lane in range(n_lanes):
                for i in range(N_STATES):
                    entry = i * LANES + lane
                    x[entry] = stage_point(x[entry], a[entry], h)
            continue
        _lane_stage_rates(x, a, half, target, load_force, pvec, b, n_lanes)
        _lane_stage_rates(x, b, half, target, load_force, pvec, c, n_lanes)
        for lane in range(n_lanes):
            rate = _lane_stage_point_rates(x, c, h, lane, target, load_force, pvec)
            for i in range(N_STATES):
                entry = i * LANES + lane
                x[entry] = rk4_update(x[entry], a[entry], b[entry],
                                      c[entry], rate[i], sixth)
    if pvec[P_VALVE_MODE] == VALVE_STATIC:
        # As advance_switching: the spool entry shows the last substep's target.
        target = first_targets if n_substeps - 1 < first_substeps else targets
        for lane in range(n_lanes):
            x[5 * LANES + lane] = target[lane]
            x[6 * LANES + lane] = 0.0
