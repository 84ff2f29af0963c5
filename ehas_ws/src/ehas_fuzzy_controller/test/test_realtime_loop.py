"""The controller's realtime loop without ROS: arming, bumpless start, one law step per fresh
sample, the watchdog's latency and every feedback fault of the reference driver, in closed loop
with the reference driver's emulated cylinder on a simulated clock (exact, no wall time)."""
import math
import random

import numpy as np
import pytest

from ehas_fuzzy_controller.realtime_loop import MAX_ALIGN_PERIODS, MAX_STEP_PERIODS, RealtimeLoop
from ehas_fuzzy_controller.safety import ControllerSettings
from ehas_plant.driver_support import FAULTS, EmulatedCylinder, FeedbackSchedule

#: Gains for the emulated cylinder (5 mm/s per V): test_driver.py's with KP 10 for damping (a
#: 5 mm step settles within 0.1 mm in about 1.2 s).
SETTINGS = ControllerSettings(error_gain=30.0, error_rate_gain=10.0, output_gain=0.2,
                              feedback_timeout=0.05)
PERIOD = SETTINGS.control_period
#: Simulation step (s): the cylinder and the sample schedule advance by this.
FINE = 1e-4
#: Bound of |u| in the first 100 ms after arming 0.15 m from the reference (V): following the
#: 0.01 m/s ramp takes 2 V on this cylinder (5 mm/s per V); docs/driver.md.
ARMING_BOUND = 2.5


class ClosedLoop:
    """Loop + cylinder + driver schedule on one simulated clock (s)."""

    def __init__(self, settings=SETTINGS, position=0.05, reference=0.05, publish_period=1e-3,
                 fault='none', latency=0.0, seed=0):
        self.loop = RealtimeLoop(settings)
        self.cylinder = EmulatedCylinder(position=position)
        self.schedule = FeedbackSchedule(publish_period, fault, seed=seed)
        self.latency = latency
        self.reference = reference
        self.time = 0.0
        self.command = 0.0
        self.in_flight = []
        self.log = []   # (time s, command V, fault)
        self.silent_until = -1.0
        self._next_tick = 0.0

    def run(self, duration):
        end = self.time + duration
        while self.time < end - 1e-12:
            self.time += FINE
            self.cylinder.advance(self.command, FINE)
            now_ns = round(self.time * 1e9)
            if self.time >= self.silent_until:
                for sample in self.schedule.samples(now_ns, self.cylinder.position,
                                                    self.cylinder.stroke):
                    self.in_flight.append((self.time + self.latency(), sample)
                                          if callable(self.latency)
                                          else (self.time + self.latency, sample))
            arrived = [s for s in self.in_flight if s[0] <= self.time + 1e-12]
            self.in_flight = [s for s in self.in_flight if s[0] > self.time + 1e-12]
            for _, (stamp, position) in sorted(arrived):
                self.loop.feedback(stamp, position, self.time)
            if self.time >= self._next_tick - 1e-12:
                self._next_tick += PERIOD
                self.loop.reference(self.reference)
                output = self.loop.tick(self.time)
                self.command = output.command
                self.log.append((self.time, output.command, output.fault))
        return self

    def commands(self, since=0.0):
        return np.array([u for t, u, _ in self.log if t >= since])


def test_disarmed_gives_zero_volts_until_armed():
    loop = ClosedLoop(position=0.1, reference=0.2).run(0.5)
    assert np.all(loop.commands() == 0.0) and not loop.loop.armed
    assert loop.loop.counts.disarmed_periods == len(loop.log)
    armed, message = loop.loop.arm(loop.time)
    assert armed, message
    loop.run(0.5)
    assert np.max(loop.commands(0.5)) > 1.0


@pytest.mark.parametrize('setup, words', [
    (dict(), 'no feedback on actuator/state yet'),
    (dict(feedback=True), 'no reference on scenario/reference yet'),
    (dict(feedback=True, reference=math.nan), 'reference nan m is not finite'),
    (dict(feedback=True, reference=0.1, position=math.nan), 'is not finite'),
    (dict(feedback=True, reference=0.1, position=0.4), 'outside the stroke limits'),
    (dict(feedback=True, reference=0.1, now=0.2), 'no fresh feedback on actuator/state for'),
])
def test_arming_is_refused_without_usable_feedback_and_reference(setup, words):
    loop = RealtimeLoop(SETTINGS)
    if setup.get('feedback'):
        loop.feedback(1, setup.get('position', 0.1), 0.0)
    if 'reference' in setup:
        loop.reference(setup['reference'])
    armed, message = loop.arm(setup.get('now', 0.0))
    assert not armed and words in message and not loop.armed
    assert loop.tick(0.0).command == 0.0


def test_arming_from_015_m_away_is_bumpless():
    # The case: actuator at 0.20 m, reference held at 0.05 m.
    loop = ClosedLoop(position=0.20, reference=0.05).run(0.2)
    armed, _ = loop.loop.arm(loop.time)
    assert armed and loop.loop.ramping
    start = loop.time
    loop.run(0.1)
    first = loop.commands(start)
    assert abs(first[0]) < 1e-12
    assert np.max(np.abs(first)) <= ARMING_BOUND, np.max(np.abs(first))
    # The reference keeps ramping at 0.01 m/s: about 10 mm in the first second, then onward
    # to the scenario, which it reaches and then follows exactly.
    loop.run(0.9)
    assert 0.188 < loop.cylinder.position < 0.192
    loop.run(15.0)
    assert not loop.loop.ramping
    assert abs(loop.cylinder.position - 0.05) < 1e-3
    # The ramp's arrival at the scenario is a small step of the reference's rate, no more.
    assert np.max(np.abs(loop.commands())) < 0.5 * SETTINGS.output_limit


def test_without_the_ramp_the_same_start_saturates():
    # What the ramp prevents: the bare law 0.15 m from the reference goes to the limit.
    loop = ClosedLoop(position=0.20, reference=0.05).run(0.2)
    loop.loop.arm(loop.time)
    loop.loop._ramp = None
    loop.run(0.1)
    assert np.min(loop.commands(0.2)) < -3 * ARMING_BOUND


#: The tracking tests' step of the reference (m) from 0.1 m.
TARGET = 0.105


def _tracking_loop(duration=0.3, **kwargs):
    # Armed at 0.1 m, then a 5 mm step; after 0.3 s the piston is still moving.
    loop = ClosedLoop(position=0.10, reference=0.10, **kwargs).run(0.1)
    assert loop.loop.arm(loop.time)[0]
    loop.reference = TARGET
    return loop.run(duration)


def _settled(loop):
    return abs(loop.cylinder.position - TARGET) < 3e-4


@pytest.mark.parametrize('silence', [0.005, 0.015, 0.03, 0.045])
def test_a_silence_below_the_timeout_holds_the_command(silence):
    loop = _tracking_loop()
    steps = loop.loop.counts.law_steps
    before = loop.log[-1][1]
    assert abs(before) > 0.1
    loop.silent_until = loop.time + silence
    start = loop.time
    loop.run(silence)
    held = loop.commands(start + 1e-9)
    # Hold rule: exactly the last command, and no law step without a fresh sample.
    assert np.all(held == before) and loop.loop.armed
    assert loop.loop.counts.law_steps == steps
    assert loop.loop.counts.late_samples >= round(silence / PERIOD) - 1
    # The first step after the silence integrates at most MAX_STEP_PERIODS periods: no jump
    # beyond the law's own slew over them.
    loop.silent_until = 0.0
    resumed, steps_before = loop.time, loop.loop.counts.law_steps
    loop.run(2.5 * PERIOD)
    assert loop.loop.counts.law_steps > steps_before
    bound = MAX_STEP_PERIODS * 0.8954 * SETTINGS.output_gain
    assert np.all(np.abs(loop.commands(resumed) - before) <= bound)
    loop.run(0.2)
    assert loop.loop.armed and loop.loop.counts.law_steps > steps + 150


def test_watchdog_disarms_within_timeout_plus_two_periods_and_stays_disarmed():
    loop = _tracking_loop()
    last_sample = loop.time
    loop.silent_until = math.inf
    loop.run(0.2)
    trips = [(t, fault) for t, _, fault in loop.log if fault]
    assert len(trips) == 1 and 'no fresh feedback on actuator/state for' in trips[0][1]
    trips = [trips[0][0]]
    assert trips[0] - last_sample <= SETTINGS.feedback_timeout + 2 * PERIOD
    assert np.all(loop.commands(trips[0]) == 0.0) and not loop.loop.armed
    # Feedback returns: still 0 V until an explicit arm.
    loop.silent_until = 0.0
    loop.run(0.3)
    assert np.all(loop.commands(trips[0]) == 0.0) and not loop.loop.armed
    assert 'no fresh feedback' in loop.loop.disarm_reason
    assert loop.loop.arm(loop.time)[0]


def test_jittery_100_hz_feedback_tracks_without_oscillation():
    rng = random.Random(1)
    loop = _tracking_loop(publish_period=0.01, fault='jitter',
                          latency=lambda: rng.uniform(0.0, 0.004))
    loop.run(2.5)
    # One law step per sample, on the time between the samples: it settles like the 1 kHz
    # loop, and the command stays as small as in the 1 kHz step response.
    assert loop.loop.armed and _settled(loop)
    assert np.max(np.abs(loop.commands())) < 0.3 * SETTINGS.output_limit
    assert loop.loop.counts.law_steps < 0.2 * loop.loop.counts.periods


def test_stepping_on_an_old_sample_drifts():
    # What the hold prevents (the issue's +3.35 -> +9.68 V): the bare law stepped 45 times on
    # the last sample of a moving piston moves the command by about a volt here.
    loop = _tracking_loop()
    law, position = loop.loop.law, loop.loop._newest[1]
    before = loop.log[-1][1]
    for _ in range(45):
        drifted = law.step(loop.reference, position)[0]
    assert abs(drifted - before) > 0.5


@pytest.mark.parametrize('fault', FAULTS)
def test_no_unsafe_command_under_any_feedback_fault(fault):
    loop = _tracking_loop()
    loop.schedule.fault = fault
    start = loop.time
    loop.run(1.5)
    commands = loop.commands(start)
    assert np.all(np.isfinite(commands))
    assert np.max(np.abs(commands)) <= SETTINGS.output_limit
    if fault in ('silence', 'nan', 'out_of_range', 'stale_stamps'):
        # Disarmed at once (bad value) or by the watchdog (no fresh sample), then 0 V.
        trip = next(t for t, _, f in loop.log if t >= start and f)
        assert trip - start <= SETTINGS.feedback_timeout + 2 * PERIOD
        assert np.all(loop.commands(trip) == 0.0) and not loop.loop.armed
    else:
        # Duplicated stamps and jitter are not faults: the loop keeps tracking.
        assert loop.loop.armed and _settled(loop)
    if fault == 'duplicate_stamps':
        assert loop.loop.counts.stale_samples >= 1400


def test_a_message_without_the_position_disarms_naming_what_is_missing():
    loop = RealtimeLoop(SETTINGS)
    loop.feedback(1, 0.1, 0.0)
    loop.reference(0.1)
    assert loop.arm(0.0)[0]
    loop.feedback(2, math.nan, 0.001, "no joint 'piston' (joints ['rod'])")
    output = loop.tick(0.001)
    assert output.command == 0.0 and output.stamp_ns is None and not loop.armed
    assert output.fault == "actuator/state: no joint 'piston' (joints ['rod'])"
    assert loop.arm(0.001) == (False, "not armed: actuator/state: no joint 'piston' "
                                      "(joints ['rod'])")


def test_error_rate_uses_the_time_between_samples():
    loop = RealtimeLoop(SETTINGS.replace(output_gain=1.0))
    loop.feedback(0, 0.1, 0.0)
    loop.reference(0.1)
    assert loop.arm(0.0)[0]
    loop._ramp = None
    assert abs(loop.tick(0.0).command) < 1e-12
    loop.feedback(10_000_000, 0.1005, 0.01)
    ten_ms = loop.tick(0.01).command
    laws = [RealtimeLoop(SETTINGS.replace(output_gain=1.0)).law for _ in range(2)]
    for law in laws:
        law.step(0.1, 0.1)
    assert ten_ms == laws[0].step(0.1, 0.1005, 0.01)[0]
    # With the control period as de's time step the same sample would give another command.
    assert ten_ms != laws[1].step(0.1, 0.1005)[0]


def _stepped_references(loop):
    """The references ``loop``'s law is stepped with, from now on (a list that fills)."""
    stepped, step = [], loop.law.step

    def recording(reference, position, period=None):
        stepped.append(reference)
        return step(reference, position, period)
    loop.law.step = recording
    return stepped


def _first_step_reference(reference, reference_stamp_ns, rate, sample_stamp_ns):
    """The reference the law gets in the first step after arming, on a sample stamped
    ``sample_stamp_ns``."""
    loop = RealtimeLoop(SETTINGS)
    loop.feedback(sample_stamp_ns - 1_000_000, 0.1, 0.0)
    loop.reference(reference, reference_stamp_ns, rate)
    assert loop.arm(0.0)[0]
    loop._ramp = None
    stepped = _stepped_references(loop)
    loop.feedback(sample_stamp_ns, 0.1, 0.001)
    loop.tick(0.001)
    return stepped[0]


@pytest.mark.parametrize('reference_stamp_ns, rate, expected', [
    # 0.6 ms older than the sample, moving at 0.02 m/s: 12 um further at the sample's time.
    (9_400_000, 0.02, 0.1 + 0.02 * 0.6e-3),
    # Newer than the sample (the reference's timer ran after the actuator's): back along it.
    (10_300_000, 0.02, 0.1 - 0.02 * 0.3e-3),
    # Same stamp (the lockstep's case): exactly the reference.
    (10_000_000, 0.02, 0.1),
    # No rate published (a user's reference without velocity): as it is.
    (9_400_000, math.nan, 0.1),
    # An unsynchronised clock, 5 s apart: moved by at most MAX_ALIGN_PERIODS periods.
    (10_000_000 - 5_000_000_000, 0.02, 0.1 + 0.02 * MAX_ALIGN_PERIODS * PERIOD),
    (10_000_000 + 5_000_000_000, -0.02, 0.1 + 0.02 * MAX_ALIGN_PERIODS * PERIOD),
])
def test_the_reference_is_taken_at_the_samples_stamp(reference_stamp_ns, rate, expected):
    got = _first_step_reference(0.1, reference_stamp_ns, rate, 10_000_000)
    assert got == pytest.approx(expected, rel=0, abs=1e-15)


def test_a_reference_without_its_stamp_is_used_as_it_is():
    loop = RealtimeLoop(SETTINGS)
    loop.feedback(0, 0.1, 0.0)
    loop.reference(0.1)
    assert loop.arm(0.0)[0]
    loop._ramp = None
    stepped = _stepped_references(loop)
    loop.feedback(5_000_000, 0.1, 0.005)
    loop.tick(0.005)
    assert stepped == [0.1]


def test_a_ramp_lagging_reference_costs_what_the_alignment_removes():
    # The loop on a ramp reference published 0.5 ms before each sample: aligned, the settled
    # tracking error is the law's own; unaligned, 0.5 ms of the ramp's rate is added to it.
    rate, lag_ns = 0.01, 500_000
    errors = {}
    for aligned in (True, False):
        loop = RealtimeLoop(SETTINGS)
        cylinder = EmulatedCylinder(position=0.1)
        loop.feedback(0, cylinder.position, 0.0)
        loop.reference(0.1, -lag_ns, rate if aligned else math.nan)
        assert loop.arm(0.0)[0]
        loop._ramp = None
        command, tracked = 0.0, []
        for k in range(1, 4001):
            for _ in range(10):
                cylinder.advance(command, PERIOD / 10)
            stamp = k * 1_000_000
            loop.feedback(stamp, cylinder.position, k * PERIOD)
            loop.reference(0.1 + rate * (stamp - lag_ns) * 1e-9, stamp - lag_ns,
                           rate if aligned else math.nan)
            command = loop.tick(k * PERIOD).command
            tracked.append(0.1 + rate * stamp * 1e-9 - cylinder.position)
        errors[aligned] = np.mean(tracked[-1000:])
    assert errors[False] - errors[True] == pytest.approx(rate * lag_ns * 1e-9, rel=0.05)


def test_every_disarm_names_its_cause_and_only_faults_count():
    loop = RealtimeLoop(SETTINGS)
    assert loop.disarm_cause == 'not_armed' and not loop.faulted
    loop.feedback(1, 0.1, 0.0)
    loop.reference(0.1)
    assert loop.arm(0.0)[0] and loop.disarm_cause == ''
    loop.disarm('disarmed on request', 'request')
    assert loop.disarm_cause == 'request' and not loop.faulted and loop.counts.faults == 0
    assert loop.arm(0.0)[0]
    loop.tick(0.2)   # 0.2 s without feedback: the watchdog (feedback_timeout 0.05 s)
    assert loop.disarm_cause == 'watchdog' and loop.faulted and loop.counts.faults == 1
    assert 'feedback_timeout' in loop.disarm_reason
    loop.feedback(2, 0.1, 0.2)
    assert loop.arm(0.2)[0]
    loop.reference(math.nan)
    loop.tick(0.201)
    assert loop.disarm_cause == 'reference' and loop.counts.faults == 2
    with pytest.raises(ValueError, match="disarm cause 'typo' is not allowed"):
        loop.disarm('x', 'typo')


def test_rearm_keeps_a_disarmed_loop_disarmed_and_names_a_refusal():
    loop = RealtimeLoop(SETTINGS)
    loop.feedback(1, 0.1, 0.0)
    loop.reference(0.1)
    armed, message = loop.rearm(0.0)
    assert not armed and 'still disarmed' in message and loop.disarm_cause == 'not_armed'
    assert loop.arm(0.0)[0]
    assert loop.rearm(0.01)[0]
    armed, message = loop.rearm(1.0)   # the newest sample is 1 s old
    assert not armed and 'no fresh feedback' in message
    assert loop.disarm_cause == 'watchdog' and loop.counts.faults == 1
