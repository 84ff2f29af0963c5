"""ROS-free core of the reference driver (``reference_driver``): an emulated valve-cylinder and
the feedback faults a real driver can show (docs/driver.md).

The cylinder is the smallest model that behaves like a servo-valve actuator to a position
loop, a first-order velocity lag on the valve voltage::

    tau dv/dt = velocity_gain * u - v,    dy/dt = v,    0 <= y <= stroke

stepped exactly for a held command (zero-order hold), so a late timer neither slows nor
destabilises it. It is not the paper's plant (``ehas_plant.model``): a driver author replaces
it by the real valve and sensor; the tests use it as the actuator the controller must keep safe.
"""
import math
import random

from ehas_plant.errors import PlantError

#: Fault modes of the feedback (parameter ``fault`` of the reference driver).
FAULTS = ('none', 'silence', 'nan', 'out_of_range', 'stale_stamps', 'duplicate_stamps',
          'jitter')
#: Distance beyond the stroke reported in the ``out_of_range`` fault (m).
OUT_OF_RANGE_OFFSET = 0.05


class EmulatedCylinder:
    """Valve-cylinder emulated as a velocity lag (see the module docstring).

    Parameters
    ----------
    velocity_gain : float
        Steady piston speed per valve volt (m/s/V), > 0.
    time_constant : float
        Velocity lag tau (s), > 0.
    stroke : float
        Usable stroke (m), > 0; the position stays in ``[0, stroke]``.
    position : float
        Start position (m) in the stroke.
    """

    def __init__(self, velocity_gain=0.005, time_constant=0.02, stroke=0.3, position=0.05):
        for name, value in (('velocity_gain', velocity_gain), ('time_constant', time_constant),
                            ('stroke', stroke)):
            if not (math.isfinite(value) and value > 0.0):
                raise PlantError(f'{name} = {value!r} is not allowed; use a finite number > 0')
        if not (math.isfinite(position) and 0.0 <= position <= stroke):
            raise PlantError(f'position = {position!r} m is outside the stroke [0, {stroke:g}]')
        self.velocity_gain = float(velocity_gain)
        self.time_constant = float(time_constant)
        self.stroke = float(stroke)
        self.position = float(position)
        self.velocity = 0.0

    def advance(self, command, elapsed):
        """Hold ``command`` (V) for ``elapsed`` seconds; the end stops stop the piston."""
        decay = math.exp(-elapsed / self.time_constant)
        target = self.velocity_gain * command
        self.position += (target * elapsed
                          + (self.velocity - target) * self.time_constant * (1.0 - decay))
        self.velocity = target + (self.velocity - target) * decay
        if not 0.0 <= self.position <= self.stroke:
            self.position = min(max(self.position, 0.0), self.stroke)
            self.velocity = 0.0


class FeedbackSchedule:
    """When the driver publishes and what it stamps, with an optional fault.

    Parameters
    ----------
    publish_period : float
        Nominal time between samples (s), > 0.
    fault : str
        One of :data:`FAULTS`: ``silence`` publishes nothing, ``nan`` a NaN position,
        ``out_of_range`` a position :data:`OUT_OF_RANGE_OFFSET` beyond the stroke,
        ``stale_stamps`` keeps the stamp of the first faulty sample (a stuck clock),
        ``duplicate_stamps`` sends every sample twice, ``jitter`` draws each interval
        uniformly from ``publish_period * [1 - jitter, 1 + jitter]``.
    jitter : float
        Relative interval jitter of the ``jitter`` fault, in [0, 1].
    seed : int
        Seed of the jitter's random numbers.
    """

    def __init__(self, publish_period, fault='none', jitter=0.5, seed=0):
        if fault not in FAULTS:
            raise PlantError(f'fault = {fault!r} is not allowed; use one of {list(FAULTS)}')
        if not (math.isfinite(publish_period) and publish_period > 0.0):
            raise PlantError(f'publish_period = {publish_period!r} s is not allowed; use a '
                             f'finite number > 0')
        if not 0.0 <= jitter <= 1.0:
            raise PlantError(f'jitter = {jitter!r} is not allowed; use a number in [0, 1]')
        self.period_ns = round(publish_period * 1e9)
        self.fault = fault
        self.jitter = float(jitter)
        self._random = random.Random(seed)
        self._due_ns = None
        self._frozen_ns = None

    def samples(self, now_ns, position, stroke):
        """Samples ``(stamp_ns, position m)`` to publish at ``now_ns`` (empty: none due)."""
        if self._due_ns is not None and now_ns < self._due_ns:
            return []
        interval = self.period_ns
        if self.fault == 'jitter':
            interval = round(interval * self._random.uniform(1.0 - self.jitter,
                                                             1.0 + self.jitter))
        # From the due time, not from now: a late timer does not lower the rate.
        base = now_ns if self._due_ns is None else max(self._due_ns, now_ns - self.period_ns)
        self._due_ns = base + max(interval, 1)
        if self.fault != 'stale_stamps':
            self._frozen_ns = None
        if self.fault == 'silence':
            return []
        if self.fault == 'nan':
            return [(now_ns, math.nan)]
        if self.fault == 'out_of_range':
            return [(now_ns, stroke + OUT_OF_RANGE_OFFSET)]
        if self.fault == 'stale_stamps':
            if self._frozen_ns is None:
                self._frozen_ns = now_ns
            return [(self._frozen_ns, position)]
        if self.fault == 'duplicate_stamps':
            return [(now_ns, position), (now_ns, position)]
        return [(now_ns, position)]
