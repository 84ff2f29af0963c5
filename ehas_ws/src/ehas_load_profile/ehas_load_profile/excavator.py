"""Parametric excavator dig cycle: reference trajectory and digging load (ROS-free core).

Every segment is a minimum-jerk quintic, so reference and load are C2 (continuous position,
velocity and acceleration). Sign convention (architecture.md topic contract): positions in metres
from the fully retracted end stop; a positive load force opposes extension. The design and its
reasons are in docs/scenario.md.
"""
import dataclasses
from dataclasses import dataclass

import numpy as np

from ehas_load_profile.checks import as_result, as_times, check_number
from ehas_load_profile.errors import ScenarioError

#: Total stroke of the piston L (m), Table 2 of the paper.
PAPER_STROKE_LENGTH = 0.3


def minimum_jerk(times, start_time, end_time):
    """Minimum-jerk blend from 0 to 1 over ``[start_time, end_time]`` and its time derivative.

    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` with ``tau`` clipped to [0, 1]: zero velocity and zero
    acceleration at both ends, which is what makes every scenario segment join C2.

    Parameters
    ----------
    times : numpy.ndarray
        Evaluation times (s).
    start_time, end_time : float
        Blend interval (s), ``end_time > start_time``.

    Returns
    -------
    blend : numpy.ndarray
        Blend value (1).
    blend_rate : numpy.ndarray
        Its time derivative (1/s).
    """
    span = end_time - start_time
    tau = np.clip((times - start_time) / span, 0.0, 1.0)
    blend = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
    blend_rate = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / span
    return blend, blend_rate


@dataclass(frozen=True)
class ExcavatorScenario:
    """Parametric excavator dig cycle: reference trajectory and digging load.

    The reference holds at ``retracted_position``, extends to ``extended_position`` over
    ``[extend_start_time, extend_end_time]`` (bucket driven into the soil), holds while the bucket
    digs, and retracts over ``[retract_start_time, retract_end_time]``. The load rises from
    ``base_load`` to ``peak_load`` over ``[load_rise_start_time, peak_load_time]`` (soil resistance
    building up as the bucket fills) and falls back to ``base_load`` by ``load_fall_end_time``
    (bucket breaks out of the soil). All segments are minimum-jerk quintics.

    Parameters
    ----------
    duration : float
        Episode length (s), > 0; the paper runs about 20 s.
    stroke_length : float
        Total piston stroke L (m), > 0; Table 2: 0.3 m.
    end_stop_margin : float
        Minimum clearance (m) kept between the reference and either end stop, >= 0 and less than
        half the stroke.
    retracted_position : float
        Start, hold and end position (m), within ``[end_stop_margin, stroke_length -
        end_stop_margin]``.
    extended_position : float
        Digging position (m), greater than ``retracted_position`` and within the same range.
    extend_start_time, extend_end_time, retract_start_time, retract_end_time : float
        Segment times (s): ``0 <= extend_start_time < extend_end_time <= retract_start_time <
        retract_end_time <= duration``.
    base_load : float
        Load force outside the digging bump (N), finite (may be negative: a pulling load).
    peak_load : float
        Load force at ``peak_load_time`` (N), finite; the paper: 500 N.
    load_rise_start_time, peak_load_time, load_fall_end_time : float
        Load times (s): ``0 <= load_rise_start_time < peak_load_time < load_fall_end_time <=
        duration``; the paper: maximum at about 8 s.

    Raises
    ------
    ScenarioError
        If a field is not a finite number or breaks the ordering and ranges above; the message
        names the field, its value and what is allowed.
    """

    duration: float = 20.0
    stroke_length: float = PAPER_STROKE_LENGTH
    end_stop_margin: float = 0.02
    retracted_position: float = 0.05
    extended_position: float = 0.15
    extend_start_time: float = 1.0
    extend_end_time: float = 8.0
    retract_start_time: float = 12.0
    retract_end_time: float = 18.0
    base_load: float = 0.0
    peak_load: float = 500.0
    load_rise_start_time: float = 2.0
    peak_load_time: float = 8.0
    load_fall_end_time: float = 14.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, check_number(f.name, getattr(self, f.name)))
        if self.duration <= 0.0:
            raise ScenarioError(f'duration = {self.duration!r} s; allowed: > 0 s')
        if self.stroke_length <= 0.0:
            raise ScenarioError(f'stroke_length = {self.stroke_length!r} m; allowed: > 0 m')
        if not 0.0 <= self.end_stop_margin < 0.5 * self.stroke_length:
            raise ScenarioError(
                f'end_stop_margin = {self.end_stop_margin!r} m; allowed: >= 0 m and < half the '
                f'stroke ({0.5 * self.stroke_length!r} m)')
        low, high = self.end_stop_margin, self.stroke_length - self.end_stop_margin
        for name in ('retracted_position', 'extended_position'):
            value = getattr(self, name)
            if not low <= value <= high:
                raise ScenarioError(
                    f'{name} = {value!r} m; allowed: [{low!r}, {high!r}] m (the stroke '
                    f'[0, {self.stroke_length!r}] m less end_stop_margin at each end)')
        if self.extended_position <= self.retracted_position:
            raise ScenarioError(
                f'extended_position = {self.extended_position!r} m; allowed: greater than '
                f'retracted_position = {self.retracted_position!r} m')
        self._check_order(('extend_start_time', 'extend_end_time', 'retract_start_time',
                           'retract_end_time'), strict=(True, False, True))
        self._check_order(('load_rise_start_time', 'peak_load_time', 'load_fall_end_time'),
                          strict=(True, True))

    def _check_order(self, names, strict):
        """Check ``0 <= t_0 (<|<=) t_1 ... <= duration`` for the named time fields."""
        first = getattr(self, names[0])
        if first < 0.0:
            raise ScenarioError(f'{names[0]} = {first!r} s; allowed: >= 0 s')
        for previous, name, is_strict in zip(names[:-1], names[1:], strict):
            before, value = getattr(self, previous), getattr(self, name)
            if value < before or (is_strict and value == before):
                relation = 'greater than' if is_strict else 'at least'
                raise ScenarioError(
                    f'{name} = {value!r} s; allowed: {relation} {previous} = {before!r} s')
        last = getattr(self, names[-1])
        if last > self.duration:
            raise ScenarioError(
                f'{names[-1]} = {last!r} s; allowed: <= duration = {self.duration!r} s')

    def reference(self, t):
        """Piston position reference.

        Parameters
        ----------
        t : float or array_like
            Time (s), finite; before 0 and after ``duration`` the end values hold.

        Returns
        -------
        float or numpy.ndarray
            Reference position (m), same shape as ``t``.
        """
        times, scalar = as_times(t)
        extend, _ = minimum_jerk(times, self.extend_start_time, self.extend_end_time)
        retract, _ = minimum_jerk(times, self.retract_start_time, self.retract_end_time)
        travel = self.extended_position - self.retracted_position
        return as_result(self.retracted_position + travel * (extend - retract), scalar)

    def reference_rate(self, t):
        """Time derivative of :meth:`reference`.

        Parameters
        ----------
        t : float or array_like
            Time (s), finite.

        Returns
        -------
        float or numpy.ndarray
            Reference velocity (m/s), same shape as ``t``.
        """
        times, scalar = as_times(t)
        _, extend_rate = minimum_jerk(times, self.extend_start_time, self.extend_end_time)
        _, retract_rate = minimum_jerk(times, self.retract_start_time, self.retract_end_time)
        travel = self.extended_position - self.retracted_position
        return as_result(travel * (extend_rate - retract_rate), scalar)

    def load(self, t):
        """External load force on the rod (positive opposes extension).

        Parameters
        ----------
        t : float or array_like
            Time (s), finite.

        Returns
        -------
        float or numpy.ndarray
            Load force (N), same shape as ``t``.
        """
        times, scalar = as_times(t)
        rise, _ = minimum_jerk(times, self.load_rise_start_time, self.peak_load_time)
        fall, _ = minimum_jerk(times, self.peak_load_time, self.load_fall_end_time)
        return as_result(self.base_load + (self.peak_load - self.base_load) * (rise - fall), scalar)
