"""The graph's contract: node, topic and service names, joints, QoS, the episode status schema.

docs/architecture.md (topic contract) and docs/interfaces.md (QoS, services, lockstep) describe
the same names; every node, client and tool takes them from here. Importing this module needs
no rclpy: :func:`qos` builds the rclpy profile when it is called.
"""
import json

#: Time modes of every node (parameter ``time_mode``, docs/interfaces.md).
TIME_MODES = ('sim', 'realtime')

#: Node names (relative to the graph copy's namespace).
PLANT = 'plant'
CONTROLLER = 'fuzzy_controller'
LOAD_PROFILE = 'load_profile'
GRAPH_NODES = (PLANT, CONTROLLER, LOAD_PROFILE)

#: Topics (relative, so that a graph copy can be namespaced; ``/clock`` is global).
CLOCK_TOPIC = '/clock'
STATE_TOPIC = 'actuator/state'
VALVE_COMMAND_TOPIC = 'actuator/valve_command'
DIAGNOSTICS_TOPIC = 'actuator/diagnostics'
REFERENCE_TOPIC = 'scenario/reference'
LOAD_TOPIC = 'scenario/load'
STATUS_TOPIC = 'episode/status'
#: The ROS convention's diagnostics topic (diagnostic_msgs/DiagnosticArray), global: every node
#: of every graph copy reports its loop there, under its fully qualified name.
ROS_DIAGNOSTICS_TOPIC = '/diagnostics'


def clock_remappings(namespace):
    """``[(from, to)]`` for a graph copy in ``namespace``: its own ``/<namespace>/clock``.

    /clock is absolute: copies sharing a domain would each follow every plant's clock (a load
    profile refilling on another copy's time stalls its lockstep). The remap covers rclpy's
    TimeSource subscription too.
    """
    ns = namespace.strip('/')
    return [(CLOCK_TOPIC, f'/{ns}{CLOCK_TOPIC}')] if ns else []


#: Private services of the nodes (``<node>/reset``, ``<node>/start_episode`` seen from outside).
RESET_SERVICE = '~/reset'
#: The controller's arming service (std_srvs/SetBool: true arms, false disarms; docs/driver.md).
ARM_SERVICE = '~/arm'
START_EPISODE_SERVICE = '~/start_episode'
#: The controller's running rule table (std_srvs/Trigger; the message is the JSON of
#: ``ehas_fuzzy_controller.fis_io.rules_to_json``: sha256, the 7 x 7 table, its phrase), what a
#: client compares with instead of reading the controller's ``rules_file`` itself.
RULES_SERVICE = '~/rules'

#: Joint names: the rod on actuator/state, scenario/reference and scenario/load (frame_id), the
#: valve on actuator/valve_command.
PISTON_JOINT = 'piston'
VALVE_JOINT = 'servo_valve'

#: History of every recorded publisher and of the graph client's readers (samples): the lockstep
#: runs several times faster than real time, so a recorder starved of CPU for a moment lags by
#: seconds; 5000 is 5 s at 1 kHz. With 1000, a starved recorder lost samples the writer had
#: already dropped when the reader asked for their repair.
PUBLISHER_HISTORY = 5000
#: Stamp-keyed samples kept at most before old ones are pruned (4x the largest lookahead window
#: of the load profile, docs/interfaces.md); also the depth of the lookahead subscriptions.
DEFAULT_BUFFER_CAPACITY = 1000

#: Wall seconds within which a reliable sample lost on the way comes back (s). A reader starved of
#: CPU overflows Fast DDS's shared-memory port queue (512 samples per reader), and the writer
#: resends what is missing only after its next heartbeat (every 3 s, Fast DDS's default). A
#: reader that must have every sample (a recorder draining at a stop, the graph client after an
#: episode's end) waits this long for samples still missing.
RELIABLE_REPAIR_S = 3.5

#: The QoS of every endpoint of the graph: name -> (depth, reliability, durability).
QOS = {
    # Recorded streams (state, diagnostics, valve command): a recorder that falls behind catches
    # up from the deep history instead of losing samples.
    'recorded': (PUBLISHER_HISTORY, 'reliable', 'volatile'),
    # Reference and load: also transient local, so a reader matched after a burst still gets it.
    'lookahead_publisher': (PUBLISHER_HISTORY, 'reliable', 'transient_local'),
    'lookahead': (DEFAULT_BUFFER_CAPACITY, 'reliable', 'transient_local'),
    # Best effort: a reliable reader makes every publish also wake the writer's DDS event thread,
    # about 10 us of each lockstep hop; a lost state or command is recovered by the plant's
    # re-send (docs/interfaces.md).
    'lockstep': (10, 'best_effort', 'volatile'),
    # Realtime mode: only the newest sample matters.
    'realtime': (1, 'best_effort', 'volatile'),
    'status': (10, 'reliable', 'transient_local'),
    'clock': (10, 'reliable', 'volatile'),
    'diagnostics': (10, 'reliable', 'volatile'),
    # The load profile's /clock reader: a late tick is superseded by the next one.
    'clock_reader': (10, 'best_effort', 'volatile'),
}


def qos(name):
    """The rclpy QoSProfile of :data:`QOS` entry ``name``.

    Raises
    ------
    KeyError
        If ``name`` is not in :data:`QOS` (the message lists the names).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    try:
        depth, reliability, durability = QOS[name]
    except KeyError:
        raise KeyError(f'no QoS named {name!r}; known: {sorted(QOS)}') from None
    return QoSProfile(
        depth=depth, history=HistoryPolicy.KEEP_LAST,
        reliability=(ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


#: Values of the ``status`` field of episode/status, in the order an episode goes through them.
EPISODE_STATES = ('ready', 'started', 'completed', 'aborted')
#: Fields of every episode/status message (std_msgs/String holding one JSON object; units: s,
#: integer ns for ``start_time_ns``; docs/interfaces.md).
STATUS_FIELDS = ('episode', 'status', 'mode', 'steps', 'steps_total', 'sim_time',
                 'start_time_ns', 'control_period', 'duration', 'retransmissions',
                 'repeated_commands', 'missed_periods', 'late_samples', 'reason', 'latency')

#: What disarmed the realtime controller (its ``/diagnostics`` value ``disarm_cause``):
#: never armed since start-up, a request (``fuzzy_controller/arm`` false), its stop, or a fault
#: of its safety core: the feedback watchdog, bad feedback, a bad reference.
DISARM_CAUSES = ('not_armed', 'request', 'stopped', 'watchdog', 'feedback', 'reference')
#: The causes that are faults (counted in ``faults``; the diagnostics level is ERROR).
FAULT_CAUSES = ('watchdog', 'feedback', 'reference')
#: Why a graph episode ended (``GraphEpisode.ending``, docs/interfaces.md "Episode results"):
#: it ran its duration; the client's tracking-error or stroke limit; the controller's safety
#: core disarmed it (watchdog, bad feedback or reference; the reason names it); the feedback
#: stopped (the controller's watchdog fired and the client's record of actuator/state has the
#: same silence); it was interrupted (the controller disarmed on request or stopped, the plant
#: reset or shut down by someone else); the plant aborted it for another reason (a lockstep
#: timeout, a non-finite command or state).
EPISODE_ENDINGS = ('completed', 'error_limit', 'stroke_limit', 'watchdog_disarm',
                   'driver_silence', 'interrupted', 'aborted')


def encode_status(**fields):
    """JSON text of an episode/status message with exactly :data:`STATUS_FIELDS`.

    Raises
    ------
    ValueError
        If a field is missing or unknown, or ``status`` is not one of :data:`EPISODE_STATES`.
    """
    if set(fields) != set(STATUS_FIELDS):
        raise ValueError(f'episode status fields {sorted(fields)} are not allowed; use exactly '
                         f'{list(STATUS_FIELDS)}')
    if fields['status'] not in EPISODE_STATES:
        raise ValueError(f'episode status {fields["status"]!r} is not allowed; use one of '
                         f'{list(EPISODE_STATES)}')
    return json.dumps({name: fields[name] for name in STATUS_FIELDS})


def decode_status(text):
    """The dict of an episode/status message's JSON ``text``.

    Raises
    ------
    ValueError
        If ``text`` is not a JSON object.
    """
    status = json.loads(text)
    if not isinstance(status, dict):
        raise ValueError(f'episode status {text!r} is not a JSON object')
    return status
