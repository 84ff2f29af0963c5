"""Excitation for plant identification: reference steps with load steps, then a chirp (ROS-free).

The scenario is played under closed-loop control (the fuzzy PI controller with its default
gains): an open-loop cylinder integrates any valve offset and drifts into its end stops, while
the loop keeps the piston inside the stroke and the recorded valve command is the input that
``ehas_plant.identification`` replays through the model. What each part excites:

- **Reference steps** (short minimum-jerk transitions between held positions, in both
  directions): the valve saturates, so the slew speed measures the flow gain at full opening;
  at every stop and restart the piston sticks and breaks away, which is where the static
  (breakaway) and Coulomb friction show; each hold ends the transient with the spool near null,
  where the null leakage X0 sets the pressure gain and the holding stiffness.
- **Load steps** during the second half of each hold (alternating in sign): the loop must hold
  the position against the load, so the command near null and the drift it corrects measure the
  null leakage X0 (the pressure gain of the lapped valve) and the stiffness of the oil column.
- **Chirp** (exponential sweep of a small sinusoid about the last step position, faded in and
  out): the continuous motion brings out the viscous friction and, as the frequency rises, the
  phase of the response: the compressibility of the oil (bulk modulus), the valve dynamics and
  the loop delay all add phase lag that grows with frequency.

Every segment is C2 (minimum-jerk blends and a faded sinusoid), as in the excavator cycle, so
the reference rate is analytic and the loop is never asked for an infinite flow. Sign
convention (architecture.md topic contract): positions in metres from the fully retracted end
stop; a positive load force opposes extension. The design is in docs/scenario.md.
"""
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ehas_load_profile.checks import as_result, as_times, check_number
from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.excavator import PAPER_STROKE_LENGTH, minimum_jerk


@dataclass(frozen=True)
class IdentificationScenario:
    """Reference steps with load steps, then a chirp, for identifying the plant.

    The reference starts at ``step_positions[0]`` and holds it for ``step_hold_time``; at
    ``i * step_hold_time`` (i = 1 .. n-1) it moves to ``step_positions[i]`` over
    ``step_transition_time`` and holds. In the second half of every hold but the first, the load
    rises to ``+-step_load`` (alternating, first positive) over ``step_transition_time`` and
    falls back to zero by the end of the hold. From ``n * step_hold_time`` to ``duration`` the
    reference adds ``chirp_amplitude * sin(phase(t))`` about the last step position, the
    frequency sweeping exponentially from ``chirp_start_frequency`` to
    ``chirp_end_frequency``, the amplitude faded in and out over ``chirp_fade_time``; no load
    acts during the chirp.

    Parameters
    ----------
    duration : float
        Episode length (s), > 0; the chirp is what follows the steps.
    stroke_length : float
        Total piston stroke L (m), > 0.
    end_stop_margin : float
        Minimum clearance (m) kept between the reference and either end stop, >= 0 and less
        than half the stroke.
    step_positions : tuple of float
        Held positions (m), at least two, each within ``[end_stop_margin, stroke_length -
        end_stop_margin]``, neighbours different; the first is the start position.
    step_hold_time : float
        Time from one step to the next (s), >= 4 ``step_transition_time``.
    step_transition_time : float
        Duration of each reference and load transition (s), > 0.
    step_load : float
        Magnitude of the load steps (N), finite (0: no load steps).
    chirp_amplitude : float
        Chirp amplitude (m), > 0; the last step position +- it stays within the margins.
    chirp_start_frequency, chirp_end_frequency : float
        Sweep frequencies (Hz), ``0 < start < end``.
    chirp_fade_time : float
        Fade-in and fade-out of the chirp amplitude (s), > 0, at most half the chirp.

    Raises
    ------
    ScenarioError
        If a field is not a finite number or breaks the ranges above; the message names the
        field, its value and what is allowed.
    """

    duration: float = 20.0
    stroke_length: float = PAPER_STROKE_LENGTH
    end_stop_margin: float = 0.02
    step_positions: tuple = (0.05, 0.07, 0.06, 0.08, 0.065, 0.075, 0.07)
    step_hold_time: float = 1.25
    step_transition_time: float = 0.05
    step_load: float = 4000.0
    chirp_amplitude: float = 2e-3
    chirp_start_frequency: float = 0.5
    chirp_end_frequency: float = 6.0
    chirp_fade_time: float = 0.5

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name != 'step_positions':
                object.__setattr__(self, f.name, check_number(f.name, getattr(self, f.name)))
        if isinstance(self.step_positions, (str, bytes)) or not hasattr(
                self.step_positions, '__len__'):
            raise ScenarioError(f'step_positions = {self.step_positions!r}; allowed: a sequence '
                                f'of at least two positions (m)')
        positions = tuple(check_number(f'step_positions[{i}]', value)
                          for i, value in enumerate(self.step_positions))
        object.__setattr__(self, 'step_positions', positions)
        if self.duration <= 0.0:
            raise ScenarioError(f'duration = {self.duration!r} s; allowed: > 0 s')
        if self.stroke_length <= 0.0:
            raise ScenarioError(f'stroke_length = {self.stroke_length!r} m; allowed: > 0 m')
        if not 0.0 <= self.end_stop_margin < 0.5 * self.stroke_length:
            raise ScenarioError(
                f'end_stop_margin = {self.end_stop_margin!r} m; allowed: >= 0 m and < half the '
                f'stroke ({0.5 * self.stroke_length!r} m)')
        self._check_steps()
        self._check_chirp()

    def _check_steps(self):
        positions = self.step_positions
        if len(positions) < 2:
            raise ScenarioError(f'step_positions = {positions!r}; allowed: at least two '
                                f'positions (m)')
        low, high = self.end_stop_margin, self.stroke_length - self.end_stop_margin
        for i, value in enumerate(positions):
            if not low <= value <= high:
                raise ScenarioError(
                    f'step_positions[{i}] = {value!r} m; allowed: [{low!r}, {high!r}] m (the '
                    f'stroke [0, {self.stroke_length!r}] m less end_stop_margin at each end)')
        for i in range(1, len(positions)):
            if positions[i] == positions[i - 1]:
                raise ScenarioError(f'step_positions[{i}] = {positions[i]!r} m equals the '
                                    f'previous position; allowed: a different position (a step)')
        if self.step_transition_time <= 0.0:
            raise ScenarioError(f'step_transition_time = {self.step_transition_time!r} s; '
                                f'allowed: > 0 s')
        if self.step_hold_time < 4.0 * self.step_transition_time:
            raise ScenarioError(
                f'step_hold_time = {self.step_hold_time!r} s; allowed: at least 4 '
                f'step_transition_time = {4.0 * self.step_transition_time!r} s (the reference '
                f'step, the load rise and the load fall of a hold must not overlap)')

    def _check_chirp(self):
        if self.chirp_amplitude <= 0.0:
            raise ScenarioError(f'chirp_amplitude = {self.chirp_amplitude!r} m; allowed: > 0 m')
        centre = self.step_positions[-1]
        low, high = self.end_stop_margin, self.stroke_length - self.end_stop_margin
        if not (low <= centre - self.chirp_amplitude and centre + self.chirp_amplitude <= high):
            raise ScenarioError(
                f'chirp_amplitude = {self.chirp_amplitude!r} m about step_positions[-1] = '
                f'{centre!r} m leaves [{low!r}, {high!r}] m; allowed: a smaller amplitude')
        if not 0.0 < self.chirp_start_frequency < self.chirp_end_frequency:
            raise ScenarioError(
                f'chirp_start_frequency = {self.chirp_start_frequency!r} Hz, '
                f'chirp_end_frequency = {self.chirp_end_frequency!r} Hz; allowed: '
                f'0 < start < end')
        if self.chirp_fade_time <= 0.0:
            raise ScenarioError(f'chirp_fade_time = {self.chirp_fade_time!r} s; allowed: > 0 s')
        if self.chirp_duration < 2.0 * self.chirp_fade_time:
            raise ScenarioError(
                f'duration = {self.duration!r} s leaves {self.chirp_duration!r} s for the chirp '
                f'after {len(self.step_positions)} steps of step_hold_time = '
                f'{self.step_hold_time!r} s; allowed: at least 2 chirp_fade_time = '
                f'{2.0 * self.chirp_fade_time!r} s, i.e. duration >= '
                f'{self.chirp_start_time + 2.0 * self.chirp_fade_time!r} s')

    @property
    def chirp_start_time(self):
        """End of the steps and start of the chirp (s)."""
        return len(self.step_positions) * self.step_hold_time

    @property
    def chirp_duration(self):
        """Length of the chirp (s)."""
        return self.duration - self.chirp_start_time

    def _steps(self, times):
        """Step part of the reference (m) and its rate (m/s)."""
        positions = self.step_positions
        value = np.full(times.shape, positions[0])
        rate = np.zeros(times.shape)
        for i in range(1, len(positions)):
            start = i * self.step_hold_time
            blend, blend_rate = minimum_jerk(times, start, start + self.step_transition_time)
            value += (positions[i] - positions[i - 1]) * blend
            rate += (positions[i] - positions[i - 1]) * blend_rate
        return value, rate

    def _chirp(self, times):
        """Chirp part of the reference (m) and its rate (m/s); zero outside the chirp."""
        start, end = self.chirp_start_time, self.duration
        fade = self.chirp_fade_time
        fade_in, fade_in_rate = minimum_jerk(times, start, start + fade)
        fade_out, fade_out_rate = minimum_jerk(times, end - fade, end)
        envelope = self.chirp_amplitude * (fade_in - fade_out)
        envelope_rate = self.chirp_amplitude * (fade_in_rate - fade_out_rate)
        # Exponential sweep f(t) = f0 exp((t - start) / span): equal time per octave.
        span = self.chirp_duration / math.log(self.chirp_end_frequency
                                              / self.chirp_start_frequency)
        elapsed = np.clip(times - start, 0.0, self.chirp_duration)
        frequency = self.chirp_start_frequency * np.exp(elapsed / span)
        phase = 2.0 * math.pi * span * (frequency - self.chirp_start_frequency)
        # The envelope is zero outside the chirp, so is the product.
        value = envelope * np.sin(phase)
        rate = (envelope_rate * np.sin(phase)
                + envelope * 2.0 * math.pi * frequency * np.cos(phase))
        return value, rate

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
        steps, _ = self._steps(times)
        chirp, _ = self._chirp(times)
        return as_result(steps + chirp, scalar)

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
        _, steps_rate = self._steps(times)
        _, chirp_rate = self._chirp(times)
        return as_result(steps_rate + chirp_rate, scalar)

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
        force = np.zeros(times.shape)
        hold, transition = self.step_hold_time, self.step_transition_time
        for i in range(1, len(self.step_positions)):
            rise_start = i * hold + 0.5 * hold
            rise, _ = minimum_jerk(times, rise_start, rise_start + transition)
            fall, _ = minimum_jerk(times, (i + 1) * hold - transition, (i + 1) * hold)
            sign = 1.0 if i % 2 else -1.0
            force += sign * self.step_load * (rise - fall)
        return as_result(force, scalar)
