"""Message layouts of the topic contract and their CDR fast path (plain ``struct``, no rclpy).

rclpy converts every taken or published message between its C struct and a Python object,
which costs more per lockstep step than the plant's RK4 step and the fuzzy law together
(benchmark ``graph_codec``). The lockstep topics are therefore taken raw and published as
serialized bytes. The layouts are XCDR1 little endian, as rmw_fastrtps writes them: a 4-byte
encapsulation header, then every primitive aligned to its size counted from the end of that
header; a string is a uint32 length including the terminating NUL, the bytes and the NUL.
Messages of another layout (more joints, another frame_id, big endian) are read through
rclpy.serialization, so any valid message is accepted, only more slowly.
"""
import math
import struct

from ehas_graph.stamps import NANOSECONDS, stamp_to_ns

_CDR_LITTLE_ENDIAN = b'\x00\x01\x00\x00'
_HEADER = 4
#: Fields of sensor_msgs/JointState after the header, in wire order.
JOINT_STATE_FIELDS = ('position', 'velocity', 'effort')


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
    also : str, optional
        A second field that :meth:`read_both` reads from the same decode (``counts[also]``
        must be 1 too).
    """

    def __init__(self, joint, field, counts, also=None):
        self.joint = joint
        self.field = field
        self.also = also
        self._layout = JointStateLayout([joint], counts)
        self._index = self._value_index(field, counts)
        self._also_index = None if also is None else self._value_index(also, counts)

    @staticmethod
    def _value_index(field, counts):
        index = JOINT_STATE_FIELDS.index(field)
        if counts[index] != 1:
            raise ValueError(f'counts = {counts!r}: the {field} field must hold one value')
        return sum(counts[:index])

    def read(self, data):
        """``(header.stamp in ns, value)`` of the joint in serialized JointState ``data``."""
        decoded = self._layout.decode(data)
        if decoded is not None:
            return decoded[0], decoded[1][self._index]
        msg = self._deserialize(data)
        return (stamp_to_ns(msg.header.stamp),
                joint_value(msg.name, getattr(msg, self.field), self.joint))

    def read_both(self, data):
        """``(header.stamp in ns, value, value of the also field)`` from one decode of ``data``."""
        decoded = self._layout.decode(data)
        if decoded is not None:
            return decoded[0], decoded[1][self._index], decoded[1][self._also_index]
        msg = self._deserialize(data)
        return (stamp_to_ns(msg.header.stamp),
                joint_value(msg.name, getattr(msg, self.field), self.joint),
                joint_value(msg.name, getattr(msg, self.also), self.joint))

    @staticmethod
    def _deserialize(data):
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState
        return deserialize_message(data, JointState)


    def problem(self, data):
        """Why serialized JointState ``data`` has no value for the joint (a missing joint or a
        field shorter than the names), or None if it has one (possibly non-finite)."""
        if self._layout.decode(data) is not None:
            return None
        msg = self._deserialize(data)
        names = list(msg.name)
        if self.joint not in names:
            return f'no joint {self.joint!r} (joints {names})'
        values = getattr(msg, self.field)
        if names.index(self.joint) >= len(values):
            return (f'no {self.field} entry for joint {self.joint!r} ({len(values)} entries '
                    f'for joints {names})')
        return None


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
