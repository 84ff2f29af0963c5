"""Fuzzy PI control law: equations, no derivative kick, saturation / anti-windup, reset, batch."""
import dataclasses

import numpy as np
import pytest
from numba import njit

from ehas_fuzzy_controller import control_law as cl
from ehas_fuzzy_controller import fis
from ehas_fuzzy_controller.errors import FuzzyControllerError

GAINS = cl.FuzzyPIGains(error_gain=40.0, error_rate_gain=0.5, output_gain=0.02)


def fis_value(e, de):
    return fis.evaluate_reference(e, de, fis.LITERAL_RULES)


def test_gain_defaults_and_units():
    assert GAINS.output_limit == 10.0 and GAINS.control_period == 1e-3
    assert isinstance(cl.FuzzyPIGains(1, 0, 2).error_gain, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        GAINS.error_gain = 1.0


def test_step_follows_the_incremental_law_with_error_rate_per_second():
    controller = cl.FuzzyPIController(GAINS)
    period = GAINS.control_period
    errors = [0.004, 0.006, 0.0055, -0.002]
    reference = 0.1
    command = 0.0
    previous = errors[0]
    for e in errors:
        dU = fis_value(GAINS.error_gain * e, GAINS.error_rate_gain * (e - previous) / period)
        command = float(np.clip(command + GAINS.output_gain * dU, -10.0, 10.0))
        assert controller.step(reference, reference - e) == pytest.approx(command, abs=1e-14)
        previous = e
    assert controller.command == pytest.approx(command, abs=1e-14)


def test_first_step_after_reset_has_no_derivative_kick():
    controller = cl.FuzzyPIController(GAINS)
    for _ in range(3):
        controller.step(0.0, 0.01)
    controller.reset()
    assert controller.command == 0.0
    first = controller.step(0.05, 0.0)
    assert first == pytest.approx(GAINS.output_gain * fis_value(GAINS.error_gain * 0.05, 0.0),
                                  abs=1e-15)
    fresh = cl.FuzzyPIController(GAINS)
    assert fresh.step(0.05, 0.0) == first


def test_reset_to_a_held_command_and_its_limit():
    controller = cl.FuzzyPIController(GAINS)
    controller.reset(command=3.0)
    assert controller.step(0.0, 0.0) == 3.0  # zero error, zero rate: dU = 0
    with pytest.raises(FuzzyControllerError, match='output_limit = 10 V'):
        controller.reset(command=10.5)
    with pytest.raises(FuzzyControllerError, match='reset command'):
        controller.reset(command=np.nan)


def test_saturation_and_no_windup():
    gains = cl.FuzzyPIGains(error_gain=100.0, error_rate_gain=0.1, output_gain=0.5,
                            output_limit=2.0)
    controller = cl.FuzzyPIController(gains)
    # A large constant error for 2000 periods: an unclipped integrator would reach ~900 V.
    commands = [controller.step(0.1, 0.0) for _ in range(2000)]
    assert max(commands) == 2.0 and commands[-1] == 2.0
    assert np.all(np.diff(commands) >= 0.0)
    # The error changes sign: the command leaves the limit on that very step.
    after = controller.step(0.1, 0.1005)
    assert after < 2.0
    increment = gains.output_gain * fis_value(gains.error_gain * -0.0005,
                                              gains.error_rate_gain * -0.1005 / 1e-3)
    assert after == pytest.approx(2.0 + increment, abs=1e-14)
    # Symmetric at the lower limit.
    for _ in range(2000):
        controller.step(-0.1, 0.0)
    assert controller.command == -2.0
    assert controller.step(0.1, 0.0999) > -2.0


def test_set_gains_acts_from_the_next_step_and_keeps_the_state():
    controller = cl.FuzzyPIController(GAINS)
    controller.step(0.01, 0.0)
    held = controller.command
    new_gains = dataclasses.replace(GAINS, output_gain=0.2)
    controller.set_gains(new_gains)
    assert controller.gains is new_gains and controller.command == held
    # Same error as before: de = 0, so the increment is KU_new * FIS(KI e, 0).
    expected = held + 0.2 * fis_value(GAINS.error_gain * 0.01, 0.0)
    assert controller.step(0.01, 0.0) == pytest.approx(expected, abs=1e-15)
    with pytest.raises(FuzzyControllerError, match='expected a FuzzyPIGains'):
        controller.set_gains({'error_gain': 1.0})


def random_gains(rng, count):
    return [cl.FuzzyPIGains(error_gain=rng.uniform(1.0, 200.0),
                            error_rate_gain=rng.uniform(0.0, 2.0),
                            output_gain=rng.uniform(1e-3, 0.5),
                            output_limit=rng.uniform(1.0, 10.0),
                            control_period=rng.choice([5e-4, 1e-3, 2e-3]))
            for _ in range(count)]


def test_batch_equals_controllers_one_at_a_time():
    rng = np.random.default_rng(25)
    gains = random_gains(rng, 25)
    batch = cl.FuzzyPIBatch(gains, fis.ODD_SYMMETRIC_RULES)
    singles = [cl.FuzzyPIController(g, fis.ODD_SYMMETRIC_RULES) for g in gains]
    reference = 0.15 + 0.1 * np.sin(np.arange(300) * 0.02)
    positions = reference[:, None] + rng.normal(0.0, 0.02, (300, 25))
    for k in range(300):
        commands = batch.step(reference[k], positions[k])
        expected = [c.step(reference[k], positions[k, b]) for b, c in enumerate(singles)]
        assert np.array_equal(commands, expected)
    batch.reset(commands=np.linspace(-1.0, 1.0, 25))
    for c, u0 in zip(singles, np.linspace(-1.0, 1.0, 25)):
        c.reset(command=u0)
    assert np.array_equal(batch.step(0.2, positions[0]),
                          [c.step(0.2, positions[0, b]) for b, c in enumerate(singles)])
    swapped = gains[::-1]
    batch.set_gains(swapped)
    for c, g in zip(singles, swapped):
        c.set_gains(g)
    assert np.array_equal(batch.step(0.2, positions[1]),
                          [c.step(0.2, positions[1, b]) for b, c in enumerate(singles)])
    assert batch.size == 25 and batch.gains == tuple(swapped)


def test_batch_rejects_bad_arguments():
    with pytest.raises(FuzzyControllerError, match='empty'):
        cl.FuzzyPIBatch([])
    batch = cl.FuzzyPIBatch([GAINS, GAINS])
    with pytest.raises(FuzzyControllerError, match='3 entries'):
        batch.set_gains([GAINS] * 3)
    with pytest.raises(FuzzyControllerError, match=r'gains\[1\]'):
        cl.FuzzyPIBatch([GAINS, 1.0])
    with pytest.raises(FuzzyControllerError, match=r'commands\[1\]'):
        batch.reset(commands=[0.0, 11.0])
    with pytest.raises(FuzzyControllerError, match='step position'):
        batch.step(0.1, [0.0, np.inf])


@njit(cache=False)
def _numba_caller_loop(errors, rules, out):
    # A caller inside numba, as the batch episode is.
    command = 0.0
    previous = errors[0]
    for k in range(errors.shape[0]):
        command = cl.fuzzy_pi_step(errors[k], previous, command, 40.0, 0.5, 0.02, 10.0, 1e-3,
                                   rules)
        previous = errors[k]
        out[k] = command


def test_kernel_is_callable_from_numba_and_matches_the_wrapper():
    errors = 0.01 * np.cos(np.arange(500) * 0.01)
    out = np.empty(500)
    _numba_caller_loop(errors, fis.validate_rules(fis.LITERAL_RULES), out)
    controller = cl.FuzzyPIController(GAINS)
    assert np.array_equal(out, [controller.step(e, 0.0) for e in errors])


def test_kernel_propagates_nan_instead_of_a_limit():
    rules = fis.validate_rules(fis.LITERAL_RULES)
    assert np.isnan(cl.fuzzy_pi_step(np.nan, 0.0, 1.0, 40.0, 0.5, 0.02, 10.0, 1e-3, rules))


@pytest.mark.parametrize('reference, position', [(np.nan, 0.0), (0.0, np.inf), ('a', 0.0),
                                                 (True, 0.0)])
def test_step_rejects_non_finite_measurements(reference, position):
    with pytest.raises(FuzzyControllerError, match='step (reference|position)'):
        cl.FuzzyPIController(GAINS).step(reference, position)


@pytest.mark.parametrize('field, value', [
    ('error_gain', 0.0), ('error_gain', -1.0), ('error_gain', np.nan), ('error_gain', '3'),
    ('error_rate_gain', -0.1), ('error_rate_gain', np.inf),
    ('output_gain', 0.0), ('output_gain', True),
    ('output_limit', 0.0), ('output_limit', -10.0),
    ('control_period', 0.0), ('control_period', 2.0), ('control_period', None),
])
def test_bad_gains_raise_naming_the_setting(field, value):
    arguments = dict(error_gain=1.0, error_rate_gain=1.0, output_gain=1.0)
    arguments[field] = value
    with pytest.raises(FuzzyControllerError, match=f'FuzzyPIGains.{field}: value'):
        cl.FuzzyPIGains(**arguments)


def test_controller_rejects_bad_rule_table():
    with pytest.raises(FuzzyControllerError, match='rules'):
        cl.FuzzyPIController(GAINS, rules=np.zeros((3, 3), dtype=np.int64))


def test_equivalent_pi_gains_from_the_origin_slope():
    # Near the origin dU = 25.5 h / (16.68 + 48 |h|) on the 101-point grid: slope 25.5 / 16.68.
    slope = 25.5 / 16.68
    error_slope, error_rate_slope = cl.surface_slopes_at_origin(fis.LITERAL_RULES)
    assert error_slope == pytest.approx(slope, rel=1e-8)
    assert error_rate_slope == pytest.approx(slope, rel=1e-8)
    equivalent = cl.equivalent_pi_gains(GAINS)
    assert equivalent.proportional_gain == pytest.approx(0.02 * slope * 0.5 / 1e-3, rel=1e-8)
    assert equivalent.integral_gain == pytest.approx(0.02 * slope * 40.0 / 1e-3, rel=1e-8)
    # Small signals with the error shrinking (E and dE of opposite signs): exactly that PI.
    controller = cl.FuzzyPIController(GAINS)
    e0, e1 = 1.5e-7, 1e-7
    u0 = controller.step(e0, 0.0)
    u1 = controller.step(e1, 0.0)
    linear = equivalent.proportional_gain * (e1 - e0) + equivalent.integral_gain * 1e-3 * e1
    assert u1 - u0 == pytest.approx(linear, rel=1e-4)
    # Error growing (same signs): rule (PS, PS) -> PS makes dU = slope * max(E, dE), so only the
    # larger of the two PI terms acts, not their sum.
    # Choose the growth that makes both terms equal: Kp (e2 - e1) = Ki T e2.
    ratio = equivalent.integral_gain * 1e-3 / equivalent.proportional_gain
    e2 = e1 / (1.0 - ratio)
    u2 = controller.step(e2, 0.0)
    proportional = equivalent.proportional_gain * (e2 - e1)
    integral = equivalent.integral_gain * 1e-3 * e2
    assert u2 - u1 == pytest.approx(max(proportional, integral), rel=1e-4)
    assert u2 - u1 < 0.6 * (proportional + integral)
    with pytest.raises(FuzzyControllerError, match='step'):
        cl.surface_slopes_at_origin(step=0.5)
