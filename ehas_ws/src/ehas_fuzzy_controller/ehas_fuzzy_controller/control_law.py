"""Incremental fuzzy PI control law (paper eqs 29 and 36) around the Table 1 FIS.

Per control period T, with e_k = r_k - y_k (m)::

    de_k = (e_k - e_{k-1}) / T          error rate, m/s (e_{-1} = e_0 after a reset: no kick)
    E    = KI * e_k                     KI = error_gain, 1/m
    dE   = KP * de_k                    KP = error_rate_gain, s/m
    dU   = FIS(E, dE)                   dimensionless, inputs clipped to [-1, 1]
    u_k  = clip(u_{k-1} + KU * dU, -u_max, u_max)    KU = output_gain, V; u_max = output_limit, V

The error rate is per second, so KI and KP keep their meaning (1/KI is the error and 1/KP the
error rate that saturate the FIS inputs) when the control rate changes; only KU, the command
increment per period, scales with T. Clipping the accumulated command is conditional
integration: the command never winds up beyond the limit, so it leaves the limit on the first
step with dU of the opposite sign.
"""
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import FuzzyControllerError
from .fis import LITERAL_RULES, evaluate, evaluate_reference, validate_rules

MAX_CONTROL_PERIOD = 1.0
"""Largest accepted control period (s); a servo-valve loop slower than 1 Hz is a setting error."""


def check_number(what, value, unit, allowed='', predicate=None):
    """``value`` as float if it is a finite number (bool and strings refused) that ``predicate``
    accepts, else raise FuzzyControllerError naming ``what`` and ``allowed``.

    The package's one number check (control law, gains and the node's settings).

    Parameters
    ----------
    what : str
        Name of the quantity, for the message.
    value : object
        Value to check.
    unit : str
        SI unit of the quantity, for the message.
    allowed : str, optional
        What is allowed besides being finite, e.g. ``'> 0'``.
    predicate : callable, optional
        ``predicate(number)`` true if the number is allowed.

    Returns
    -------
    float
    """
    condition = f' {allowed}' if allowed else ''
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise FuzzyControllerError(
            f'{what}: value {value!r} is not allowed; expected a number{condition} ({unit})')
    number = float(value)
    if not (math.isfinite(number) and (predicate is None or predicate(number))):
        raise FuzzyControllerError(
            f'{what}: value {value!r} is not allowed; expected a finite number{condition} '
            f'({unit})')
    return number


@dataclass(frozen=True)
class FuzzyPIGains:
    """Scaling factors and limits of the fuzzy PI controller.

    Parameters
    ----------
    error_gain : float
        KI (1/m): E = KI * e; drives the integral action. Must be > 0.
    error_rate_gain : float
        KP (s/m): dE = KP * de with de in m/s; drives the proportional action. Must be >= 0.
    output_gain : float
        KU (V): command increment per control period for dU = 1. Must be > 0.
    output_limit : float
        u_max (V): the command is clipped to [-u_max, u_max]. Default 10 V (servo-valve input).
    control_period : float
        T (s), in (0, 1]. Default 1e-3 s (1 kHz).

    Raises
    ------
    FuzzyControllerError
        If a value is not a finite number in its allowed range.
    """

    error_gain: float
    error_rate_gain: float
    output_gain: float
    output_limit: float = 10.0
    control_period: float = 1e-3

    def __post_init__(self):
        owner = 'FuzzyPIGains'
        checks = (
            ('error_gain', '1/m', '> 0', lambda v: v > 0.0),
            ('error_rate_gain', 's/m', '>= 0', lambda v: v >= 0.0),
            ('output_gain', 'V', '> 0', lambda v: v > 0.0),
            ('output_limit', 'V', '> 0', lambda v: v > 0.0),
            ('control_period', 's', f'in (0, {MAX_CONTROL_PERIOD:g}]',
             lambda v: 0.0 < v <= MAX_CONTROL_PERIOD),
        )
        for name, unit, allowed, predicate in checks:
            number = check_number(f'{owner}.{name}', getattr(self, name), unit, allowed,
                                   predicate)
            object.__setattr__(self, name, number)



#: Default fuzzy PI scaling factors KI = 2000 1/m, KP = 10 s/m, KU = 0.5 V (10 V limit, 1 kHz),
#: chosen on the plant with ehas_pso_tuner.episode.run_episode_batch (search and figures in docs/results.md): among
#: gains with KU <= 1 V whose command stays smooth (no chattering) at X0 = 8e-5 m with a static
#: valve, with a 100 Hz second-order valve and with KU doubled, the ITAE is lowest along one
#: ridge (KI KU ~ 1e3 1/m V, KP / KI ~ 5e-3 s); this rounded point on it, with KU mid-range,
#: is 6 % above the grid optimum. Equivalent linear PI at the origin: Kp = 7.6e3 V/m,
#: Ki = 1.5e6 V/(m s).
DEFAULT_GAINS = FuzzyPIGains(error_gain=2000.0, error_rate_gain=10.0, output_gain=0.5)


@njit(cache=True, error_model='numpy')
def fuzzy_pi_step(error, previous_error, previous_command, error_gain, error_rate_gain,
                  output_gain, output_limit, control_period, rules):
    """One period of the incremental fuzzy PI law (numba; callable from other numba code).

    Parameters
    ----------
    error : float
        e_k = r_k - y_k (m).
    previous_error : float
        e_{k-1} (m); pass ``error`` on the first step after a reset (no derivative kick).
    previous_command : float
        u_{k-1} (V).
    error_gain, error_rate_gain, output_gain : float
        KI (1/m), KP (s/m), KU (V).
    output_limit : float
        u_max (V).
    control_period : float
        T (s).
    rules : numpy.ndarray of int64, shape (7, 7)
        Rule table checked by ``fis.validate_rules``.

    Returns
    -------
    float
        u_k (V) in [-u_max, u_max]; NaN if an input is NaN (the wrappers reject those first).
    """
    error_rate = (error - previous_error) / control_period
    command = previous_command + output_gain * evaluate(
        error_gain * error, error_rate_gain * error_rate, rules)
    # Comparisons rather than min/max so that a NaN reaches the caller instead of a limit.
    if command > output_limit:
        return output_limit
    if command < -output_limit:
        return -output_limit
    return command


@njit(cache=True, error_model='numpy')
def fuzzy_pi_step_batch(errors, previous_errors, previous_commands, error_gains,
                        error_rate_gains, output_gains, output_limits, control_periods,
                        rules, out):
    """``fuzzy_pi_step`` for B controllers with per-row gains (numba), writing into ``out``.

    Parameters
    ----------
    errors, previous_errors : numpy.ndarray of float64, shape (B,)
        e_k and e_{k-1} (m).
    previous_commands : numpy.ndarray of float64, shape (B,)
        u_{k-1} (V).
    error_gains, error_rate_gains, output_gains : numpy.ndarray of float64, shape (B,)
        KI (1/m), KP (s/m), KU (V) per controller.
    output_limits, control_periods : numpy.ndarray of float64, shape (B,)
        u_max (V) and T (s) per controller.
    rules : numpy.ndarray of int64, shape (7, 7)
        Rule table shared by all controllers.
    out : numpy.ndarray of float64, shape (B,)
        Receives u_k (V); may alias ``previous_commands``.
    """
    for b in range(errors.shape[0]):
        out[b] = fuzzy_pi_step(errors[b], previous_errors[b], previous_commands[b],
                               error_gains[b], error_rate_gains[b], output_gains[b],
                               output_limits[b], control_periods[b], rules)


def _check_gains(gains, where):
    if not isinstance(gains, FuzzyPIGains):
        raise FuzzyControllerError(
            f'{where}: value {gains!r} is not allowed; expected a FuzzyPIGains')
    return gains


def _check_finite(name, value, unit):
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.array(np.nan)
    if not np.all(np.isfinite(array)):
        raise FuzzyControllerError(
            f'{name}: value {value!r} is not allowed; expected finite numbers ({unit})')
    return array


class FuzzyPIController:
    """One fuzzy PI controller with its state (previous error and command).

    Parameters
    ----------
    gains : FuzzyPIGains
        Scaling factors, limit and control period.
    rules : array_like of int, shape (7, 7)
        Rule table; default the literal Table 1.
    """

    def __init__(self, gains, rules=LITERAL_RULES):
        self._gains = _check_gains(gains, 'FuzzyPIController gains')
        self._rules = validate_rules(rules)
        self.reset()

    @property
    def gains(self):
        """FuzzyPIGains in use."""
        return self._gains

    @property
    def rules(self):
        """Rule table in use (read-only copy)."""
        table = self._rules.copy()
        table.setflags(write=False)
        return table

    @property
    def command(self):
        """Last command u_{k-1} (V)."""
        return self._command

    def set_gains(self, gains):
        """Replace the gains from the next step on.

        The state is kept: in the incremental form the command itself is the integrator, so
        a gain change is bumpless.
        """
        self._gains = _check_gains(gains, 'FuzzyPIController.set_gains gains')

    def reset(self, command=0.0):
        """Forget the previous error and set the command the next increment starts from.

        Parameters
        ----------
        command : float
            u_{-1} (V) within the output limit; non-zero for a bumpless start from a held command.
        """
        value = check_number('FuzzyPIController.reset command', command, 'V')
        limit = self._gains.output_limit
        if abs(value) > limit:
            raise FuzzyControllerError(
                f'FuzzyPIController.reset command: value {command!r} is not allowed; '
                f'expected |command| <= output_limit = {limit:g} V')
        self._command = value
        self._previous_error = None

    def step(self, reference, position):
        """Advance one control period.

        Parameters
        ----------
        reference : float
            r_k (m).
        position : float
            Measured y_k (m).

        Returns
        -------
        float
            u_k (V).
        """
        error = (check_number('FuzzyPIController.step reference', reference, 'm')
                 - check_number('FuzzyPIController.step position', position, 'm'))
        previous_error = error if self._previous_error is None else self._previous_error
        g = self._gains
        self._command = fuzzy_pi_step(error, previous_error, self._command, g.error_gain,
                                      g.error_rate_gain, g.output_gain, g.output_limit,
                                      g.control_period, self._rules)
        self._previous_error = error
        return self._command


class FuzzyPIBatch:
    """B independent fuzzy PI controllers with per-row gains and one shared rule table.

    Parameters
    ----------
    gains : sequence of FuzzyPIGains
        One entry per controller (B >= 1).
    rules : array_like of int, shape (7, 7)
        Rule table; default the literal Table 1.
    """

    def __init__(self, gains, rules=LITERAL_RULES):
        self._rules = validate_rules(rules)
        self._set(gains, 'FuzzyPIBatch gains')
        self.reset()

    def _set(self, gains, where):
        gains = tuple(gains)
        if not gains:
            raise FuzzyControllerError(f'{where}: an empty sequence is not allowed; expected B >= 1')
        if hasattr(self, '_gains') and len(gains) != len(self._gains):
            raise FuzzyControllerError(
                f'{where}: {len(gains)} entries are not allowed; expected {len(self._gains)}')
        for b, g in enumerate(gains):
            _check_gains(g, f'{where}[{b}]')
        self._gains = gains
        columns = np.array([[g.error_gain, g.error_rate_gain, g.output_gain, g.output_limit,
                             g.control_period] for g in gains])
        (self._error_gains, self._error_rate_gains, self._output_gains, self._output_limits,
         self._control_periods) = (np.ascontiguousarray(c) for c in columns.T)

    @property
    def size(self):
        """Number of controllers B."""
        return len(self._gains)

    @property
    def gains(self):
        """Tuple of the B FuzzyPIGains in use."""
        return self._gains

    @property
    def commands(self):
        """Last commands u_{k-1} (V), shape (B,) (copy)."""
        return self._commands.copy()

    def set_gains(self, gains):
        """Replace all B gains from the next step on (state kept, bumpless)."""
        self._set(gains, 'FuzzyPIBatch.set_gains gains')

    def reset(self, commands=0.0):
        """Forget the previous errors; set the commands (V, scalar or (B,)) the next step starts from."""
        values = np.array(np.broadcast_to(
            _check_finite('FuzzyPIBatch.reset commands', commands, 'V'), (self.size,)), dtype=np.float64)
        over = np.flatnonzero(np.abs(values) > self._output_limits)
        if over.size:
            b = over[0]
            raise FuzzyControllerError(
                f'FuzzyPIBatch.reset commands[{b}]: value {values[b]!r} is not allowed; '
                f'expected |command| <= output_limit = {self._output_limits[b]:g} V')
        self._commands = values
        self._previous_errors = None

    def step(self, reference, position):
        """Advance all controllers one control period.

        Parameters
        ----------
        reference, position : array_like of float
            r_k and measured y_k (m), scalars or shape (B,).

        Returns
        -------
        numpy.ndarray
            u_k (V), shape (B,).
        """
        errors = np.ascontiguousarray(np.broadcast_to(
            _check_finite('FuzzyPIBatch.step reference', reference, 'm')
            - _check_finite('FuzzyPIBatch.step position', position, 'm'), (self.size,)),
            dtype=np.float64)
        previous = errors if self._previous_errors is None else self._previous_errors
        fuzzy_pi_step_batch(errors, previous, self._commands, self._error_gains,
                            self._error_rate_gains, self._output_gains, self._output_limits,
                            self._control_periods, self._rules, self._commands)
        self._previous_errors = errors.copy()
        return self._commands.copy()


@dataclass(frozen=True)
class EquivalentPI:
    """Small-signal linear PI equivalent of the fuzzy PI law at e = de = 0.

    Attributes
    ----------
    error_slope : float
        dU/dE at the origin (dimensionless).
    error_rate_slope : float
        dU/d(dE) at the origin (dimensionless).
    proportional_gain : float
        Kp_equiv = KU * error_rate_slope * KP / T (V/m).
    integral_gain : float
        Ki_equiv = KU * error_slope * KI / T (V/(m s)).
    """

    error_slope: float
    error_rate_slope: float
    proportional_gain: float
    integral_gain: float


def surface_slopes_at_origin(rules=LITERAL_RULES, step=1e-5):
    """Slopes of the control surface at E = dE = 0.

    The surface is not differentiable in the classical sense at the origin (it behaves like
    a*h / (b + c*|h|)), so the central difference has an O(h) error; one Richardson step removes
    it (accuracy about 1e-9 with the default step).

    Parameters
    ----------
    rules : array_like of int, shape (7, 7)
        Rule table.
    step : float
        Finite-difference step h in the normalised universe, in (0, 0.01].

    Returns
    -------
    tuple of float
        (dU/dE, dU/d(dE)) at the origin (dimensionless).
    """
    if (isinstance(step, bool) or not isinstance(step, (int, float, np.floating))
            or not 0.0 < step <= 0.01):
        raise FuzzyControllerError(
            f'surface_slopes_at_origin step: value {step!r} is not allowed; expected 0 < step <= 0.01')
    table = validate_rules(rules)
    h = np.array([step, 0.5 * step])
    zero = np.zeros(2)

    def richardson(e, de, e_neg, de_neg, width):
        central = (evaluate_reference(e, de, table) - evaluate_reference(e_neg, de_neg, table)) / width
        return float(2.0 * central[1] - central[0])

    return (richardson(h, zero, -h, zero, 2.0 * h), richardson(zero, h, zero, -h, 2.0 * h))


def equivalent_pi_gains(gains, rules=LITERAL_RULES):
    """Linear PI gains equal to the fuzzy PI law for small e and de.

    Near the origin dU ~ sE*E + sD*dE, so u_k - u_{k-1} = KU*sD*KP*(e_k - e_{k-1})/T + KU*sE*KI*e_k,
    the velocity form of u = Kp*e + Ki*int(e) dt with Kp = KU*sD*KP/T and Ki = KU*sE*KI/T.

    Parameters
    ----------
    gains : FuzzyPIGains
        KI, KP, KU and the control period.
    rules : array_like of int, shape (7, 7)
        Rule table.

    Returns
    -------
    EquivalentPI
        Slopes and the equivalent Kp (V/m) and Ki (V/(m s)).
    """
    _check_gains(gains, 'equivalent_pi_gains gains')
    error_slope, error_rate_slope = surface_slopes_at_origin(rules)
    period = gains.control_period
    return EquivalentPI(
        error_slope=error_slope,
        error_rate_slope=error_rate_slope,
        proportional_gain=gains.output_gain * error_rate_slope * gains.error_rate_gain / period,
        integral_gain=gains.output_gain * error_slope * gains.error_gain / period,
    )
