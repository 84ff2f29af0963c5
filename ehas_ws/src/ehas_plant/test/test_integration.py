"""Fixed-step RK4 against Radau, batch against one at a time, and the Plant wrappers."""
import math
import re
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from numba import njit, prange

from ehas_plant import lanes, model
from ehas_plant.errors import PlantError
from ehas_plant.parameters import PlantParameters
from ehas_plant.plant import Plant, PlantBatch

# The Radau reference solution (the oracle, also behind the convergence table) sits beside the
# tests; pytest's importlib mode does not put this folder on the path.
sys.path.insert(0, str(Path(__file__).resolve().parent))
import radau_reference

# Stated accuracy of the default step (docs/model.md, convergence table): on this 1 s closed-loop
# episode the measured figures are ITAE rel. error <= 1e-7 and max position error <= 2e-8 m.
ITAE_TOLERANCE = 1e-6
POSITION_TOLERANCE = 1e-7


@pytest.mark.parametrize('leakage_opening', [8e-5, 235e-5])
def test_default_step_matches_radau_on_a_closed_loop_episode(leakage_opening):
    t, reference, load = radau_reference.tracking_scenario(1.0)
    pvec = PlantParameters(leakage_opening=leakage_opening).to_vector()
    start = model.initial_state(pvec, reference[0] - 2e-3)
    gain = radau_reference.TRACKING_GAIN
    exact = radau_reference.closed_loop_reference(start, pvec, reference, load, gain, rtol=1e-9)
    approx = radau_reference.closed_loop_rk4(start.copy(), pvec, reference, load, gain,
                                             radau_reference.CONTROL_PERIOD,
                                             model.DEFAULT_SUBSTEPS)
    exact_itae = radau_reference.itae(t, reference, exact)
    assert exact_itae > 1e-6
    assert abs(radau_reference.itae(t, reference, approx) - exact_itae) <= \
        ITAE_TOLERANCE * exact_itae
    assert np.max(np.abs(approx - exact)) <= POSITION_TOLERANCE


def test_derivative_for_solve_ivp_is_the_rates_kernel():
    pvec = PlantParameters(valve_dynamics='second_order').to_vector()
    state = np.array([0.12, 0.03, 4.1e6, 2.9e6, 1e-5, 2e-5, 1e-3])
    expected = model.rates(*state, model.spool_target(3.0, pvec), 120.0, pvec)
    np.testing.assert_array_equal(model.derivative(0.0, state, pvec, 3.0, 120.0), expected)


BATCH_PARAMS = [PlantParameters(),
                PlantParameters(leakage_opening=235e-5),
                PlantParameters(leakage_opening=1e-3, valve_dynamics='first_order', mass=40.0),
                PlantParameters(valve_dynamics='second_order', static_friction=500.0)]


def _profiles(steps):
    t = np.arange(steps) * 1e-3
    commands = np.stack([9.0 * np.sin(2.0 * np.pi * f * t) for f in (0.7, 1.1, 2.3, 4.0)])
    loads = np.stack([a * np.cos(2.0 * np.pi * 0.5 * t) for a in (0.0, 500.0, -300.0, 200.0)])
    return commands, loads


def test_batch_equals_one_at_a_time_bit_for_bit():
    commands, loads = _profiles(400)
    batch = PlantBatch(BATCH_PARAMS)
    batch.reset([0.1, 0.15, 0.2, 0.29])
    singles = [Plant(p) for p in BATCH_PARAMS]
    for plant, position in zip(singles, [0.1, 0.15, 0.2, 0.29]):
        plant.reset(position)
    for k in range(commands.shape[1]):
        states = batch.step(commands[:, k], loads[:, k])
        for i, plant in enumerate(singles):
            plant.step(commands[i, k], loads[i, k])
            np.testing.assert_array_equal(states[i], plant.state)
    assert batch.time == singles[0].time == pytest.approx(0.4, abs=1e-15)


@njit(parallel=True, cache=True)
def _parallel_episode(states, pvecs, commands, loads):
    # The tuner's pattern: advance called per particle inside prange.
    for i in prange(states.shape[0]):
        for k in range(commands.shape[1]):
            model.advance(states[i], pvecs[i], commands[i, k], loads[i, k], 1e-3,
                          model.DEFAULT_SUBSTEPS)


def test_advance_inside_prange_equals_the_batch_kernel():
    commands, loads = _profiles(300)
    pvecs = np.stack([p.to_vector() for p in BATCH_PARAMS])
    start = np.stack([model.initial_state(p, 0.15) for p in pvecs])
    parallel = start.copy()
    _parallel_episode(parallel, pvecs, commands, loads)
    serial = start.copy()
    for k in range(commands.shape[1]):
        model.advance_batch(serial, pvecs, commands[:, k].copy(), loads[:, k].copy(), 1e-3,
                            model.DEFAULT_SUBSTEPS)
    np.testing.assert_array_equal(parallel, serial)



@pytest.mark.parametrize('changes', [
    {}, {'leakage_opening': 235e-5}, {'valve_dynamics': 'first_order'},
    {'valve_dynamics': 'second_order'}, {'integrator': 'euler'}])
@pytest.mark.parametrize('n_lanes', [1, 4, 7, lanes.LANES])
def test_each_lane_equals_advance_switching_bit_for_bit(changes, n_lanes):
    # 7 lanes: one vectorised iteration and three lanes in the scalar remainder loop.
    pvec = PlantParameters(**changes).to_vector()
    rng = np.random.default_rng(n_lanes)
    scalar = np.stack([model.initial_state(pvec, x) for x in rng.uniform(0.05, 0.25, n_lanes)])
    states = np.zeros(model.N_STATES * lanes.LANES)
    states.reshape(model.N_STATES, lanes.LANES)[:, :n_lanes] = scalar.T
    stages = tuple(np.empty(model.N_STATES * lanes.LANES) for _ in range(3))
    first_commands, commands = np.zeros(lanes.LANES), np.zeros(lanes.LANES)
    first_targets, targets = np.zeros(lanes.LANES), np.zeros(lanes.LANES)
    for k in range(300):
        # Full-scale commands that change every period, a switch after 3 of 4 substeps, and a
        # load step, so the end stops, both spool directions and the laminar roots all occur.
        first_commands[:] = commands
        commands[:n_lanes] = rng.uniform(-12.0, 12.0, n_lanes)
        load = 500.0 if k > 150 else -200.0
        for lane in range(n_lanes):
            first_targets[lane] = model.spool_target(first_commands[lane], pvec)
            targets[lane] = model.spool_target(commands[lane], pvec)
            model.advance_switching(scalar[lane], pvec, first_commands[lane], 3, commands[lane],
                                    load, 1e-3, model.DEFAULT_SUBSTEPS)
        lanes.advance_lanes(states, n_lanes, pvec, first_targets, 3, targets, load, 1e-3,
                            model.DEFAULT_SUBSTEPS, stages)
        np.testing.assert_array_equal(
            states.reshape(model.N_STATES, lanes.LANES)[:, :n_lanes], scalar.T)


def test_lane_loops_are_vectorised_without_libm_calls():
    # A libm exp (or SVML's, which only the vector loop would call) in the lane loops would
    # keep them scalar or make the batch differ from run_episode and the graph; 256-bit
    # vsqrtpd shows that the lane loops were vectorised (on a CPU with AVX2).
    assert not numba.config.USING_SVML
    cpuinfo = Path('/proc/cpuinfo')
    if not cpuinfo.exists() or ' avx2' not in cpuinfo.read_text():
        pytest.skip('no AVX2 on this CPU (or not Linux)')
    # A fresh compilation: a kernel loaded from numba's cache has no assembly to inspect.
    advance_lanes = njit(error_model='numpy')(lanes.advance_lanes.py_func)
    pvec = PlantParameters().to_vector()
    states = np.zeros(model.N_STATES * lanes.LANES)
    advance_lanes(states, 1, pvec, np.zeros(lanes.LANES), 0, np.zeros(lanes.LANES), 0.0, 1e-3, 1,
                  tuple(np.empty(model.N_STATES * lanes.LANES) for _ in range(3)))
    assembly = advance_lanes.inspect_asm(advance_lanes.signatures[0])
    # Four sqrt per rates call, four rates calls per RK4 step, all on four lanes at a time.
    assert sum('ymm' in line for line in assembly.splitlines() if 'vsqrtpd' in line) == 16
    # The address of libm's exp is what a call to it loads (``movabsq $exp, %r12``).
    assert re.search(r'\$exp\b', assembly) is None


def test_plant_time_state_and_outputs():
    plant = Plant()
    assert plant.state[model.POSITION] == 0.15 and plant.time == 0.0
    for _ in range(1000):
        plant.step(10.0, 0.0)
    assert plant.time == 1.0
    out = plant.outputs()
    assert list(out) == list(model.OUTPUT_NAMES)
    assert out['hydraulic_force'] == pytest.approx(
        plant.params.piston_area * out['load_pressure'], rel=1e-15)
    # Settled chamber pressures: the port flow feeds the piston and the cross-port leakage.
    assert out['port1_flow'] == pytest.approx(
        plant.params.piston_area * plant.state[model.VELOCITY] + out['cross_port_leakage_flow'],
        rel=1e-6)
    assert 0.0 < out['internal_leakage_flow'] == pytest.approx(out['return_flow'], rel=1e-6)


def test_run_time_parameter_change_and_read_only_fields():
    plant = Plant()
    plant.params = plant.params.replace(supply_pressure=1e7, leakage_opening=235e-5)
    assert plant.pvec[model.P_SUPPLY_PRESSURE] == 1e7
    with pytest.raises(PlantError, match='stroke is read-only'):
        plant.params = plant.params.replace(stroke=0.5)
    with pytest.raises(PlantError, match='valve_dynamics is read-only'):
        plant.params = plant.params.replace(valve_dynamics='first_order')


@pytest.mark.parametrize('call, fragment', [
    (lambda: Plant().step(math.nan, 0.0), 'command_voltage = nan'),
    (lambda: Plant().step(1.0, math.inf), 'load_force = inf'),
    (lambda: Plant().reset(0.31), r'position = 0.31 m is outside the stroke \[0, 0.3\]'),
    (lambda: Plant(control_period=0.0), 'control_period = 0.0'),
    (lambda: Plant(n_substeps=0), 'n_substeps = 0'),
    (lambda: Plant(n_substeps=2.5), 'n_substeps = 2.5'),
    (lambda: Plant(params={'mass': 1.0}), 'must be a PlantParameters'),
    (lambda: setattr(Plant(), 'state', np.zeros(3)), 'must be 7 finite values'),
    (lambda: PlantBatch([]), 'non-empty sequence'),
    (lambda: PlantBatch([PlantParameters()]).step([math.nan]), 'must be finite'),
])
def test_bad_input_raises_plant_error(call, fragment):
    with pytest.raises(PlantError, match=fragment):
        call()


def test_divergence_is_reported():
    # One RK4 step per 1 ms is beyond the stability limit at the end stop with a very leaky valve.
    plant = Plant(PlantParameters(leakage_opening=0.01, dead_volume=1e-5), n_substeps=1)
    plant.reset(0.3)
    with pytest.raises(PlantError, match='diverged'):
        for _ in range(2000):
            plant.step(10.0, 0.0)
