"""Safety layer of the position controller (ROS-free): what a real cylinder needs around the law.

:class:`ControllerSettings` is the node's whole configuration as one frozen, validated value, so a
parameter change is validated by constructing a new one. :class:`SafeFuzzyPI` wraps the fuzzy PI
kernel :func:`ehas_fuzzy_controller.control_law.fuzzy_pi_step` (the same kernel the ROS-free
episode uses, with the same first-step convention) with the checks of docs/driver.md:

* the reference is clamped to the stroke limits ``[min_position, max_position]``;
* non-finite feedback, or feedback further than ``position_tolerance`` outside the stroke
  limits, gives 0 V and a fault reason;
* the command is saturated to ``output_limit`` (inside the kernel);
* after any fault (including the feedback watchdog of :class:`FeedbackWatchdog`) the controller
  restarts like after a reset (``e_{-1} = e_0``, ``u_{-1} = 0``): the output was 0 V during the
  fault, so restarting the incremental law from 0 V is bumpless.
"""
import dataclasses
import math

import numpy as np

from ehas_fuzzy_controller.control_law import (DEFAULT_GAINS, FuzzyPIGains, check_number,
                                                fuzzy_pi_step)
from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_fuzzy_controller.fis import RULE_TABLES, describe_rules, validate_rules
from ehas_fuzzy_controller.fis_io import read_fis

#: What ``rules_file`` accepts, for the refusals.
RULES_FILE_ALLOWED = ("use a readable .fis file of this controller's FIS (2 inputs and 1 output "
                      "on [-1 1], 7 trimf terms each, Mamdani min/max/centroid; `scripts/fis "
                      "export` writes one) or '' for the built-in rule_table")


@dataclasses.dataclass(frozen=True)
class ControllerSettings:
    """Complete, validated configuration of the position controller node.

    Parameters
    ----------
    error_gain : float
        KI, scales the error into the FIS input E (1/m).
    error_rate_gain : float
        KP, scales the error rate into dE (s/m).
    output_gain : float
        KU, scales the FIS output dU (V).
    output_limit : float
        Command saturation |u| <= output_limit (V), > 0.
    control_rate : float
        Control rate (Hz), > 0; the law's period is ``1 / control_rate``.
    rule_table : str
        ``'literal'`` (Table 1 as printed) or ``'odd_symmetric'``; used when ``rules_file`` is
        empty (with a ``rules_file`` it must stay ``'literal'``, so no setting is silently
        ignored).
    rules_file : str
        Path of a .fis file whose rule table replaces the built-in one (read with
        ``fis_io.read_fis``: MATLAB, Octave and fuzzylite files); ``''`` (default): the
        ``rule_table``.
    file_rules : tuple or None
        The table read from ``rules_file`` (7 tuples of 7 term indices, ``NO_RULE`` for a
        cell without a rule). None on construction reads the file; :meth:`replace` carries it
        over, so a gain change does not read the file again (and cannot pick up an edited
        file). Not a node parameter (see :meth:`parameter_names`).
    min_position, max_position : float
        Stroke limits (m), ``min_position < max_position``; the reference is clamped to them.
    position_tolerance : float
        How far feedback may lie outside the stroke limits before it is refused (m), >= 0
        (a sensor at an end stop reads slightly beyond it).
    feedback_timeout : float
        Feedback watchdog (s, realtime mode), > 0: no fresh feedback for this long disarms.
    arming_ramp_rate : float
        Realtime mode: speed (m/s), > 0, at which the reference moves from the position
        measured when the controller is armed to the scenario's reference (bumpless start).

    Raises
    ------
    FuzzyControllerError
        If a value is not finite, out of range or of the wrong type; the message names it.
    """

    # The project's default gains (chosen on the plant, docs/results.md), not a second copy.
    error_gain: float = DEFAULT_GAINS.error_gain
    error_rate_gain: float = DEFAULT_GAINS.error_rate_gain
    output_gain: float = DEFAULT_GAINS.output_gain
    output_limit: float = DEFAULT_GAINS.output_limit
    control_rate: float = 1000.0
    rule_table: str = 'literal'
    rules_file: str = ''
    min_position: float = 0.0
    max_position: float = 0.3
    position_tolerance: float = 0.005
    feedback_timeout: float = 0.05
    arming_ramp_rate: float = 0.01
    file_rules: tuple = dataclasses.field(default=None, repr=False)

    def __post_init__(self):
        units = {'error_gain': '1/m', 'error_rate_gain': 's/m', 'output_gain': 'V',
                 'output_limit': 'V', 'control_rate': 'Hz', 'min_position': 'm',
                 'max_position': 'm', 'position_tolerance': 'm', 'feedback_timeout': 's',
                 'arming_ramp_rate': 'm/s'}
        for name, unit in units.items():
            object.__setattr__(self, name, check_number(name, getattr(self, name), unit))
        if self.rule_table not in RULE_TABLES:
            raise FuzzyControllerError(f'rule_table = {self.rule_table!r} is not allowed; use one '
                                       f'of {sorted(RULE_TABLES)}')
        object.__setattr__(self, '_rules', self._rule_table())
        for name in ('control_rate', 'feedback_timeout', 'arming_ramp_rate'):
            if getattr(self, name) <= 0.0:
                raise FuzzyControllerError(f'{name} = {getattr(self, name)!r} {units[name]} is '
                                           f'not allowed; use a value > 0')
        if self.position_tolerance < 0.0:
            raise FuzzyControllerError(f'position_tolerance = {self.position_tolerance!r} m is '
                                       f'not allowed; use a value >= 0')
        if not self.min_position < self.max_position:
            raise FuzzyControllerError(
                f'max_position = {self.max_position!r} m is not allowed; use a value greater than '
                f'min_position = {self.min_position!r} m')
        # Validates the gains with the control law's own rules.
        object.__setattr__(self, 'gains', FuzzyPIGains(
            error_gain=self.error_gain, error_rate_gain=self.error_rate_gain,
            output_gain=self.output_gain, output_limit=self.output_limit,
            control_period=1.0 / self.control_rate))

    @property
    def control_period(self):
        """Control period ``1 / control_rate`` (s)."""
        return 1.0 / self.control_rate

    def _rule_table(self):
        if not isinstance(self.rules_file, str):
            raise FuzzyControllerError(f'rules_file = {self.rules_file!r} is not allowed; '
                                       f'{RULES_FILE_ALLOWED}')
        if not self.rules_file:
            if self.file_rules is not None:
                raise FuzzyControllerError("file_rules is only allowed with a rules_file; use "
                                           "None with rules_file = ''")
            return RULE_TABLES[self.rule_table]
        if self.rule_table != 'literal':
            raise FuzzyControllerError(
                f'rule_table = {self.rule_table!r} is not allowed with rules_file = '
                f"{self.rules_file!r}: the file's table replaces the built-in one; use "
                f"rule_table 'literal' (the default) or rules_file ''")
        if self.file_rules is None:
            try:
                table = read_fis(self.rules_file).rules
            except FuzzyControllerError as error:
                raise FuzzyControllerError(f'rules_file = {self.rules_file!r} is not allowed: '
                                           f'{error}; {RULES_FILE_ALLOWED}') from None
            object.__setattr__(self, 'file_rules', tuple(map(tuple, table.tolist())))
        table = validate_rules(np.array(self.file_rules))
        object.__setattr__(self, 'file_rules', tuple(map(tuple, table.tolist())))
        # Read-only like the built-in tables: the same numba specialisation of the kernels.
        table.setflags(write=False)
        return table

    @property
    def rules(self):
        """The (7, 7) rule table the law runs (int64, read-only): the ``rules_file``'s table,
        or the built-in ``rule_table``."""
        return self._rules

    @property
    def rule_base(self):
        """Which rule table the law runs, as one phrase for logs, diagnostics and recordings
        (e.g. ``rules_file '/x.fis' (48 rules, not a built-in table, sha256 ...)``)."""
        source = (f'rules_file {self.rules_file!r}' if self.rules_file
                  else f'rule_table {self.rule_table!r}')
        return f'{source} ({describe_rules(self.rules)})'

    @classmethod
    def parameter_names(cls):
        """Names of the settings that are controller-node parameters (all but ``file_rules``,
        which the node reads from ``rules_file``)."""
        return [f.name for f in dataclasses.fields(cls) if f.name != 'file_rules']

    def replace(self, **changes):
        """Validated copy with ``changes`` applied (raises FuzzyControllerError); a changed
        ``rules_file`` is read again."""
        names = [f.name for f in dataclasses.fields(self)]
        unknown = sorted(set(changes) - set(names))
        if unknown:
            raise FuzzyControllerError(f'unknown controller setting(s) {unknown}; known: {names}')
        if changes.get('rules_file', self.rules_file) != self.rules_file:
            changes.setdefault('file_rules', None)
        return dataclasses.replace(self, **changes)


class SafeFuzzyPI:
    """Fuzzy PI position controller with reference clamping and feedback checks.

    Parameters
    ----------
    settings : ControllerSettings
        Gains, rule table and limits; :attr:`settings` may be replaced between steps (the change
        applies from the next :meth:`step`).
    """

    def __init__(self, settings):
        self.settings = settings
        self.reset()

    def reset(self):
        """Forget the previous error and command: the next step is a first step."""
        self._previous_error = 0.0
        self._previous_command = 0.0
        self._first_step = True

    def check_feedback(self, position):
        """Return why ``position`` (m) is not usable, or None if it is."""
        s = self.settings
        if not math.isfinite(position):
            return f'feedback position {position!r} m is not finite'
        if not (s.min_position - s.position_tolerance <= position
                <= s.max_position + s.position_tolerance):
            return (f'feedback position {position!r} m is outside the stroke limits '
                    f'[{s.min_position!r}, {s.max_position!r}] m (tolerance '
                    f'{s.position_tolerance!r} m)')
        return None

    def clamp(self, reference):
        """``reference`` (m) clamped to the stroke limits."""
        return min(max(reference, self.settings.min_position), self.settings.max_position)

    def step(self, reference, position, period=None):
        """One control period.

        Parameters
        ----------
        reference : float
            Reference position (m); clamped to the stroke limits, a non-finite one is a fault.
        position : float
            Measured position (m).
        period : float or None
            Time since the previous step's sample (s); None: the control period (sim mode and
            the ROS-free episode). The law is discretised on it: de = (e_k - e_{k-1}) / period
            and the increment is ``KU * period / T * dU``, since KU is the increment of one
            control period T (docs/controller.md), so the loop acts the same per second
            whatever the feedback rate.

        Returns
        -------
        command : float
            Valve command (V), saturated to ``output_limit``; 0 V on a fault.
        error : float
            ``clamped reference - position`` (m); NaN on a fault.
        fault : str or None
            Why the output is 0 V, or None in normal operation.
        """
        fault = self.check_feedback(position)
        if fault is None and not math.isfinite(reference):
            fault = f'reference {reference!r} m is not finite'
        if fault is not None:
            return self.hold(), math.nan, fault
        s = self.settings
        error = self.clamp(reference) - position
        if self._first_step:
            # Same first-step convention as the ROS-free episode: no derivative kick.
            self._previous_error = error
            self._first_step = False
        gains = s.gains
        output_gain = gains.output_gain
        if period is None:
            period = gains.control_period
        else:
            output_gain *= period / gains.control_period
        command = fuzzy_pi_step(error, self._previous_error, self._previous_command,
                                gains.error_gain, gains.error_rate_gain, output_gain,
                                gains.output_limit, period, s.rules)
        self._previous_error = error
        self._previous_command = command
        return command, error, None

    def hold(self):
        """Output 0 V and restart the law at the next good step (bumpless from 0 V)."""
        self.reset()
        return 0.0


class FeedbackWatchdog:
    """Tracks the silence of the feedback on a monotonic clock (the timeout is passed per check,
    so a changed ``feedback_timeout`` applies at the next check)."""

    def __init__(self):
        self._last_feed = None

    def feed(self, now):
        """Record that feedback arrived at ``now`` (s, monotonic)."""
        self._last_feed = now

    def silence(self, now):
        """Seconds since the last feedback at ``now`` (s); inf if none arrived since the reset."""
        return math.inf if self._last_feed is None else now - self._last_feed

    def expired(self, now, timeout):
        """True if no feedback arrived within ``timeout`` seconds before ``now``."""
        return self.silence(now) > timeout

    def reset(self):
        """Forget all feedback (the watchdog stays expired until the next feed)."""
        self._last_feed = None
