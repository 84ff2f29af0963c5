"""QoS profiles in rosbag2's YAML form (metadata version 9, Jazzy) and rosbag2's adaptation rules.

A channel's ``offered_qos_profiles`` is the YAML dump of a list with one entry per publisher seen
on the topic: ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
``liveliness``, ``liveliness_lease_duration`` (each duration as ``{sec, nsec}``) and
``avoid_ros_namespace_conventions``; policies are rmw's strings (``keep_last``, ``reliable``,
``transient_local``, ``automatic``, ...).
"""
import yaml
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from .errors import BagError

_POLICIES = {
    'history': HistoryPolicy,
    'reliability': ReliabilityPolicy,
    'durability': DurabilityPolicy,
    'liveliness': LivelinessPolicy,
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
_NS_PER_S = 1_000_000_000
# rosbag2's default request and offer (rclcpp::QoS(10)): keep_last 10, reliable, volatile.
DEFAULT_DEPTH = 10


def _duration_dict(duration):
    nanoseconds = duration.nanoseconds
    return {'sec': nanoseconds // _NS_PER_S, 'nsec': nanoseconds % _NS_PER_S}


def profile_to_dict(profile):
    """Return one profile as rosbag2 encodes it (field order of ``rmw_qos_profile_t``)."""
    entry = {}
    entry['history'] = HistoryPolicy(profile.history).short_key
    entry['depth'] = int(profile.depth)
    entry['reliability'] = ReliabilityPolicy(profile.reliability).short_key
    entry['durability'] = DurabilityPolicy(profile.durability).short_key
    entry['deadline'] = _duration_dict(profile.deadline)
    entry['lifespan'] = _duration_dict(profile.lifespan)
    entry['liveliness'] = LivelinessPolicy(profile.liveliness).short_key
    entry['liveliness_lease_duration'] = _duration_dict(profile.liveliness_lease_duration)
    entry['avoid_ros_namespace_conventions'] = bool(profile.avoid_ros_namespace_conventions)
    return entry


def profiles_to_yaml(profiles):
    """Serialise QoS profiles to the ``offered_qos_profiles`` YAML string.

    Parameters
    ----------
    profiles : sequence of rclpy.qos.QoSProfile

    Returns
    -------
    str
        Block-style YAML list, or ``''`` for no profiles (what rosbag2 writes then).
    """
    if not profiles:
        return ''
    return yaml.safe_dump([profile_to_dict(p) for p in profiles], sort_keys=False,
                          default_flow_style=False)


def _policy(kind, value, where):
    enum = _POLICIES[kind]
    try:
        if isinstance(value, int) and not isinstance(value, bool):
            return enum(value)
        return enum.get_from_short_key(str(value))
    except (KeyError, ValueError) as error:
        allowed = [member.short_key for member in enum]
        raise BagError(f'{where}: {kind} {value!r} is not a QoS policy; allowed: {allowed} '
                       'or their integer values') from error


def _duration(value, kind, where):
    if not isinstance(value, dict) or set(value) != {'sec', 'nsec'}:
        raise BagError(f'{where}: {kind} {value!r} is not a duration; allowed: {{sec, nsec}}')
    return Duration(nanoseconds=int(value['sec']) * _NS_PER_S + int(value['nsec']))


def profiles_from_yaml(text, where='offered_qos_profiles'):
    """Parse an ``offered_qos_profiles`` string into QoS profiles.

    Accepts policy strings (metadata version 9) and the integer enums of older bags.
    """
    if not text or not text.strip():
        return []
    try:
        entries = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise BagError(f'{where}: not valid YAML ({error})') from error
    if not isinstance(entries, list):
        raise BagError(f'{where}: expected a YAML list of QoS profiles, got '
                       f'{type(entries).__name__}')
    profiles = []
    for entry in entries:
        if not isinstance(entry, dict):
            raise BagError(f'{where}: QoS profile {entry!r} is not a mapping')
        kwargs = {kind: _policy(kind, entry[kind], where) for kind in _POLICIES if kind in entry}
        kwargs.update({kind: _duration(entry[kind], kind, where) for kind in _DURATIONS
                       if kind in entry})
        kwargs['depth'] = int(entry.get('depth', DEFAULT_DEPTH))
        if 'avoid_ros_namespace_conventions' in entry:
            kwargs['avoid_ros_namespace_conventions'] = bool(
                entry['avoid_ros_namespace_conventions'])
        profiles.append(QoSProfile(**kwargs))
    return profiles


def request_for_offers(offered, depth=DEFAULT_DEPTH):
    """QoS a recorder requests so that it matches every publisher (rosbag2's rule).

    Reliable only if every publisher offers reliable, transient_local only if every publisher
    offers it (then latched samples are received); otherwise best_effort / volatile, which match
    any publisher. ``depth`` is the keep_last depth of the subscription queue.
    """
    request = QoSProfile(depth=depth)
    if not offered:
        return request
    if all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered):
        request.reliability = ReliabilityPolicy.RELIABLE
    else:
        request.reliability = ReliabilityPolicy.BEST_EFFORT
    if all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered):
        request.durability = DurabilityPolicy.TRANSIENT_LOCAL
    else:
        request.durability = DurabilityPolicy.VOLATILE
    return request


def offer_for_recorded(recorded, depth=DEFAULT_DEPTH):
    """QoS a player offers for a topic, from the profiles recorded for it (rosbag2's rule).

    If all recorded publishers agree on the policies that affect matching, their profile is
    offered (keep_last ``depth``); otherwise the default reliable/volatile offer.
    """
    if not recorded:
        return QoSProfile(depth=depth)
    first = recorded[0]
    same = all(
        p.reliability == first.reliability and p.durability == first.durability
        and p.deadline == first.deadline and p.liveliness == first.liveliness
        and p.liveliness_lease_duration == first.liveliness_lease_duration
        for p in recorded[1:])
    if not same:
        return QoSProfile(depth=depth)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=first.reliability, durability=first.durability,
        deadline=first.deadline, lifespan=first.lifespan, liveliness=first.liveliness,
        liveliness_lease_duration=first.liveliness_lease_duration,
        avoid_ros_namespace_conventions=first.avoid_ros_namespace_conventions)
