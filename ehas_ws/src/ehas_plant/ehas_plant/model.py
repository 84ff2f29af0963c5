"""Numba kernels of the electro-hydraulic actuator (Wonohadidjojo et al. 2013, section 2).

One implementation of each equation; the ROS node, :class:`ehas_plant.plant.Plant`, the batch
wrappers and the tuner's closed-loop episode all call these kernels. Every kernel takes the
parameter vector built by :meth:`ehas_plant.parameters.PlantParameters.to_vector` (layout: the
``P_*`` indices below) and works in SI units.

Model (docs/model.md maps every line to the paper):

- piston: ``dx/dt = v``; ``m dv/dt = A_p (P1 - P2) - F_friction - F_load + F_end_stop``
  (eqs 1-5 with the load and the end stops added; positive load opposes extension);
- chambers: ``dP1/dt = beta/V1 (Q1 - A_p v - C_t (P1 - P2))``,
  ``dP2/dt = beta/V2 (-Q2 + A_p v + C_t (P1 - P2))``, ``V1 = V_dead + A_p x``,
  ``V2 = V_dead + A_p (L - x)`` (per-chamber form of eqs 6/8);
- port flows: four-orifice Eryilmaz-Wilson relations, eqs 19-26, symmetric valve;
- friction: LuGre, eqs 16-18;
- spool: ``X_v = k_v u`` (eq 12), or first-order (eq 9) or second-order (eq 10) dynamics;
- loop timing: the command reaches the valve ``loop_delay`` after the sample it was computed
  from (:mod:`ehas_plant.loop_delay` says which command the valve sees when,
  :func:`advance_switching` integrates a period whose command changes); 0 is the paper's
  ideal loop.

Integration (:func:`advance`): fixed steps of classical RK4 (the default) or of explicit Euler,
the integrators a fixed-step Simulink model might use (``P_INTEGRATOR``); both call the same
:func:`rates`, and so does :mod:`ehas_plant.lanes`, which integrates several plants at once.
"""
import math

import numpy as np
from numba import njit

from ehas_plant.exponential import exp

# State vector indices.
POSITION = 0
VELOCITY = 1
CHAMBER1_PRESSURE = 2
CHAMBER2_PRESSURE = 3
BRISTLE_DEFLECTION = 4
SPOOL_POSITION = 5
SPOOL_VELOCITY = 6
N_STATES = 7
STATE_NAMES = ('position', 'velocity', 'chamber1_pressure', 'chamber2_pressure',
               'bristle_deflection', 'spool_position', 'spool_velocity')

# Output vector indices (filled by `outputs`).
LOAD_PRESSURE = 0
HYDRAULIC_FORCE = 1
FRICTION_FORCE = 2
PORT1_FLOW = 3
PORT2_FLOW = 4
INTERNAL_LEAKAGE_FLOW = 5
RETURN_FLOW = 6
CROSS_PORT_LEAKAGE_FLOW = 7
END_STOP_FORCE = 8
ACCELERATION = 9
EFFECTIVE_SPOOL_POSITION = 10
N_OUTPUTS = 11
OUTPUT_NAMES = ('load_pressure', 'hydraulic_force', 'friction_force', 'port1_flow', 'port2_flow',
                'internal_leakage_flow', 'return_flow', 'cross_port_leakage_flow',
                'end_stop_force', 'acceleration', 'effective_spool_position')

# Valve dynamics codes stored at P_VALVE_MODE.
VALVE_STATIC = 0
VALVE_FIRST_ORDER = 1
VALVE_SECOND_ORDER = 2

# Integrator codes stored at P_INTEGRATOR.
INTEGRATOR_RK4 = 0
INTEGRATOR_EULER = 1

# Parameter vector layout (derived constants are precomputed by PlantParameters.to_vector).
P_SUPPLY_PRESSURE = 0
P_RETURN_PRESSURE = 1
P_PISTON_AREA = 2
P_STROKE = 3
P_INVERSE_MASS = 4
P_BULK_MODULUS = 5
P_DEAD_VOLUME = 6
P_CROSS_PORT_LEAKAGE = 7          # C_t, m^3/(s Pa)
P_ORIFICE_GAIN = 8                # K of eqs 21-27, m^2/(s sqrt(Pa))
P_LEAKAGE_OPENING = 9             # X0, m
P_LEAKAGE_COEFFICIENT = 10        # k_f (all four k of eqs 22-26)
P_VALVE_GAIN = 11                 # k_v, m/V
P_MAX_COMMAND_VOLTAGE = 12
P_BRISTLE_STIFFNESS = 13          # sigma_0
P_BRISTLE_DAMPING = 14            # sigma_1
P_VISCOUS_FRICTION = 15           # sigma_2
P_COULOMB_FRICTION = 16           # F_c
P_STRIBECK_DROP = 17              # F_s - F_c
P_INVERSE_STRIBECK_VELOCITY_SQUARED = 18
P_LAMINAR_TRANSITION_PRESSURE = 19
P_LAMINAR_LINEAR = 20             # 5 / (4 sqrt(p_t))
P_LAMINAR_CUBIC = 21              # 1 / (4 sqrt(p_t) p_t^2)
P_END_STOP_STIFFNESS = 22
P_END_STOP_DAMPING = 23
P_VALVE_MODE = 24
P_VALVE_INVERSE_TIME_CONSTANT = 25
P_VALVE_NATURAL_FREQUENCY_SQUARED = 26
P_VALVE_TWO_ZETA_OMEGA = 27
P_INTEGRATOR = 28
P_LOOP_DELAY = 29                 # s, command-to-valve transport delay
N_PARAMS = 30

# Substeps of RK4 per 1 ms control period; chosen from the convergence table in docs/model.md.
DEFAULT_SUBSTEPS = 4

_JIT = dict(cache=True, error_model='numpy', nogil=True)
# rates and its parts are inlined into their callers (inline='always'): the loop vectoriser of
# ehas_plant.lanes.advance_lanes only sees through code that numba has inlined, not through calls.


@njit(inline='always', **_JIT)
def orifice_root(pressure_drop, pvec):
    """Signed square root of an orifice pressure drop with a laminar transition.

    ``sign(dp) sqrt(|dp|)`` for ``|dp| >= p_t``; below ``p_t`` the odd cubic
    ``dp (5 - (dp/p_t)^2) / (4 sqrt(p_t))``, which matches value and slope at ``|dp| = p_t``,
    so the flow is C1 and its slope at ``dp = 0`` is finite (``5 / (4 sqrt(p_t))``).

    Parameters
    ----------
    pressure_drop : float
        Upstream minus downstream pressure, Pa.
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    float
        Root, sqrt(Pa).
    """
    # Both branches are computed and one is selected: branch-free code lets the compiler emit a
    # single sqrt per orifice (the branchy form cost two) and no jumps.
    magnitude = abs(pressure_drop)
    turbulent = math.copysign(np.sqrt(magnitude), pressure_drop)
    laminar = pressure_drop * (pvec[P_LAMINAR_LINEAR]
                               - pvec[P_LAMINAR_CUBIC] * pressure_drop * pressure_drop)
    return turbulent if magnitude >= pvec[P_LAMINAR_TRANSITION_PRESSURE] else laminar


@njit(inline='always', **_JIT)
def orifice_flows(chamber1_pressure, chamber2_pressure, spool_position, pvec):
    """Flows through the four valve orifices, eqs 23-26 with K and k equal for all four.

    Parameters
    ----------
    chamber1_pressure, chamber2_pressure : float
        Port pressures, Pa.
    spool_position : float
        Spool displacement X_v, m (positive extends the piston).
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    tuple of float
        ``(Q_1S, Q_1R, Q_2S, Q_2R)``, m^3/s: supply to port 1, port 1 to return, supply to
        port 2, port 2 to return.
    """
    supply = pvec[P_SUPPLY_PRESSURE]
    tank = pvec[P_RETURN_PRESSURE]
    gain = pvec[P_ORIFICE_GAIN]
    x0 = pvec[P_LEAKAGE_OPENING]
    opening = abs(spool_position)
    metering = gain * (x0 + opening)
    # Eryilmaz-Wilson: the overlapped land leaks through an area inversely proportional to overlap,
    # X0^2 / (X0 + k |X_v|), written so that it equals X0 exactly at null (exact null equilibrium).
    leakage = gain * x0 * (x0 / (x0 + pvec[P_LEAKAGE_COEFFICIENT] * opening))
    root_1s = orifice_root(supply - chamber1_pressure, pvec)
    root_1r = orifice_root(chamber1_pressure - tank, pvec)
    root_2s = orifice_root(supply - chamber2_pressure, pvec)
    root_2r = orifice_root(chamber2_pressure - tank, pvec)
    # Selects instead of branches, here and in the other kernels of rates: the lane integrator
    # (ehas_plant.lanes) is vectorised across plants only if its loop body has no branches.
    extending = spool_position >= 0.0
    supply_side = metering if extending else leakage
    return_side = leakage if extending else metering
    return (supply_side * root_1s, return_side * root_1r, return_side * root_2s,
            supply_side * root_2r)


@njit(inline='always', **_JIT)
def stribeck_force(velocity, pvec):
    """Stribeck curve ``sigma_0 g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2)`` (eq 18).

    Parameters
    ----------
    velocity : float
        Piston velocity, m/s.
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    float
        Steady sliding friction magnitude without the viscous part, N.
    """
    # The branch-free exp of ehas_plant.exponential: a libm call would keep the lanes scalar.
    return pvec[P_COULOMB_FRICTION] + pvec[P_STRIBECK_DROP] * exp(
        -velocity * velocity * pvec[P_INVERSE_STRIBECK_VELOCITY_SQUARED])


@njit(inline='always', **_JIT)
def bristle_rate(bristle_deflection, velocity, pvec):
    """LuGre bristle dynamics ``dz/dt = v - sigma_0 |v| z / (sigma_0 g(v))`` (eq 17).

    Parameters
    ----------
    bristle_deflection : float
        Bristle state z, m.
    velocity : float
        Piston velocity, m/s.
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    float
        ``dz/dt``, m/s.
    """
    return velocity - pvec[P_BRISTLE_STIFFNESS] * abs(velocity) * bristle_deflection / (
        stribeck_force(velocity, pvec))


@njit(inline='always', **_JIT)
def friction_force(bristle_deflection, velocity, bristle_deflection_rate, pvec):
    """LuGre friction ``F_f = sigma_0 z + sigma_1 dz/dt + sigma_2 v`` (eq 16).

    Parameters
    ----------
    bristle_deflection : float
        Bristle state z, m.
    velocity : float
        Piston velocity, m/s.
    bristle_deflection_rate : float
        ``dz/dt`` from :func:`bristle_rate`, m/s.
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    float
        Friction force opposing motion (positive for positive velocity), N.
    """
    return (pvec[P_BRISTLE_STIFFNESS] * bristle_deflection
            + pvec[P_BRISTLE_DAMPING] * bristle_deflection_rate
            + pvec[P_VISCOUS_FRICTION] * velocity)


@njit(inline='always', **_JIT)
def end_stop_force(position, velocity, pvec):
    """Unilateral spring-damper end stops at ``x = 0`` and ``x = L``.

    The force is clamped so that a stop only pushes, never pulls: the damper cannot glue the
    piston to the stop while it leaves, and the contact cannot add energy.

    Parameters
    ----------
    position : float
        Piston position, m.
    velocity : float
        Piston velocity, m/s.
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    float
        Force on the piston, N (positive pushes toward extension; zero inside the stroke).
    """
    stiffness = pvec[P_END_STOP_STIFFNESS]
    damping = pvec[P_END_STOP_DAMPING]
    # Comparisons rather than max/min: numba's max/min keep the loop of advance_lanes scalar.
    retracted_force = -stiffness * position - damping * velocity
    retracted_force = retracted_force if retracted_force > 0.0 else 0.0
    overtravel = position - pvec[P_STROKE]
    extended_force = -stiffness * overtravel - damping * velocity
    extended_force = extended_force if extended_force < 0.0 else 0.0
    inside_or_extended = extended_force if overtravel > 0.0 else 0.0
    return retracted_force if position < 0.0 else inside_or_extended


@njit(**_JIT)
def spool_target(command_voltage, pvec):
    """Steady spool position ``k_v u`` (eq 12) for the saturated command.

    Parameters
    ----------
    command_voltage : float
        Valve command, V (clipped to +-``max_command_voltage``).
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    float
        Spool position, m.
    """
    limit = pvec[P_MAX_COMMAND_VOLTAGE]
    return pvec[P_VALVE_GAIN] * min(max(command_voltage, -limit), limit)


@njit(inline='always', **_JIT)
def rates(position, velocity, chamber1_pressure, chamber2_pressure, bristle_deflection,
          spool_position, spool_velocity, target_spool_position, load_force, pvec):
    """Time derivative of the state (all model equations), as a tuple in state order.

    With static valve dynamics the spool sits at ``target_spool_position`` and its two state
    derivatives are zero.

    Parameters
    ----------
    position, velocity, chamber1_pressure, chamber2_pressure, bristle_deflection, \
spool_position, spool_velocity : float
        State entries (m, m/s, Pa, Pa, m, m, m/s).
    target_spool_position : float
        ``k_v sat(u)`` from :func:`spool_target`, m.
    load_force : float
        External load, N (positive opposes extension).
    pvec : ndarray
        Parameter vector.

    Returns
    -------
    tuple of float
        ``(dx/dt, dv/dt, dP1/dt, dP2/dt, dz/dt, dX_v/dt, d2X_v/dt2)`` in m/s, m/s^2, Pa/s, Pa/s,
        m/s, m/s, m/s^2.
    """
    mode = pvec[P_VALVE_MODE]
    static = mode == VALVE_STATIC
    first_order = mode == VALVE_FIRST_ORDER
    # All three valve models are evaluated and one is selected (no branches, see orifice_flows).
    first_order_rate = ((target_spool_position - spool_position)
                        * pvec[P_VALVE_INVERSE_TIME_CONSTANT])
    second_order_acceleration = (pvec[P_VALVE_NATURAL_FREQUENCY_SQUARED]
                                 * (target_spool_position - spool_position)
                                 - pvec[P_VALVE_TWO_ZETA_OMEGA] * spool_velocity)
    spool = target_spool_position if static else spool_position
    dynamic_rate = first_order_rate if first_order else spool_velocity
    spool_rate = 0.0 if static else dynamic_rate
    dynamic_acceleration = 0.0 if first_order else second_order_acceleration
    spool_acceleration = 0.0 if static else dynamic_acceleration
    q1s, q1r, q2s, q2r = orifice_flows(chamber1_pressure, chamber2_pressure, spool, pvec)
    area = pvec[P_PISTON_AREA]
    dead = pvec[P_DEAD_VOLUME]
    volume1 = dead + area * position
    volume2 = dead + area * (pvec[P_STROKE] - position)
    # One division for both chamber capacitances.
    scale = pvec[P_BULK_MODULUS] / (volume1 * volume2)
    pressure_difference = chamber1_pressure - chamber2_pressure
    displacement_flow = area * velocity + pvec[P_CROSS_PORT_LEAKAGE] * pressure_difference
    chamber1_rate = scale * volume2 * (q1s - q1r - displacement_flow)
    chamber2_rate = scale * volume1 * (q2s - q2r + displacement_flow)
    z_rate = bristle_rate(bristle_deflection, velocity, pvec)
    net_force = (area * pressure_difference
                 - friction_force(bristle_deflection, velocity, z_rate, pvec)
                 - load_force + end_stop_force(position, velocity, pvec))
    return (velocity, net_force * pvec[P_INVERSE_MASS], chamber1_rate, chamber2_rate, z_rate,
            spool_rate, spool_acceleration)


@njit(**_JIT)
def derivative(time, state, pvec, command_voltage, load_force):
    """State derivative for :func:`scipy.integrate.solve_ivp` (``args=(pvec, u, F)``).

    Parameters
    ----------
    time : float
        Time, s (unused: the model is autonomous for a held command and load).
    state : ndarray
        State vector (``N_STATES``).
    pvec : ndarray
        Parameter vector.
    command_voltage : float
        Valve command, V.
    load_force : float
        External load along the rod, N (positive opposes extension).

    Returns
    -------
    ndarray
        ``d state / dt`` in SI units.
    """
    return np.array(rates(state[0], state[1], state[2], state[3], state[4], state[5], state[6],
                          spool_target(command_voltage, pvec), load_force, pvec))


@njit(**_JIT)
def set_initial_state(state, pvec, position):
    """Fill ``state`` in place: at rest at ``position``, null-pressure equilibrium.

    At zero spool, the symmetric valve holds both chambers at ``(P_S + P_R) / 2``; the bristles
    are relaxed and the spool is centred.

    Parameters
    ----------
    state : ndarray
        State vector (``N_STATES``), overwritten.
    pvec : ndarray
        Parameter vector.
    position : float
        Piston position, m.
    """
    null_pressure = 0.5 * (pvec[P_SUPPLY_PRESSURE] + pvec[P_RETURN_PRESSURE])
    state[POSITION] = position
    state[VELOCITY] = 0.0
    state[CHAMBER1_PRESSURE] = null_pressure
    state[CHAMBER2_PRESSURE] = null_pressure
    state[BRISTLE_DEFLECTION] = 0.0
    state[SPOOL_POSITION] = 0.0
    state[SPOOL_VELOCITY] = 0.0


@njit(**_JIT)
def initial_state(pvec, position):
    """New state at rest at ``position`` in null-pressure equilibrium (see `set_initial_state`).

    Parameters
    ----------
    pvec : ndarray
        Parameter vector.
    position : float
        Piston position, m.

    Returns
    -------
    ndarray
        State vector (``N_STATES``).
    """
    state = np.empty(N_STATES)
    set_initial_state(state, pvec, position)
    return state


@njit(**_JIT)
def advance(state, pvec, command_voltage, load_force, control_period, n_substeps):
    """Advance one plant over one control period in place (fixed substeps).

    The command (saturated at the maximum command voltage) and the load are held over the
    period. The integrator is classical RK4 or explicit Euler, as ``pvec[P_INTEGRATOR]`` says.
    No allocation: callable from other ``@njit`` code, including ``prange`` loops.

    Parameters
    ----------
    state : ndarray
        State vector (``N_STATES``), overwritten with the state at the end of the period.
    pvec : ndarray
        Parameter vector.
    command_voltage : float
        Valve command held over the period, V.
    load_force : float
        Load held over the period, N (positive opposes extension).
    control_period : float
        Period, s.
    n_substeps : int
        Integration steps per period.
    """
    advance_switching(state, pvec, command_voltage, 0, command_voltage, load_force,
                      control_period, n_substeps)


@njit(inline='always', **_JIT)
def stage_point(value, rate, step):
    """One state entry moved along a rate, ``value + step * rate``: an RK4 stage point or an
    explicit Euler step.

    Parameters
    ----------
    value : float
        State entry (its SI unit).
    rate : float
        Its time derivative (unit per s).
    step : float
        Time step, s.

    Returns
    -------
    float
    """
    return value + step * rate


@njit(inline='always', **_JIT)
def rk4_update(value, a, b, c, d, sixth):
    """Classical RK4 update of one state entry, ``value + h/6 (a + 2 (b + c) + d)``.

    Parameters
    ----------
    value : float
        State entry at the start of the step (its SI unit).
    a, b, c, d : float
        Its rates at the four stages (unit per s).
    sixth : float
        ``h / 6``, s.

    Returns
    -------
    float
    """
    return value + sixth * (a + 2.0 * (b + c) + d)


@njit(**_JIT)
def advance_switching(state, pvec, first_command, first_substeps, command_voltage, load_force,
                      control_period, n_substeps):
    """Advance one control period whose command changes after ``first_substeps`` substeps.

    The valve sees ``first_command`` over the first ``first_substeps`` substeps and
    ``command_voltage`` over the rest: a command that arrives part-way through the period (see
    :func:`ehas_plant.loop_delay.loop_delay_split`). With ``first_substeps = 0`` this is :func:`advance`, bit for bit.

    Parameters
    ----------
    state : ndarray
        State vector (``N_STATES``), overwritten with the state at the end of the period.
    pvec : ndarray
        Parameter vector.
    first_command : float
        Command over the first substeps (the previous one still in flight), V.
    first_substeps : int
        Substeps in ``[0, n_substeps]`` that see ``first_command``.
    command_voltage : float
        Command over the remaining substeps, V.
    load_force : float
        Load held over the period, N (positive opposes extension).
    control_period : float
        Period, s.
    n_substeps : int
        Integration steps per period.
    """
    first_target = spool_target(first_command, pvec)
    second_target = spool_target(command_voltage, pvec)
    target = second_target
    h = control_period / n_substeps
    half = 0.5 * h
    sixth = h / 6.0
    euler = pvec[P_INTEGRATOR] == INTEGRATOR_EULER
    x0, x1, x2, x3, x4, x5, x6 = (state[0], state[1], state[2], state[3], state[4], state[5],
                                  state[6])
    for substep in range(n_substeps):
        target = first_target if substep < first_substeps else second_target
        a = rates(x0, x1, x2, x3, x4, x5, x6, target, load_force, pvec)
        if euler:
            x0 = stage_point(x0, a[0], h)
            x1 = stage_point(x1, a[1], h)
            x2 = stage_point(x2, a[2], h)
            x3 = stage_point(x3, a[3], h)
            x4 = stage_point(x4, a[4], h)
            x5 = stage_point(x5, a[5], h)
            x6 = stage_point(x6, a[6], h)
            continue
        b = rates(stage_point(x0, a[0], half), stage_point(x1, a[1], half),
                  stage_point(x2, a[2], half), stage_point(x3, a[3], half),
                  stage_point(x4, a[4], half), stage_point(x5, a[5], half),
                  stage_point(x6, a[6], half), target, load_force, pvec)
        c = rates(stage_point(x0, b[0], half), stage_point(x1, b[1], half),
                  stage_point(x2, b[2], half), stage_point(x3, b[3], half),
                  stage_point(x4, b[4], half), stage_point(x5, b[5], half),
                  stage_point(x6, b[6], half), target, load_force, pvec)
        d = rates(stage_point(x0, c[0], h), stage_point(x1, c[1], h), stage_point(x2, c[2], h),
                  stage_point(x3, c[3], h), stage_point(x4, c[4], h), stage_point(x5, c[5], h),
                  stage_point(x6, c[6], h), target, load_force, pvec)
        x0 = rk4_update(x0, a[0], b[0], c[0], d[0], sixth)
        x1 = rk4_update(x1, a[1], b[1], c[1], d[1], sixth)
        x2 = rk4_update(x2, a[2], b[2], c[2], d[2], sixth)
        x3 = rk4_update(x3, a[3], b[3], c[3], d[3], sixth)
        x4 = rk4_update(x4, a[4], b[4], c[4], d[4], sixth)
        x5 = rk4_update(x5, a[5], b[5], c[5], d[5], sixth)
        x6 = rk4_update(x6, a[6], b[6], c[6], d[6], sixth)
    if pvec[P_VALVE_MODE] == VALVE_STATIC:
        # Keeps the state's spool entry meaningful for diagnostics when the spool is algebraic.
        x5 = target
        x6 = 0.0
    state[0] = x0
    state[1] = x1
    state[2] = x2
    state[3] = x3
    state[4] = x4
    state[5] = x5
    state[6] = x6


@njit(**_JIT)
def advance_batch(states, pvecs, command_voltages, load_forces, control_period, n_substeps):
    """Advance B independent plants over one control period in place (row i = plant i).

    Parameters
    ----------
    states : ndarray, shape (B, N_STATES)
        States, overwritten.
    pvecs : ndarray, shape (B, N_PARAMS)
        One parameter vector per plant.
    command_voltages, load_forces : ndarray, shape (B,)
        Held command (V) and load (N) per plant.
    control_period : float
        Period, s.
    n_substeps : int
        Integration steps per period.
    """
    for i in range(states.shape[0]):
        advance(states[i], pvecs[i], command_voltages[i], load_forces[i], control_period,
                n_substeps)


@njit(**_JIT)
def outputs(state, pvec, command_voltage, load_force, out):
    """Fill ``out`` (``N_OUTPUTS``) with the algebraic outputs at ``state``.

    ``INTERNAL_LEAKAGE_FLOW`` is the total supply flow ``Q_S = Q_1S + Q_2S`` (eq 20); with the
    ports blocked and the pressures settled it equals eq 27. ``RETURN_FLOW`` is ``Q_R``.
    ``ACCELERATION`` is ``dv/dt`` for the given command and load.

    Parameters
    ----------
    state : ndarray
        State vector (``N_STATES``).
    pvec : ndarray
        Parameter vector.
    command_voltage : float
        Valve command, V.
    load_force : float
        External load, N (positive opposes extension).
    out : ndarray
        Output vector (``N_OUTPUTS``), overwritten; units per entry: Pa, N, N, m^3/s (four
        flows and the cross-port leakage), N, m/s^2, m (see ``OUTPUT_NAMES``).
    """
    target = spool_target(command_voltage, pvec)
    spool = target if pvec[P_VALVE_MODE] == VALVE_STATIC else state[SPOOL_POSITION]
    position = state[POSITION]
    velocity = state[VELOCITY]
    p1 = state[CHAMBER1_PRESSURE]
    p2 = state[CHAMBER2_PRESSURE]
    z = state[BRISTLE_DEFLECTION]
    q1s, q1r, q2s, q2r = orifice_flows(p1, p2, spool, pvec)
    d = rates(position, velocity, p1, p2, z, state[SPOOL_POSITION], state[SPOOL_VELOCITY], target,
              load_force, pvec)
    out[LOAD_PRESSURE] = p1 - p2
    out[HYDRAULIC_FORCE] = pvec[P_PISTON_AREA] * (p1 - p2)
    out[FRICTION_FORCE] = friction_force(z, velocity, d[BRISTLE_DEFLECTION], pvec)
    out[PORT1_FLOW] = q1s - q1r
    out[PORT2_FLOW] = q2r - q2s
    out[INTERNAL_LEAKAGE_FLOW] = q1s + q2s
    out[RETURN_FLOW] = q1r + q2r
    out[CROSS_PORT_LEAKAGE_FLOW] = pvec[P_CROSS_PORT_LEAKAGE] * (p1 - p2)
    out[END_STOP_FORCE] = end_stop_force(position, velocity, pvec)
    out[ACCELERATION] = d[VELOCITY]
    out[EFFECTIVE_SPOOL_POSITION] = spool
