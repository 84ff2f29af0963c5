"""ROS 2 node ``reference_driver``: the whole driver contract of docs/driver.md in one small node.

A driver author replaces :class:`~ehas_plant.driver_support.EmulatedCylinder` by the real valve
output and position sensor; everything else is what a driver must do:

* publish ``actuator/state`` (``piston``: position m, velocity m/s; effort empty without
  pressure sensors) stamped with the time the position was sampled, reliable keep_last 10;
* subscribe ``actuator/valve_command`` best effort with depth 1 (only the newest command
  matters; a reliable deep reader would replay a backlog after a stall), apply the newest
  finite command and close the valve (0 V) when none arrived for ``command_timeout``;
* report on ``/diagnostics`` the latency of the commands it applied (from the stamp of the
  sample a command answers, and from its arrival, to its application) and its scheduling;
* nothing else: no services, no ``/clock``, no ``episode/status``.

For the tests it can misbehave on purpose (parameter ``fault``: silence, NaN, out of range,
stale or duplicated stamps, jittered intervals; ``driver_support.FAULTS``). Run with::

    python -m ehas_plant.reference_driver --ros-args \
        --params-file ehas_ws/src/ehas_plant/config/reference_driver.yaml
"""
import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ehas_graph import contract
from ehas_graph.accounting import CommandLatency
from ehas_graph.diagnostics import DiagnosticsReporter
from ehas_graph.parameters import FieldSpec, SettingsBinding, declare, freeze_time_base
from ehas_graph.node_help import NodeUsage
from ehas_graph.runtime import apply_scheduling, declare_scheduling, run_node
from ehas_plant.driver_support import FAULTS, EmulatedCylinder, FeedbackSchedule
from ehas_plant.errors import PlantError

#: The driver's own loop period (s): the cylinder is integrated and samples are due-checked at
#: this rate, whatever ``publish_rate`` is.
TICK_PERIOD = 1e-3
THROTTLE = 1.0

PARAMETERS = (
    FieldSpec('velocity_gain', 'emulated cylinder: steady piston speed per valve volt', 'm/s/V',
              1e-6, 10.0, read_only=True),
    FieldSpec('time_constant', 'emulated cylinder: velocity lag', 's', 1e-4, 10.0,
              read_only=True),
    FieldSpec('stroke', 'emulated cylinder: usable stroke', 'm', 1e-3, 10.0, read_only=True),
    FieldSpec('initial_position', 'emulated cylinder: position at start-up', 'm', 0.0, 10.0,
              read_only=True),
    FieldSpec('publish_rate', 'actuator/state samples per second', 'Hz', 1.0, 1000.0),
    FieldSpec('command_timeout', 'valve closed (0 V) when no command arrived for this long', 's',
              1e-3, 10.0),
    FieldSpec('fault', 'injected feedback fault', choices=FAULTS),
    FieldSpec('jitter', "relative interval jitter of the 'jitter' fault", '', 0.0, 1.0),
)
DEFAULTS = dict(velocity_gain=0.005, time_constant=0.02, stroke=0.3, initial_position=0.05,
                publish_rate=1000.0, command_timeout=0.1, fault='none', jitter=0.5)


class ReferenceDriver(Node):
    """Emulated actuator behind the driver contract (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('reference_driver', **kwargs)
        # Always realtime: its stamps come from the node clock, as a driver's do.
        freeze_time_base(self)
        values = declare(self, PARAMETERS, DEFAULTS)
        # A driver's loop is as time-critical as the controller's (docs/driver.md).
        self.scheduling = apply_scheduling(self, declare_scheduling(self))
        self.cylinder = EmulatedCylinder(values['velocity_gain'], values['time_constant'],
                                         values['stroke'], values['initial_position'])
        self.values = values
        self.schedule = self._schedule(values)
        self._binding = SettingsBinding(self, [spec.name for spec in PARAMETERS],
                                        self._validate, self._apply, (PlantError,))
        self.command = 0.0
        self._last_command = None
        self._closed = True
        self._last_tick = time.monotonic()
        #: The applied commands' latencies since start-up (a driver has no episodes).
        self.latency = CommandLatency()
        self._state_publisher = self.create_publisher(
            JointState, contract.STATE_TOPIC,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.create_subscription(JointState, contract.VALVE_COMMAND_TOPIC, self._on_command,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        # No pressure sensors here: effort stays empty, as the contract allows.
        self._message = JointState(name=[contract.PISTON_JOINT], position=[0.0], velocity=[0.0])
        self.create_timer(TICK_PERIOD, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics = DiagnosticsReporter(self, self._report)
        #: Logged by run_node once the command line is checked (never by a refused node).
        self.ready_message = (f'reference driver ready at {self.cylinder.position} m '
                              f'({values["publish_rate"]} Hz, fault {values["fault"]!r})')

    @staticmethod
    def _schedule(values):
        return FeedbackSchedule(1.0 / values['publish_rate'], values['fault'], values['jitter'])

    def _validate(self, changes):
        values = {**self.values, **changes}
        return values, self._schedule(values)

    def _apply(self, configuration, changes):
        self.values, self.schedule = configuration
        self.get_logger().info(f'parameters {changes} applied')

    def _on_command(self, msg):
        command = msg.effort[0] if len(msg.effort) == 1 else math.nan
        if not math.isfinite(command) or list(msg.name) != [contract.VALVE_JOINT]:
            self.get_logger().error(f'actuator/valve_command {list(msg.name)} {list(msg.effort)}'
                                    f' is not one finite servo_valve effort; ignored',
                                    throttle_duration_sec=THROTTLE)
            return
        self.command = command
        self._last_command = time.monotonic()
        self.latency.received(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                              time.monotonic_ns())

    def _report(self):
        level = 'WARN' if self._closed else 'OK'
        message = ('valve closed: no actuator/valve_command within command_timeout'
                   if self._closed else 'applying the valve command')
        return level, message, {'scheduling': self.scheduling, 'fault': self.values['fault'],
                                **self.latency.fields()}

    def _tick(self):
        tick_ns = time.monotonic_ns()
        now = tick_ns * 1e-9
        elapsed, self._last_tick = now - self._last_tick, now
        timed_out = (self._last_command is None
                     or now - self._last_command > self.values['command_timeout'])
        if timed_out and not self._closed:
            self.get_logger().warning(
                f'no actuator/valve_command for {self.values["command_timeout"]} s: valve closed '
                f'(last command {self.command} V)')
        self._closed = timed_out
        self.cylinder.advance(0.0 if timed_out else self.command, elapsed)
        if not timed_out:
            self.latency.applied(self.get_clock().now().nanoseconds, tick_ns)
        for stamp_ns, position in self.schedule.samples(self.get_clock().now().nanoseconds,
                                                        self.cylinder.position,
                                                        self.cylinder.stroke):
            self._message.header.stamp.sec, nanoseconds = divmod(stamp_ns, 1_000_000_000)
            self._message.header.stamp.nanosec = nanoseconds
            self._message.position[0] = position
            self._message.velocity[0] = self.cylinder.velocity
            self._state_publisher.publish(self._message)


#: What ``reference_driver --help`` says besides the parameters.
USAGE = NodeUsage('ehas_plant', 'reference_driver', 'ehas_plant.reference_driver',
                  'the driver contract of docs/driver.md around an emulated valve-cylinder, with '
                  'injectable feedback faults (realtime mode, in the plant\'s place)',
                  'reference_driver', ('docs/driver.md',))


def main(args=None):
    """Run the node until SIGINT/SIGTERM (the valve closes with the process)."""
    return run_node('reference_driver', ReferenceDriver, (PlantError,), args=args, usage=USAGE)


if __name__ == '__main__':
    sys.exit(main())
