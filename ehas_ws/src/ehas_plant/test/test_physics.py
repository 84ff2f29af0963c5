"""Plant physics against closed forms: blocked-port leakage (eq 27), LuGre steady state (eqs
16-18), eq 7 limit, null equilibrium, mirror symmetry, static load, end stops, valve dynamics."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ehas_plant import model
from ehas_plant.parameters import PlantParameters
from ehas_plant.plant import Plant

LEAKAGE_OPENINGS = (8e-5, 235e-5)
COMMANDS = (-10.0, -7.5, -2.0, -0.3, 0.0, 0.3, 2.0, 7.5, 10.0)


def eq27_internal_leakage(params, spool_position):
    """Q_S = 2 K (P_S - P_R)^(1/2) (X0 + |X_v|) (1 + f)^(-1/2), f from eq 28."""
    x0, kf = params.leakage_opening, params.leakage_coefficient
    ratio = abs(spool_position) / x0
    f = (1.0 + ratio) ** 2 * (1.0 + kf * ratio) ** 2
    return (2.0 * params.orifice_gain * math.sqrt(params.supply_pressure - params.return_pressure)
            * (x0 + abs(spool_position)) / math.sqrt(1.0 + f))


@pytest.mark.parametrize('leakage_opening', LEAKAGE_OPENINGS)
@pytest.mark.parametrize('command', COMMANDS)
def test_blocked_piston_steady_supply_flow_equals_eq27(leakage_opening, command):
    params = PlantParameters(leakage_opening=leakage_opening, total_leakage_coefficient=0.0)
    pvec = params.to_vector()
    target = model.spool_target(command, pvec)
    position = 0.1

    def chamber_rate(pressure, index):
        # Piston held (v = 0): each chamber pressure settles where its port flow vanishes.
        p1, p2 = (pressure, 0.0) if index == 2 else (0.0, pressure)
        return model.rates(position, 0.0, p1, p2, 0.0, 0.0, 0.0, target, 0.0, pvec)[index]

    low, high = params.return_pressure, params.supply_pressure
    steady = [brentq(chamber_rate, low, high, args=(i,), xtol=1e-12, rtol=1e-15, maxiter=500)
              for i in (model.CHAMBER1_PRESSURE, model.CHAMBER2_PRESSURE)]
    state = model.initial_state(pvec, position)
    state[model.CHAMBER1_PRESSURE], state[model.CHAMBER2_PRESSURE] = steady
    out = np.empty(model.N_OUTPUTS)
    model.outputs(state, pvec, command, 0.0, out)
    assert abs(out[model.PORT1_FLOW]) < 1e-15 and abs(out[model.PORT2_FLOW]) < 1e-15
    expected = eq27_internal_leakage(params, target)
    assert out[model.INTERNAL_LEAKAGE_FLOW] == pytest.approx(expected, rel=1e-9)
    # Blocked ports: everything drawn from supply leaks to return.
    assert out[model.RETURN_FLOW] == pytest.approx(expected, rel=1e-9)


def test_blocked_piston_pressures_settle_dynamically_to_the_eq27_state():
    params = PlantParameters(total_leakage_coefficient=0.0)
    pvec = params.to_vector()
    command = 5.0
    target = model.spool_target(command, pvec)

    def pressures(t, y):
        d = model.rates(0.1, 0.0, y[0], y[1], 0.0, 0.0, 0.0, target, 0.0, pvec)
        return [d[model.CHAMBER1_PRESSURE], d[model.CHAMBER2_PRESSURE]]

    null = 0.5 * params.supply_pressure
    solution = solve_ivp(pressures, (0.0, 5.0), [null, null], method='Radau', rtol=1e-12,
                         atol=1e-6)
    state = model.initial_state(pvec, 0.1)
    state[model.CHAMBER1_PRESSURE], state[model.CHAMBER2_PRESSURE] = solution.y[:, -1]
    out = np.empty(model.N_OUTPUTS)
    model.outputs(state, pvec, command, 0.0, out)
    assert out[model.INTERNAL_LEAKAGE_FLOW] == pytest.approx(
        eq27_internal_leakage(params, target), rel=1e-9)


@pytest.mark.parametrize('velocity', [-0.2, -0.05, -0.01, -1e-3, 1e-3, 0.01, 0.05, 0.2])
def test_lugre_at_constant_velocity_settles_on_the_stribeck_curve(velocity):
    params = PlantParameters()
    pvec = params.to_vector()
    solution = solve_ivp(lambda t, z: [model.bristle_rate(z[0], velocity, pvec)], (0.0, 20.0),
                         [0.0], method='DOP853', rtol=1e-13, atol=1e-18)
    z = solution.y[0, -1]
    force = model.friction_force(z, velocity, model.bristle_rate(z, velocity, pvec), pvec)
    stribeck = (params.coulomb_friction + (params.static_friction - params.coulomb_friction)
                * math.exp(-(velocity / params.stribeck_velocity) ** 2))
    expected = math.copysign(stribeck, velocity) + params.viscous_friction * velocity
    assert force == pytest.approx(expected, rel=1e-9)


def test_eq7_is_the_limit_of_vanishing_leakage_opening():
    # Friction off and X0 -> 0: the steady velocity is eq 7's load flow over A_p.
    load = 400.0
    params = PlantParameters(leakage_opening=1e-12, bristle_stiffness=0.0, bristle_damping=0.0,
                             viscous_friction=0.0, total_leakage_coefficient=0.0)
    plant = Plant(params)
    plant.reset(0.05)
    for _ in range(1800):
        plant.step(6.0, load)
    spool = params.valve_gain * 6.0
    load_pressure = load / params.piston_area
    eq7_flow = (params.discharge_coefficient * params.area_gradient * spool
                * math.sqrt((params.supply_pressure - load_pressure) / params.fluid_density))
    assert plant.outputs()['load_pressure'] == pytest.approx(load_pressure, rel=1e-6)
    assert plant.state[model.VELOCITY] == pytest.approx(eq7_flow / params.piston_area, rel=1e-6)


@pytest.mark.parametrize('leakage_opening', LEAKAGE_OPENINGS)
@pytest.mark.parametrize('valve_dynamics', ['static', 'first_order', 'second_order'])
@pytest.mark.parametrize('position', [0.0, 0.1, 0.3])
def test_zero_command_zero_load_null_equilibrium_stays_put(leakage_opening, valve_dynamics,
                                                           position):
    plant = Plant(PlantParameters(leakage_opening=leakage_opening, valve_dynamics=valve_dynamics))
    start = plant.reset(position)
    for _ in range(500):
        plant.step(0.0, 0.0)
    np.testing.assert_array_equal(plant.state, start)


@pytest.mark.parametrize('leakage_opening', LEAKAGE_OPENINGS)
@pytest.mark.parametrize('valve_dynamics', ['static', 'second_order'])
def test_mirrored_command_gives_mirrored_motion(leakage_opening, valve_dynamics):
    params = PlantParameters(leakage_opening=leakage_opening, valve_dynamics=valve_dynamics)
    forward, backward = Plant(params), Plant(params)
    forward.reset(0.15)
    backward.reset(0.15)
    t = np.arange(800) * 1e-3
    commands = (4.0 + 5.0 * np.sin(2.0 * np.pi * 1.5 * t)
                + 3.0 * np.sign(np.sin(2.0 * np.pi * 9.0 * t)))
    for command in commands:
        a = forward.step(command, 0.0)
        b = backward.step(-command, 0.0)
    assert abs(a[model.POSITION] - 0.15) > 5e-3
    assert a[model.POSITION] - 0.15 == pytest.approx(0.15 - b[model.POSITION], abs=1e-12)
    assert a[model.VELOCITY] == pytest.approx(-b[model.VELOCITY], abs=1e-10)
    assert a[model.CHAMBER1_PRESSURE] == pytest.approx(b[model.CHAMBER2_PRESSURE], rel=1e-9)
    assert a[model.CHAMBER2_PRESSURE] == pytest.approx(b[model.CHAMBER1_PRESSURE], rel=1e-9)
    assert a[model.BRISTLE_DEFLECTION] == pytest.approx(-b[model.BRISTLE_DEFLECTION], abs=1e-13)
    assert a[model.SPOOL_POSITION] == pytest.approx(-b[model.SPOOL_POSITION], abs=1e-15)


@pytest.mark.parametrize('leakage_opening', LEAKAGE_OPENINGS)
@pytest.mark.parametrize('load', [-500.0, 300.0, 500.0])
def test_static_load_is_held_with_pressure_difference_load_over_area(leakage_opening, load):
    # Friction off so the rest state carries no bristle force; a position loop holds the rod.
    params = PlantParameters(leakage_opening=leakage_opening, bristle_stiffness=0.0,
                             bristle_damping=0.0, viscous_friction=0.0)
    plant = Plant(params)
    plant.reset(0.15)
    for _ in range(3000):
        plant.step(2000.0 * (0.15 - plant.state[model.POSITION]), load)
    state = plant.state
    assert abs(state[model.VELOCITY]) < 1e-9
    assert abs(state[model.POSITION] - 0.15) < 5e-3
    assert plant.outputs()['load_pressure'] == pytest.approx(load / params.piston_area, rel=1e-7)


# Stated end-stop tolerance: the stop may yield by at most 10 % more than the largest hydraulic
# force over its stiffness, A_p (P_S - P_R) / k_stop (0.21 mm with the defaults).
def _stop_tolerance(params):
    return 1.1 * params.piston_area * (params.supply_pressure - params.return_pressure) / (
        params.end_stop_stiffness)


@pytest.mark.parametrize('leakage_opening', LEAKAGE_OPENINGS)
@pytest.mark.parametrize('command, start', [(10.0, 0.29), (-10.0, 0.01)])
def test_end_stop_impact_stays_within_tolerance(leakage_opening, command, start):
    params = PlantParameters(leakage_opening=leakage_opening)
    plant = Plant(params)
    plant.reset(start)
    positions = [plant.step(command, 0.0)[model.POSITION] for _ in range(600)]
    penetration = max(max(positions) - params.stroke, -min(positions))
    assert 0.0 < penetration <= _stop_tolerance(params)
    assert abs(plant.state[model.VELOCITY]) < 1e-6


@pytest.mark.parametrize('leakage_opening', LEAKAGE_OPENINGS)
def test_end_stop_contact_never_gains_energy(leakage_opening):
    # Work done by the stop on the piston never exceeds minus its stored spring energy, i.e. the
    # contact's dissipation stays non-negative (checked on a fine grid through the impact).
    params = PlantParameters(leakage_opening=leakage_opening)
    plant = Plant(params, control_period=1e-5, n_substeps=1)
    plant.reset(0.299)
    stiffness = params.end_stop_stiffness
    work, dissipation, deepest = 0.0, [], 0.0
    previous = plant.outputs(10.0, 0.0)['end_stop_force'] * plant.state[model.VELOCITY]
    for _ in range(10000):
        state = plant.step(10.0, 0.0)
        power = plant.outputs()['end_stop_force'] * state[model.VELOCITY]
        work += 0.5 * (power + previous) * plant.control_period
        previous = power
        penetration = max(0.0, state[model.POSITION] - params.stroke)
        deepest = max(deepest, penetration)
        dissipation.append(-work - 0.5 * stiffness * penetration ** 2)
    dissipation = np.array(dissipation)
    assert deepest > 1e-6
    stored = 0.5 * stiffness * _stop_tolerance(params) ** 2
    assert dissipation.min() >= -1e-6 * stored
    assert np.all(np.diff(dissipation) >= -1e-6 * stored)


def test_rebound_from_the_stop_is_slower_than_the_impact():
    # Coasting into the stop with the valve centred: the rod bounces back slower than it came.
    params = PlantParameters(bristle_stiffness=0.0, bristle_damping=0.0, viscous_friction=0.0,
                             end_stop_damping=0.0)
    plant = Plant(params, control_period=1e-5, n_substeps=1)
    state = plant.reset(0.3)
    impact_velocity = 0.05
    state[model.VELOCITY] = impact_velocity
    plant.state = state
    trajectory = np.array([plant.step(0.0, 0.0) for _ in range(2000)])
    assert trajectory[:, model.POSITION].max() > 0.3
    assert trajectory[:, model.VELOCITY].min() > -impact_velocity


@pytest.mark.parametrize('command', [-6.0, 4.0])
def test_first_order_spool_follows_eq9(command):
    params = PlantParameters(valve_dynamics='first_order')
    plant = Plant(params)
    for k in range(1, 11):
        spool = plant.step(command, 0.0)[model.SPOOL_POSITION]
        expected = params.valve_gain * command * (
            1.0 - math.exp(-k * 1e-3 / params.valve_time_constant))
        assert spool == pytest.approx(expected, rel=1e-5)


def test_second_order_spool_follows_eq10():
    params = PlantParameters(valve_dynamics='second_order')
    plant = Plant(params)
    omega, zeta = params.valve_natural_frequency, params.valve_damping_ratio
    damped = omega * math.sqrt(1.0 - zeta ** 2)
    for k in range(1, 11):
        spool = plant.step(5.0, 0.0)[model.SPOOL_POSITION]
        t = k * 1e-3
        unit_step = 1.0 - math.exp(-zeta * omega * t) * (
            math.cos(damped * t) + zeta * omega / damped * math.sin(damped * t))
        assert spool == pytest.approx(params.valve_gain * 5.0 * unit_step, rel=1e-5)


def test_command_saturates_at_max_command_voltage():
    a, b = Plant(), Plant()
    for _ in range(50):
        a.step(10.0, 0.0)
        b.step(25.0, 0.0)
    np.testing.assert_array_equal(a.state, b.state)


def test_laminar_transition_is_odd_c1_and_exact_beyond_the_transition():
    params = PlantParameters()
    pvec = params.to_vector()
    transition = params.laminar_transition_pressure
    for drop in (transition, 2.0 * transition, 3.5e6, 7e6):
        assert model.orifice_root(drop, pvec) == math.sqrt(drop)
        assert model.orifice_root(-drop, pvec) == -math.sqrt(drop)
    for drop in (0.0, 1.0, 0.3 * transition, 0.999 * transition):
        assert model.orifice_root(-drop, pvec) == -model.orifice_root(drop, pvec)
    eps = 1e-6 * transition
    inside = model.orifice_root(transition - eps, pvec)
    assert inside == pytest.approx(math.sqrt(transition - eps), rel=1e-10)
    slope_inside = (model.orifice_root(transition - eps, pvec)
                    - model.orifice_root(transition - 2 * eps, pvec)) / eps
    assert slope_inside == pytest.approx(0.5 / math.sqrt(transition), rel=1e-5)
    slope_at_zero = (model.orifice_root(eps, pvec) - model.orifice_root(-eps, pvec)) / (2 * eps)
    assert slope_at_zero == pytest.approx(1.25 / math.sqrt(transition), rel=1e-9)
    drops = np.linspace(-2.0 * transition, 2.0 * transition, 2001)
    assert np.all(np.diff([model.orifice_root(d, pvec) for d in drops]) > 0.0)



def _position_after_step(params, n_substeps):
    plant = Plant(params, n_substeps=n_substeps)
    plant.reset(0.1)
    for _ in range(20):
        plant.step(2.0, 100.0)
    return plant.state[model.POSITION]


def test_euler_integrator_is_first_order_and_rk4_stays_the_default():
    # Open-loop valve step at X0 = 8e-5 m over 20 ms: Euler's error halves with the step; RK4 at
    # the default 0.25 ms beats Euler at 1/128 ms. Both integrate the same rates kernel.
    assert PlantParameters().integrator == 'rk4'
    assert PlantParameters(integrator='euler').to_vector()[model.P_INTEGRATOR] == (
        model.INTEGRATOR_EULER)
    reference = _position_after_step(PlantParameters(), 64)
    euler = PlantParameters(integrator='euler')
    coarse = abs(_position_after_step(euler, 64) - reference)
    fine = abs(_position_after_step(euler, 128) - reference)
    rk4 = abs(_position_after_step(PlantParameters(), model.DEFAULT_SUBSTEPS) - reference)
    assert 1.6 < coarse / fine < 2.4, (coarse, fine)
    assert rk4 < 0.1 * fine, (rk4, fine)
