"""ROS domains of this host: which are in use, a free one, and the isolated environment of a graph.

Every graph the project starts (tests, demo, benchmarks, ``scripts/run_sim.sh``) runs on its own
``ROS_DOMAIN_ID`` with discovery limited to localhost, so that parallel runs and other users'
ROS graphs on the machine never see each other (docs/interfaces.md).
"""
import os
import socket
import time
from pathlib import Path

from ehas_graph.errors import GraphSetupError

#: Every domain id ROS allows: DDS maps domain d to UDP ports 7400 + 250 d + (0..249), and above
#: 232 they pass 65535 (the ROS 2 "Domain ID" concept page).
MIN_DOMAIN_ID = 0
MAX_DOMAIN_ID = 232
#: Ids chosen automatically: 0 is every install's default; 102..214 put the ports in Linux's
#: ephemeral range (32768..60999), where another program's socket can take them.
AUTOMATIC_DOMAIN_IDS = tuple(range(1, 102)) + tuple(range(215, MAX_DOMAIN_ID + 1))
_DOMAIN_PORT_BASE = 7400
_DOMAIN_PORT_GAIN = 250
#: Highest port of a domain's block that :func:`reserve_domain_id` holds: a user unicast port
#: (7411 + 250 d + 2 p) of a participant index no graph of a few nodes reaches (119; in the top
#: domains, whose blocks pass 65535, the highest odd offset below it).
_RESERVATION_PORT_OFFSET = 249
_MAX_PORT = 65535
#: Fast DDS profile of a realtime graph's node processes: UDP on 127.0.0.1 only, without the
#: shared-memory transport, whose port check can stall a node's publish for 333 ms when a
#: participant joins (docs/interfaces.md, "The 0.33 s stall").
REALTIME_TRANSPORT_PROFILE = Path(__file__).resolve().with_name('realtime_transport.xml')
#: The variables by which a Fast DDS profile is given (2.x; 3.x reads the second).
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
_FAST_DDS_RMW = 'rmw_fastrtps_cpp'


def _reservation_port(domain_id):
    first = _DOMAIN_PORT_BASE + _DOMAIN_PORT_GAIN * domain_id
    offset = min(_RESERVATION_PORT_OFFSET, _MAX_PORT - first)
    return first + (offset if offset % 2 else offset - 1)


def _bound_udp_ports():
    ports = set()
    for table in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            with open(table) as stream:
                lines = stream.readlines()[1:]
        except OSError:
            continue
        ports.update(int(line.split()[1].rsplit(':', 1)[1], 16) for line in lines)
    return ports


def domain_in_use(domain_id, bound_ports=None):
    """True if a DDS participant of ``domain_id`` has a UDP port bound on this host.

    Every participant binds ports of its domain's block ``7400 + 250 d + (0..249)``, so a graph
    on this host (any user, with the shared network namespace) shows there.
    """
    ports = _bound_udp_ports() if bound_ports is None else bound_ports
    first = _DOMAIN_PORT_BASE + _DOMAIN_PORT_GAIN * domain_id
    return any(first <= port < first + _DOMAIN_PORT_GAIN for port in ports)


def pick_domain_id(seed=None):
    """Return a free ROS domain id of :data:`AUTOMATIC_DOMAIN_IDS`, different between runs.

    The search starts at an id derived from ``seed`` and takes the first one no participant on
    this host uses (:func:`domain_in_use`); if all are in use, the starting one.

    Parameters
    ----------
    seed : int, optional
        Value to derive the starting id from; default: this process's PID mixed with the wall
        clock, so two runs started at the same time by different shells start apart.

    Returns
    -------
    int
        A domain id of :data:`AUTOMATIC_DOMAIN_IDS`.
    """
    if seed is None:
        seed = os.getpid() * 7919 + int(time.time())
    ports = _bound_udp_ports()
    start = seed % len(AUTOMATIC_DOMAIN_IDS)
    order = AUTOMATIC_DOMAIN_IDS[start:] + AUTOMATIC_DOMAIN_IDS[:start]
    return next((d for d in order if not domain_in_use(d, ports)), order[0])


def reserve_domain_id(seed=None):
    """Return a free domain id and a socket that marks it as in use until it is closed.

    :func:`pick_domain_id` alone lets two runs that start together (pytest-xdist workers, two
    shells) take the same id before either has a participant; binding a port of the domain's
    block is atomic, so of two runs only one gets it and the other moves on, and
    :func:`domain_in_use` sees the reservation from then on.

    Parameters
    ----------
    seed : int, optional
        As for :func:`pick_domain_id`.

    Returns
    -------
    tuple of (int, socket.socket)
        The domain id and the bound socket; close it when the graph is gone.

    Raises
    ------
    GraphSetupError
        If every automatic id is in use or reserved.
    """
    if seed is None:
        seed = os.getpid() * 7919 + int(time.time())
    ports = _bound_udp_ports()
    start = seed % len(AUTOMATIC_DOMAIN_IDS)
    for domain_id in AUTOMATIC_DOMAIN_IDS[start:] + AUTOMATIC_DOMAIN_IDS[:start]:
        if domain_in_use(domain_id, ports):
            continue
        reservation = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            reservation.bind(('127.0.0.1', _reservation_port(domain_id)))
        except OSError:
            reservation.close()
            continue
        return domain_id, reservation
    raise GraphSetupError(f'every automatic ROS domain id ({len(AUTOMATIC_DOMAIN_IDS)}) is in '
                          'use on this host: stop some ROS graphs, or export ROS_DOMAIN_ID')


def check_domain_id(domain_id, what='domain_id'):
    """Return ``domain_id`` as an int in 0..232, or raise :class:`GraphSetupError` naming ``what``."""
    try:
        value = int(str(domain_id).strip()) if not isinstance(domain_id, bool) else None
    except ValueError:
        value = None
    if value is None or not MIN_DOMAIN_ID <= value <= MAX_DOMAIN_ID:
        raise GraphSetupError(f'{what}={domain_id!r} is not allowed: use an integer in '
                         f'{MIN_DOMAIN_ID}..{MAX_DOMAIN_ID} (ids 102..214 use UDP ports in '
                         "Linux's ephemeral range; docs/interfaces.md)")
    return value


def isolated_ros_env(domain_id=None, base=None):
    """Return an environment for an isolated ROS graph on this host.

    Parameters
    ----------
    domain_id : int, optional
        ROS domain id (0..232); default: ``ROS_DOMAIN_ID`` of ``base`` when set (the user's
        choice), else a free one from :func:`pick_domain_id`.
    base : mapping, optional
        Environment to start from (default ``os.environ``).

    Returns
    -------
    dict
        A copy of ``base`` with ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
        ``PYTHONUNBUFFERED=1`` set and ``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` removed (that marker,
        inherited from another ROS wheel venv, would make ours skip its library bootstrap).

    Raises
    ------
    GraphSetupError
        If ``domain_id`` (or the exported ``ROS_DOMAIN_ID``) is outside 0..232.
    """
    env = dict(os.environ if base is None else base)
    if domain_id is not None:
        domain_id = check_domain_id(domain_id)
    elif env.get('ROS_DOMAIN_ID', '').strip():
        domain_id = check_domain_id(env['ROS_DOMAIN_ID'], 'ROS_DOMAIN_ID')
    else:
        domain_id = pick_domain_id()
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    # Line-buffered ROS logging so that a log file is complete when a process is killed.
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    return env


def realtime_transport(env):
    """The variables that put a realtime node process on :data:`REALTIME_TRANSPORT_PROFILE`.

    For a graph confined to this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, as
    :func:`isolated_ros_env` sets it). rmw_fastrtps adds the shared-memory transport itself
    under ``LOCALHOST``, so the profile takes the place of that setting: its discovery is
    unicast to 127.0.0.1 and its sockets are bound to 127.0.0.1, so the process stays as
    confined to this host as under ``LOCALHOST``. Clients keep ``LOCALHOST`` and reach these
    nodes over UDP.

    Parameters
    ----------
    env : mapping
        The environment the process would get (e.g. from :func:`isolated_ros_env`).

    Returns
    -------
    dict
        ``FASTRTPS_DEFAULT_PROFILES_FILE`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` to add to
        ``env``; empty when ``env`` is not confined to localhost (a graph that other hosts must
        reach), names a Fast DDS profile of its own (the user's transport choice is kept) or
        another RMW than Fast DDS (where the profile would not apply and ``SUBNET`` would open
        discovery to the network).
    """
    if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').strip().upper() != 'LOCALHOST':
        return {}
    if any(env.get(name, '').strip() for name in PROFILE_VARIABLES):
        return {}
    if env.get('RMW_IMPLEMENTATION', '').strip() not in ('', _FAST_DDS_RMW):
        return {}
    return {'FASTRTPS_DEFAULT_PROFILES_FILE': str(REALTIME_TRANSPORT_PROFILE),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
