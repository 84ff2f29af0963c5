"""Shared helpers of the three graph nodes: stamps, lockstep buffers, CDR codecs, loops, main().

The load profile package owns the episode time base and imports neither the plant nor the
controller, so both depend on this module (docs/architecture.md) and the node layer has one
implementation of each helper. Importing it needs no rclpy: the stamps and the buffer are plain
Python (tested without ROS), the CDR codecs plain ``struct`` (tested against rclpy's serializer,
which they fall back to for messages of another layout); the loops, descriptors and
:func:`run_node` import rclpy when they are called.
"""
import gc
import math
import os
import signal
import struct
import sys
import time

#: Time modes of every node (parameter ``time_mode``, docs/interfaces.md).
TIME_MODES = ('sim', 'realtime')
#: Stamp-keyed samples kept at most before old ones are pruned (4x the largest lookahead window
#: of the load profile, docs/interfaces.md); also the depth of the lookahead subscriptions.
DEFAULT_BUFFER_CAPACITY = 1000
NANOSECONDS = 1_000_000_000


def stamp_to_ns(stamp):
    """Integer nanoseconds of a builtin_interfaces/Time-like ``stamp`` (``sec``, ``nanosec``)."""
    return stamp.sec * NANOSECONDS + stamp.nanosec


def set_stamp(stamp, nanoseconds):
    """Write integer ``nanoseconds`` into a builtin_interfaces/Time-like ``stamp``."""
    stamp.sec, stamp.nanosec = divmod(nanoseconds, NANOSECONDS)


def joint_value(names, values, joint):
    """Value of ``joint`` in a JointState field (``names`` parallel to ``values``); NaN if absent.

    A missing joint or a field shorter than the name list reads as NaN, which the safety layer
    refuses like any other non-finite feedback.
    """
    if names and names[0] == joint:
        index = 0
    else:
        try:
            index = list(names).index(joint)
        except ValueError:
            return math.nan
    return float(values[index]) if index < len(values) else math.nan


class StampBuffer:
    """Samples keyed by their stamp (integer ns), each served exactly once, in stamp order.

    A sample whose stamp is not newer than the last served one is stale (left over from an
    aborted episode) and refused; a second sample with a stamp already buffered is a duplicate
    and refused. Nothing is ever served for a stamp other than its own.

    Parameters
    ----------
    capacity : int
        Buffered samples beyond which those older than the served stamp are pruned.
    """

    def __init__(self, capacity=DEFAULT_BUFFER_CAPACITY):
        self.capacity = capacity
        self._samples = {}
        self.last_served = None

    def __len__(self):
        return len(self._samples)

    def __contains__(self, stamp):
        return stamp in self._samples

    def put(self, stamp, value):
        """Buffer ``value`` for ``stamp`` (ns); return None, or why it was refused."""
        if self.last_served is not None and stamp <= self.last_served:
            return (f'stale sample stamped {stamp} ns (already served up to '
                    f'{self.last_served} ns)')
        if stamp in self._samples:
            return f'duplicate sample stamped {stamp} ns'
        self._samples[stamp] = value
        return None

    def get(self, stamp):
        """The sample buffered for ``stamp`` (ns) without serving it, or None."""
        return self._samples.get(stamp)

    def take(self, stamp):
        """Remove and return the sample stamped ``stamp`` (ns), or None if it has not arrived."""
        value = self._samples.pop(stamp, None)
        if value is None:
            return None
        self.last_served = stamp
        if len(self._samples) > self.capacity:
            self._samples = {s: v for s, v in self._samples.items() if s > stamp}
        return value

    def oldest(self):
        """Smallest buffered stamp (ns), or None if the buffer is empty."""
        return min(self._samples) if self._samples else None

    def clear(self):
        """Forget all samples and the served stamp (a reset)."""
        self._samples.clear()
        self.last_served = None


# --- CDR codecs of the lockstep messages -------------------------------------------------------
#
# rclpy converts every taken or published message between its C struct and a Python object,
# which costs more per lockstep step than the plant's RK4 step and the fuzzy law together
# (docs/interfaces.md, measurements). The lockstep topics are therefore taken raw and published
# as serialized bytes. The layouts are XCDR1 little endian, as rmw_fastrtps writes them: a 4-byte
# encapsulation header, then every primitive aligned to its size counted from the end of that
# header; a string is a uint32 length including the terminating NUL, the bytes and the NUL.
# Messages of another layout (more joints, another frame_id, big endian) are read through
# rclpy.serialization, so any valid message is accepted, only more slowly.

_CDR_LITTLE_ENDIAN = b'\x00\x01\x00\x00'
_HEADER = 4
#: Joint names of the topic contract (docs/architecture.md): the rod on actuator/state,
#: scenario/reference and scenario/load (frame_id), the valve on actuator/valve_command.
PISTON_JOINT = 'piston'
VALVE_JOINT = 'servo_valve'
#: Fields of sensor_msgs/JointState after the header, in wire order.
JOINT_STATE_FIELDS = ('position', 'velocity', 'effort')


def _align(offset, size):
    return offset + (-(offset - _HEADER) % size)


class _FixedLayout:
    """One ``struct`` over a whole message of fixed layout: encapsulation, stamp, then items.

    Padding is ``x`` (written as zeros, skipped on reading: rclpy's serializer leaves it
    uninitialised). Constants (string lengths and bytes, sequence counts) are checked on reading,
    so a message of another layout is recognised and refused.
    """

    def __init__(self):
        self._format = ['<4siI']
        self._constants = []
        self._offset = _HEADER + 8
        self._items = 3

    def _add(self, code, size, alignment, items=1):
        padding = _align(self._offset, alignment) - self._offset
        self._format.append(f'{padding}x{code}')
        self._offset += padding + size
        self._items += items
        return self._items - items

    def _add_constant(self, code, size, alignment, value):
        self._constants.append((self._add(code, size, alignment), value))

    def _add_string(self, text):
        encoded = text.encode() + b'\x00'
        self._add_constant('I', 4, 4, len(encoded))
        self._add_constant(f'{len(encoded)}s', len(encoded), 1, encoded)

    def _finish(self):
        self._struct = struct.Struct(''.join(self._format))

    def _pack(self, stamp_ns, values):
        sec, nanosec = divmod(stamp_ns, NANOSECONDS)
        return self._struct.pack(_CDR_LITTLE_ENDIAN, sec, nanosec, *values)

    def _unpack(self, data):
        if len(data) < self._struct.size or data[:_HEADER] != _CDR_LITTLE_ENDIAN:
            return None
        unpacked = self._struct.unpack_from(data)
        for index, value in self._constants:
            if unpacked[index] != value:
                return None
        return unpacked


class JointStateLayout(_FixedLayout):
    """sensor_msgs/JointState of one layout (frame_id, names, field lengths) as CDR bytes.

    Everything but the stamp and the values is laid out once, so :meth:`encode` and
    :meth:`decode` are one ``struct`` call each (under 1 us, against 4-11 us for rclpy's
    message conversion; benchmark ``graph_codec``). :meth:`encode` gives bytes that
    ``rclpy.serialization`` deserializes to the same message (tested) and that
    ``Publisher.publish`` sends as they are.

    Parameters
    ----------
    names : sequence of str
        Joint names.
    counts : tuple of int
        Lengths of ``position``, ``velocity``, ``effort`` (0: empty).
    frame_id : str
        ``header.frame_id``.
    """

    def __init__(self, names, counts, frame_id=''):
        super().__init__()
        self._add_string(frame_id)
        self._add_constant('I', 4, 4, len(names))
        for name in names:
            self._add_string(name)
        self.counts = tuple(counts)
        self._value_slices = []
        for count in self.counts:
            self._add_constant('I', 4, 4, count)
            if count:
                first = self._add(f'{count}d', 8 * count, 8, count)
                self._value_slices.append(slice(first, first + count))
        self._finish()
        # Frame and names: the constants before the three counts.
        self._prefix = [value for _, value in self._constants[:-len(self.counts)]]
        self.n_values = sum(self.counts)

    def encode(self, stamp_ns, *values):
        """CDR bytes of the message stamped ``stamp_ns`` (ns) with ``values``: the position,
        then the velocity, then the effort entries (``n_values`` floats, SI units)."""
        arguments = list(self._prefix)
        start = 0
        for count in self.counts:
            arguments.append(count)
            arguments.extend(values[start:start + count])
            start += count
        return self._pack(stamp_ns, arguments)

    def decode(self, data):
        """``(stamp_ns, values)`` of serialized JointState ``data`` if it has this layout, else
        None. ``values`` is a tuple ordered as in :meth:`encode`."""
        unpacked = self._unpack(data)
        if unpacked is None:
            return None
        values = ()
        for run in self._value_slices:
            values += unpacked[run]
        return unpacked[1] * NANOSECONDS + unpacked[2], values


class WrenchStampedLayout(_FixedLayout):
    """geometry_msgs/WrenchStamped with one ``header.frame_id`` as CDR bytes (see
    :class:`JointStateLayout`)."""

    def __init__(self, frame_id=''):
        super().__init__()
        self._add_string(frame_id)
        self._wrench = self._add('6d', 48, 8, 6)
        self._finish()
        self._prefix = [value for _, value in self._constants]

    def encode(self, stamp_ns, force, torque=(0.0, 0.0, 0.0)):
        """CDR bytes stamped ``stamp_ns`` (ns) with ``force`` (N) and ``torque`` (N m), each
        (x, y, z)."""
        return self._pack(stamp_ns, [*self._prefix, *force, *torque])

    def decode(self, data):
        """``(stamp_ns, (fx, fy, fz, tx, ty, tz))`` of ``data`` if it has this layout, else
        None."""
        unpacked = self._unpack(data)
        if unpacked is None:
            return None
        return (unpacked[1] * NANOSECONDS + unpacked[2],
                unpacked[self._wrench:self._wrench + 6])


class JointReader:
    """Reads ``(stamp_ns, value)`` of one joint in one JointState field from CDR bytes.

    Messages with exactly that joint and the expected field lengths take the fast path; any
    other valid JointState is deserialized by rclpy and searched with :func:`joint_value`
    (NaN if the joint or its entry is missing).

    Parameters
    ----------
    joint : str
        Joint name.
    field : str
        One of :data:`JOINT_STATE_FIELDS`.
    counts : tuple of int
        Field lengths of the expected publisher (``counts[field]`` must be 1).
    """

    def __init__(self, joint, field, counts):
        self.joint = joint
        self.field = field
        self._layout = JointStateLayout([joint], counts)
        index = JOINT_STATE_FIELDS.index(field)
        if counts[index] != 1:
            raise ValueError(f'counts = {counts!r}: the {field} field must hold one value')
        self._index = sum(counts[:index])

    def read(self, data):
        """``(header.stamp in ns, value)`` of the joint in serialized JointState ``data``."""
        decoded = self._layout.decode(data)
        if decoded is not None:
            return decoded[0], decoded[1][self._index]
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState
        msg = deserialize_message(data, JointState)
        return (stamp_to_ns(msg.header.stamp),
                joint_value(msg.name, getattr(msg, self.field), self.joint))


def read_force_x(data, layout):
    """``(header.stamp in ns, wrench.force.x in N)`` of serialized WrenchStamped ``data``;
    ``layout`` (a :class:`WrenchStampedLayout`) is the fast path."""
    decoded = layout.decode(data)
    if decoded is not None:
        return decoded[0], decoded[1][0]
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message
    msg = deserialize_message(data, WrenchStamped)
    return stamp_to_ns(msg.header.stamp), msg.wrench.force.x


_CLOCK = struct.Struct('<4siI')


def encode_clock(stamp_ns):
    """CDR bytes of a rosgraph_msgs/Clock at ``stamp_ns`` (ns)."""
    sec, nanosec = divmod(stamp_ns, NANOSECONDS)
    return _CLOCK.pack(_CDR_LITTLE_ENDIAN, sec, nanosec)


def decode_clock(data):
    """Time (ns) of a serialized rosgraph_msgs/Clock."""
    if len(data) >= _CLOCK.size and data[:_HEADER] == _CDR_LITTLE_ENDIAN:
        _, sec, nanosec = _CLOCK.unpack_from(data)
        return sec * NANOSECONDS + nanosec
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    return stamp_to_ns(deserialize_message(data, Clock).clock)


# --- loops --------------------------------------------------------------------------------------

def _subscription_handles(polled):
    return [(sub.handle, sub.msg_type, sub.raw, callback) for sub, callback in polled]


def _drain(entries):
    """Take every available message of ``entries`` and pass it to its callback; True if any."""
    took = False
    for handle, msg_type, raw, callback in entries:
        while True:
            taken = handle.take_message(msg_type, raw)
            if taken is None:
                break
            callback(taken[0])
            took = True
    return took


def spin_lockstep(executor, polled, is_hot, lookahead=(), service_interval=0.02,
                  spin_budget=3e-3, idle_timeout=0.1):
    """Spin until interrupted; while lockstep traffic flows, take its messages directly.

    rclpy's executor costs a few hundred microseconds per message (docs/interfaces.md,
    measurements), more than the whole lockstep budget of a control period. While ``is_hot()``
    this loop instead takes every available message of the lockstep subscriptions with
    ``take_message``, polls for up to ``spin_budget`` seconds (yielding the CPU between polls),
    and then blocks in a wait set on just those subscriptions, so a slow peer costs no CPU. A
    process confined to one CPU never polls: it would only take that CPU from the peer it waits
    for. Services, parameters and timers are still served through the executor, every
    ``service_interval`` seconds while hot and continuously while idle.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    polled : list of (subscription, callback)
        Lockstep subscriptions and the callbacks they were created with (the executor may also
        deliver to the same callbacks).
    is_hot : callable
        Returns True while the node expects lockstep messages.
    lookahead : list of (subscription, callback, is_needed)
        Subscriptions whose samples usually arrive ahead of their step (the load profile's
        reference and load): drained on every pass like ``polled``, but waited for only while
        ``is_needed()`` returns True (a step waits for a sample not yet here). Waking up for
        each early sample would cost a context switch and a pass of this loop per sample.
    service_interval : float
        Wall seconds between executor passes while hot (bounds the delay of a parameter change
        or a service call during an episode). One pass costs up to about 1 ms on a loaded
        2-core machine, during which no lockstep message is taken; 20 ms keeps that near 5 %.
    spin_budget : float
        Seconds of polling before blocking. The wait set wakes about 100 us later than a poll
        when the peer runs on another CPU, so 3 ms covers nearly every step of a loaded
        machine; 0 blocks at once (a node off the critical path).
    idle_timeout : float
        Executor wait (s) while not hot; bounds the reaction to a signal.
    """
    # The low-level wait set is what rclpy.wait_for_message uses; the executor's would add the
    # node's services and timers to every wait.
    from rclpy.impl.implementation_singleton import rclpy_implementation
    wait_set = rclpy_implementation.WaitSet(len(polled) + len(lookahead), 0, 0, 0, 0, 0,
                                            executor.context.handle)
    handles = _subscription_handles(polled)
    ahead = [(sub.handle, sub.msg_type, sub.raw, callback, is_needed)
             for sub, callback, is_needed in lookahead]
    everything = handles + [entry[:4] for entry in ahead]
    monotonic = time.monotonic
    sched_yield = os.sched_yield
    next_service = 0.0
    budget = spin_budget
    while executor.context.ok():
        if not is_hot():
            executor.spin_once(timeout_sec=idle_timeout)
            # Checked per episode: a launcher may pin the process after it started.
            budget = 0.0 if len(os.sched_getaffinity(0)) == 1 else spin_budget
            continue
        now = monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = monotonic() + service_interval
        spin_until = now + budget
        while True:
            if _drain(everything):
                if not budget:
                    # Blocking: the wait set returns at once if more arrived meanwhile, which
                    # costs less than another pass of takes that usually find nothing.
                    break
                spin_until = monotonic() + budget
                continue
            now = monotonic()
            if now >= spin_until or now >= next_service or not is_hot():
                break
            # On 2 cores both peers poll; yielding lets the DDS receive threads (and the peer)
            # run instead of waiting for the end of a time slice.
            sched_yield()
        if now < next_service and is_hot():
            wait_set.clear_entities()
            for handle, _, _, _ in handles:
                wait_set.add_subscription(handle)
            for handle, _, _, _, is_needed in ahead:
                if is_needed():
                    wait_set.add_subscription(handle)
            wait_set.wait(int((next_service - now) * 1e9))


def spin_periodic(executor, period, polled, on_tick, service_interval=0.005):
    """Spin until interrupted, calling ``on_tick()`` every ``period`` seconds (realtime mode).

    A deadline loop on the monotonic clock instead of an executor timer: rclpy's executor costs a
    few hundred microseconds per timer or subscription callback, which at 1 kHz would take most
    of a core per node. Before each tick the subscriptions in ``polled`` are drained with
    ``take_message`` (so the tick sees the newest samples); services, parameters and timers are
    served through the executor every ``service_interval`` seconds. Ticks are scheduled at
    ``t_0 + n period``; after an overrun the missed ticks are skipped, not made up in a burst.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    period : float
        Tick period (s), > 0.
    polled : list of (subscription, callback)
        Subscriptions to drain before each tick and the callbacks they were created with.
    on_tick : callable
        Called once per period.
    service_interval : float
        Wall seconds between executor passes.
    """
    handles = _subscription_handles(polled)
    next_tick = time.monotonic()
    next_service = next_tick
    while executor.context.ok():
        now = time.monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = now + service_interval
            now = time.monotonic()
        if now < next_tick:
            time.sleep(min(next_tick, next_service) - now)
            continue
        _drain(handles)
        on_tick()
        next_tick += period
        if next_tick < now:
            next_tick += period * math.ceil((now - next_tick) / period)


# --- parameters and main() ----------------------------------------------------------------------

def parameter_descriptor(name, description, unit='', bounds=None, read_only=False,
                         additional_constraints=''):
    """ParameterDescriptor with the unit in the description and an integer or float range.

    Parameters
    ----------
    name, description, unit : str
        ``unit`` is appended to the description in parentheses when not empty.
    bounds : tuple or None
        ``(from, to)``: an IntegerRange if both are int, else a FloatingPointRange; None: no
        range.
    read_only : bool
    additional_constraints : str
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    text = f'{description} ({unit})' if unit else description
    descriptor = ParameterDescriptor(name=name, description=text, read_only=read_only,
                                     additional_constraints=additional_constraints)
    if bounds is not None:
        low, high = bounds
        if isinstance(low, int) and isinstance(high, int):
            descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
    return descriptor


def declare_time_mode(node, description, error_type):
    """Declare the read-only ``time_mode`` parameter of ``node`` and return its value.

    Raises
    ------
    error_type
        If the value is not one of :data:`TIME_MODES`.
    """
    node.declare_parameter('time_mode', 'sim', parameter_descriptor(
        'time_mode', description, read_only=True, additional_constraints=str(TIME_MODES)))
    time_mode = node.get_parameter('time_mode').value
    if time_mode not in TIME_MODES:
        raise error_type(f'time_mode = {time_mode!r} is not allowed; use one of '
                         f'{list(TIME_MODES)}')
    return time_mode


def _raise_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_node(name, make_node, spin, errors, on_shutdown=None, args=None):
    """Run one node in its own executor until SIGINT/SIGTERM (the ``main()`` of every node).

    rclpy's own signal handlers would shut the context down at once, before the node could
    publish its last message (the controller's 0 V, the plant's ``aborted``), so SIGINT and
    SIGTERM raise KeyboardInterrupt instead and ``on_shutdown`` runs while the context is still
    valid.

    Parameters
    ----------
    name : str
        Prefix of the error printed on stderr.
    make_node : callable
        Returns the node (called after ``rclpy.init``).
    spin : callable
        ``spin(node, executor)``: runs until interrupted.
    errors : tuple of type
        Configuration errors of the package: printed on stderr, exit status 1 (rclpy's
        ParameterException is always included).
    on_shutdown : callable or None
        ``on_shutdown(node)`` before the node is destroyed.
    args : list of str or None
        Command line for ``rclpy.init``.

    Returns
    -------
    int
        Exit status: 0, or 1 after a configuration error.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    node = None
    status = 0
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # Full collections scan every object numba, numpy and rclpy created at start-up (tens of
        # milliseconds each, a stalled control period); frozen objects are never scanned again.
        gc.collect()
        gc.freeze()
        spin(node, executor)
    except KeyboardInterrupt:
        pass
    except (*errors, ParameterException) as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            try:
                if on_shutdown is not None:
                    on_shutdown(node)
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return status
