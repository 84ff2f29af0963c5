"""Exact length of a ROS message's CDR serialisation, to trim ``serialize_message``'s output.

rmw_fastrtps' ``rmw_serialize`` (behind ``rclpy.serialization.serialize_message``) returns a
buffer of the *estimated* size, which reserves alignment padding after an empty sequence of
2-, 4- or 8-byte primitives (a JointState without efforts) that the serialiser does not write:
the extra bytes at the end are left over memory. DDS sends the exact length, so a recorded
message has none; readers that check the length (rosbags) reject the longer buffer. The plan of
each message class (one step per field, from its rosidl ``SLOT_TYPES``) is built once.

CDR (XCDR1, as ROS 2 uses it): a 4-byte encapsulation header, then the fields in order, each
primitive aligned to its size relative to the end of the header; strings as uint32 length
(including the terminating NUL) and the bytes; sequences as uint32 count and the elements; a
message without fields as one byte.
"""
from rosidl_parser.definition import (AbstractNestedType, AbstractSequence, AbstractString,
                                      AbstractWString, BasicType, NamespacedType)

ENCAPSULATION_SIZE = 4
_PRIMITIVE_SIZES = {'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1, 'int16': 2,
                    'uint16': 2, 'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8,
                    'double': 8}
_PLANS = {}


class UnsupportedType(Exception):
    """A field type whose CDR size this module does not compute (wstring, long double)."""


def _primitive_size(slot):
    size = _PRIMITIVE_SIZES.get(slot.typename)
    if size is None:
        raise UnsupportedType(slot.typename)
    return size


def _string_step(offset, text):
    return offset + (-offset) % 4 + 5 + len(text.encode('utf-8'))


def _field_step(name, slot):
    """Function ``(message, offset) -> offset after the field`` for one field."""
    if isinstance(slot, AbstractWString):
        raise UnsupportedType('wstring')
    if isinstance(slot, BasicType):
        size = _primitive_size(slot)
        return lambda message, offset: offset + (-offset) % size + size
    if isinstance(slot, AbstractString):
        return lambda message, offset: _string_step(offset, getattr(message, name))
    if isinstance(slot, NamespacedType):
        return lambda message, offset: _size(getattr(message, name), offset)
    if not isinstance(slot, AbstractNestedType):
        raise UnsupportedType(type(slot).__name__)
    counted = isinstance(slot, AbstractSequence)
    item = slot.value_type
    if isinstance(item, AbstractWString):
        raise UnsupportedType('wstring')
    if isinstance(item, BasicType):
        size = _primitive_size(item)

        def element_step(offset, values):
            return offset + (-offset) % size + size * len(values) if len(values) else offset
    elif isinstance(item, AbstractString):
        def element_step(offset, values):
            for text in values:
                offset = _string_step(offset, text)
            return offset
    elif isinstance(item, NamespacedType):
        def element_step(offset, values):
            for element in values:
                offset = _size(element, offset)
            return offset
    else:
        raise UnsupportedType(type(item).__name__)

    def step(message, offset):
        if counted:
            offset += (-offset) % 4 + 4
        return element_step(offset, getattr(message, name))
    return step


def _plan(message_class):
    plan = _PLANS.get(message_class)
    if plan is None:
        fields = message_class.get_fields_and_field_types()
        plan = tuple(_field_step(name, slot)
                     for name, slot in zip(fields, message_class.SLOT_TYPES))
        _PLANS[message_class] = plan
    return plan


def _size(message, offset):
    plan = _plan(type(message))
    if not plan:
        return offset + 1
    for step in plan:
        offset = step(message, offset)
    return offset


def serialized_size(message):
    """Bytes of ``message``'s CDR serialisation, encapsulation header included, no end padding.

    Parameters
    ----------
    message : ROS message
        An instance of a generated rclpy message class.

    Returns
    -------
    int
        Length in bytes.

    Raises
    ------
    UnsupportedType
        A field type not covered (wstring, long double).
    """
    return ENCAPSULATION_SIZE + _size(message, 0)
