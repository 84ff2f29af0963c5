"""The controller's realtime loop (ROS-free): arming, one law step per fresh sample, watchdog.

A real actuator must not move because a process started, a cable came back or a sample was
late, so around :class:`~ehas_fuzzy_controller.safety.SafeFuzzyPI` the loop adds
(docs/driver.md, "Arming" and "Feedback timing"):

* **Arming.** The loop starts disarmed and outputs 0 V until :meth:`RealtimeLoop.arm` is
  called with fresh, valid feedback and a reference. Arming is bumpless: the law starts from
  ``u_{-1} = 0`` and ``e_{-1} = e_0``, and the reference starts at the measured position and
  moves to the scenario's at ``arming_ramp_rate`` (m/s), so the first error is 0 and the error
  grows no faster than the ramp. A ramp rather than refusing a start far from ``r(0)``: it
  needs nobody to move the actuator by hand, and its rate bounds the speed the start asks for.
* **Disarming.** The feedback watchdog, bad feedback (non-finite, outside the stroke) and a
  non-finite reference disarm; so does a stop. Arming again needs an explicit request: a rig
  must not restart by itself when a cable is plugged back in.
* **One law step per fresh sample.** A period whose newest sample is the one already used
  holds the last command: integrating an old error again is what drove the command by several
  volts during short silences. Holding is what a sampled-data loop does between samples
  (zero-order hold); the watchdog bounds the hold to ``feedback_timeout``. A decay toward 0 V
  would instead let a loaded cylinder sag during every late sample. The law's time step is the
  time between the stamps of the two samples (``SafeFuzzyPI.step(period=...)``), at least one
  control period and at most :data:`MAX_STEP_PERIODS` of them, so a driver slower than
  ``control_rate`` (down to 100 Hz at 1 kHz) gets the right ``de`` and the same integral
  action per second, and the first step after a longer silence moves the command no more than
  the law's own slew does in that many periods.
* **The reference at the sample's time.** The error is ``r(t_s) - y(t_s)`` at the sample's
  stamp ``t_s``, as the episode's ITAE measures it: the newest reference, stamped ``t_r`` by
  its publisher, is moved along its rate to ``t_s`` (``r + r' (t_s - t_r)``, the offset
  bounded to :data:`MAX_ALIGN_PERIODS` control periods; without a finite rate it is used as
  it is). The load profile's timer and the actuator's run at independent phases, so the newest
  reference is up to a period older than the sample; uncorrected, that lag is a tracking error
  no gain can remove, about 2e-4 m s^2 of ITAE per 0.1 ms on the excavator scenario
  (docs/rig-tuning.md).
* **Fresh** means stamped later than every sample received before: a repeated or older stamp
  neither steps the law nor feeds the watchdog (a driver stuck re-sending its last sample trips
  it). The watchdog runs on receipt time (the caller's monotonic clock), so clock offsets
  between machines neither trip nor mask it.
"""
import dataclasses
import math

from ehas_fuzzy_controller.safety import FeedbackWatchdog, SafeFuzzyPI
from ehas_graph.contract import DISARM_CAUSES, FAULT_CAUSES

#: Longest time step of the law, in control periods: a sample interval longer than this (a late
#: sample) is stepped as this many periods, so one step cannot integrate a whole silence.
MAX_STEP_PERIODS = 10
#: Longest move of the reference along its rate to the sample's stamp, in control periods:
#: the two timers' phase offset is under one period; the bound keeps a reference publisher on
#: an unsynchronised clock from shifting the reference by more than two periods of its rate.
MAX_ALIGN_PERIODS = 2


@dataclasses.dataclass(frozen=True)
class Output:
    """What one period publishes.

    Attributes
    ----------
    command : float
        Valve command (V).
    stamp_ns : int or None
        Stamp of the feedback sample the command answers (ns; a held command answers the
        sample it was computed from, a disarmed 0 V the newest usable sample); None: stamp it
        with the time of publishing (0 V without usable feedback).
    fault : str or None
        Why this period disarmed the loop (to be logged), else None.
    """

    command: float
    stamp_ns: object = None
    fault: object = None


ZERO = Output(0.0)


@dataclasses.dataclass
class LoopCounts:
    """What the loop did since it was created (the node reports these on ``/diagnostics``).

    Attributes
    ----------
    periods : int
        Calls of :meth:`RealtimeLoop.tick`.
    law_steps : int
        Periods that stepped the law on a fresh sample.
    late_samples : int
        Armed periods without a fresh sample (the command was held).
    stale_samples : int
        Received samples stamped no later than an earlier one (ignored).
    disarmed_periods : int
        Periods at 0 V because the loop was disarmed.
    faults : int
        Disarms by the watchdog, bad feedback or a bad reference.
    """

    periods: int = 0
    law_steps: int = 0
    late_samples: int = 0
    stale_samples: int = 0
    disarmed_periods: int = 0
    faults: int = 0


class RealtimeLoop:
    """Arming, sample freshness and watchdog around the fuzzy PI law (see the module docstring).

    Parameters
    ----------
    settings : ControllerSettings
        The controller's settings; :attr:`settings` may be replaced between periods.
    """

    def __init__(self, settings):
        self.law = SafeFuzzyPI(settings)
        self.watchdog = FeedbackWatchdog()
        self.counts = LoopCounts()
        self.armed = False
        self.disarm_reason = 'not armed since start-up'
        #: What disarmed the loop, one of ``ehas_graph.contract.DISARM_CAUSES`` ('' when armed).
        self.disarm_cause = 'not_armed'
        self._newest = None
        self._stepped_ns = None
        self._reference = None
        self._reference_stamp_ns = None
        self._reference_rate = math.nan
        self._ramp = None
        self._output = ZERO

    @property
    def settings(self):
        """ControllerSettings in use."""
        return self.law.settings

    @settings.setter
    def settings(self, settings):
        self.law.settings = settings

    @property
    def faulted(self):
        """True while the loop is disarmed by a fault (watchdog, feedback, reference)."""
        return self.disarm_cause in FAULT_CAUSES

    @property
    def ramping(self):
        """True while the reference ramps from the arming position to the scenario's."""
        return self._ramp is not None

    def feedback(self, stamp_ns, position, now, problem=None):
        """Take a received ``actuator/state`` sample.

        Parameters
        ----------
        stamp_ns : int
            Its stamp (ns, the driver's clock).
        position : float
            Its position (m); checked when the law uses it.
        now : float
            Receipt time (s, monotonic).
        problem : str or None
            Why the message holds no position (e.g. no joint ``piston``), if it does not.

        Returns
        -------
        bool
            True if it is fresh (stamped later than every sample before).
        """
        if self._newest is not None and stamp_ns <= self._newest[0]:
            self.counts.stale_samples += 1
            return False
        self._newest = (stamp_ns, position, problem)
        self.watchdog.feed(now)
        return True

    def reference(self, reference, stamp_ns=None, rate=math.nan):
        """Take the newest scenario reference.

        Parameters
        ----------
        reference : float
            Reference position (m).
        stamp_ns : int or None
            Its stamp (ns): the time at which it holds; None: used as it is.
        rate : float
            Its rate (m/s); NaN (none published): used as it is.
        """
        self._reference = reference
        self._reference_stamp_ns = stamp_ns
        self._reference_rate = rate

    def _reference_at(self, stamp_ns):
        # The reference moved along its rate to the sample's stamp (module docstring).
        if self._reference_stamp_ns is None or not math.isfinite(self._reference_rate):
            return self._reference
        bound = MAX_ALIGN_PERIODS * self.settings.control_period
        offset = min(max((stamp_ns - self._reference_stamp_ns) * 1e-9, -bound), bound)
        return self._reference + self._reference_rate * offset

    def _watchdog_fault(self, now):
        timeout = self.settings.feedback_timeout
        if not self.watchdog.expired(now, timeout):
            return None
        if self._newest is None:
            return 'no feedback on actuator/state yet'
        return (f'no fresh feedback on actuator/state for {self.watchdog.silence(now):.3f} s '
                f'(feedback_timeout {timeout} s)')

    def _arming_problem(self, now):
        # (cause, what) of the first check that refuses to arm, or None; in this order, since
        # the sample check needs a sample.
        for cause, check in (('watchdog', lambda: self._watchdog_fault(now)),
                             ('feedback', self._sample_fault),
                             ('reference', self._reference_fault)):
            problem = check()
            if problem is not None:
                return cause, problem
        return None

    def _sample_fault(self):
        _, position, problem = self._newest
        if problem is not None:
            return f'actuator/state: {problem}'
        return self.law.check_feedback(position)

    def _reference_fault(self):
        if self._reference is None:
            return 'no reference on scenario/reference yet'
        if not math.isfinite(self._reference):
            return f'reference {self._reference!r} m is not finite'
        return None

    def arm(self, now):
        """Arm bumplessly from the newest sample (also re-arms an armed loop from it).

        Parameters
        ----------
        now : float
            Current time (s, monotonic; the clock of :meth:`feedback`).

        Returns
        -------
        (bool, str)
            Whether the loop is armed now, and a message saying why not or from where.
        """
        refused = self._arming_problem(now)
        if refused is not None:
            return False, f'not armed: {refused[1]}'
        position = self._newest[1]
        self.law.reset()
        self._ramp = self.law.clamp(position)
        self._stepped_ns = None
        self._output = ZERO
        self.armed = True
        self.disarm_reason = ''
        self.disarm_cause = ''
        return True, (f'armed at position {position:.6g} m; the reference moves to the '
                      f'scenario at {self.settings.arming_ramp_rate:g} m/s')

    def rearm(self, now):
        """Re-arm an armed loop bumplessly from the newest sample (a new episode); a disarmed
        loop stays disarmed, and one that cannot re-arm is disarmed by what refuses it.

        Returns
        -------
        (bool, str)
            Whether it is armed now, and what was done.
        """
        if not self.armed:
            return False, f'still disarmed ({self.disarm_reason}): call fuzzy_controller/arm'
        refused = self._arming_problem(now)
        armed, message = self.arm(now)
        if not armed:
            self.disarm(message, refused[0])
        return armed, message

    def disarm(self, reason, cause='request'):
        """Output 0 V from now on until :meth:`arm`.

        Parameters
        ----------
        reason : str
            Why, kept in :attr:`disarm_reason`.
        cause : str
            What disarmed, one of ``ehas_graph.contract.DISARM_CAUSES`` (kept in
            :attr:`disarm_cause`; a fault cause counts in ``counts.faults``).
        """
        if cause not in DISARM_CAUSES:
            raise ValueError(f'disarm cause {cause!r} is not allowed; use one of '
                             f'{list(DISARM_CAUSES)}')
        self.armed = False
        self.disarm_reason = reason
        self.disarm_cause = cause
        self.counts.faults += cause in FAULT_CAUSES
        self.law.reset()
        self._ramp = None
        self._output = ZERO

    def _fault(self, cause, reason):
        self.disarm(reason, cause)
        return Output(0.0, None, reason)

    def _ramped(self, target, period):
        if self._ramp is None:
            return target
        reference = self._ramp
        gap = self.law.clamp(target) - reference
        step = self.settings.arming_ramp_rate * period
        self._ramp = None if abs(gap) <= step else reference + math.copysign(step, gap)
        return reference

    def _usable_stamp(self, now):
        # A disarmed 0 V answers the newest sample if it is usable, else it is stamped now.
        if (self._newest is None or self.watchdog.expired(now, self.settings.feedback_timeout)
                or self._sample_fault()):
            return None
        return self._newest[0]

    def tick(self, now):
        """One control period at ``now`` (s, monotonic): the :class:`Output` to publish."""
        counts = self.counts
        counts.periods += 1
        if not self.armed:
            counts.disarmed_periods += 1
            return Output(0.0, self._usable_stamp(now))
        problem = self._watchdog_fault(now)
        if problem is not None:
            return self._fault('watchdog', problem)
        problem = self._reference_fault()
        if problem is not None:
            return self._fault('reference', problem)
        stamp, position, problem = self._newest
        if stamp == self._stepped_ns:
            counts.late_samples += 1
            return self._output
        if problem is not None:
            return self._fault('feedback', f'actuator/state: {problem}')
        settings = self.settings
        period = None if self._stepped_ns is None else min(
            max((stamp - self._stepped_ns) * 1e-9, settings.control_period),
            MAX_STEP_PERIODS * settings.control_period)
        reference = self._ramped(self._reference_at(stamp),
                                 settings.control_period if period is None else period)
        command, _, problem = self.law.step(reference, position, period)
        if problem is not None:
            # The reference was checked above: what the law refuses is the feedback.
            return self._fault('feedback', problem)
        self._stepped_ns = stamp
        counts.law_steps += 1
        self._output = Output(command, stamp)
        return self._output
