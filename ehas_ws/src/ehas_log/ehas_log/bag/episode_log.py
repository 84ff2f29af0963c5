"""Write a run given as arrays (e.g. a ROS-free episode) as a log of the contract topics.

The file looks like a recording of the node graph in sim mode: ``/clock``, ``actuator/state``,
``actuator/valve_command``, ``scenario/reference``, ``scenario/load`` and (if pressures are given)
``actuator/diagnostics``, every message stamped and logged at ``start_time_ns + t_k``. So tuner
episodes open in Foxglove/PlotJuggler and go through ``scripts/plot`` like recorded runs.
"""
import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .errors import BagError
from .writer import DEFAULT_CHUNK_SIZE, BagWriter

_NS_PER_S = 1_000_000_000
_RELIABLE_DEPTH_10 = QoSProfile(depth=10)
_DIAGNOSTIC_FIELDS = ('chamber1_pressure', 'chamber2_pressure', 'spool_position')


def _stamp(nanoseconds):
    seconds, remainder = divmod(int(nanoseconds), _NS_PER_S)
    return Time(sec=seconds, nanosec=remainder)


def _array(name, values, length):
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (length,):
        raise BagError(f'{name} has shape {array.shape}; allowed: ({length},), the shape of time')
    return array


def write_run(path, time, reference, position, command, load=None, velocity=None,
              diagnostics=None, metadata=None, namespace='', start_time_ns=0,
              compression='zstd', overwrite=False, chunk_size=DEFAULT_CHUNK_SIZE,
              final_name=None):
    """Write one run to ``path`` as contract-topic messages.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.mcap``.
    time : array_like
        Sample times from the run start (s), non-decreasing, >= 0.
    reference, position, command : array_like
        Reference (m), measured position (m), valve command (V) per sample.
    load, velocity : array_like, optional
        Load force (N, positive opposes extension) and piston velocity (m/s).
    diagnostics : dict, optional
        Name (``chamber1_pressure`` Pa, ``chamber2_pressure`` Pa, ``load_pressure`` Pa,
        ``spool_position`` m, ...) to array, published on ``actuator/diagnostics``.
    metadata : dict, optional
        The run's settings (``ehas`` metadata record).
    namespace : str
        Graph namespace prefixed to the contract topics.
    start_time_ns : int
        Clock time of sample 0 (ns).
    compression : {'zstd', 'lz4', 'none'}
    overwrite : bool
    chunk_size : int
        Uncompressed chunk size, B.
    final_name : str, optional
        File name the embedded rosbag2 metadata gives when ``path`` is a temporary name
        (see :class:`BagWriter`).

    Returns
    -------
    dict
        Messages written per topic.
    """
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)) or t[0] < 0 or np.any(
            np.diff(t) < 0):
        raise BagError('time must be a non-empty 1-D array of finite, non-decreasing times '
                       '>= 0 s')
    n = t.size
    r = _array('reference', reference, n)
    y = _array('position', position, n)
    u = _array('command', command, n)
    f = None if load is None else _array('load', load, n)
    v = None if velocity is None else _array('velocity', velocity, n)
    diag = {name: _array(name, values, n) for name, values in (diagnostics or {}).items()}
    prefix = '/' + namespace.strip('/') if namespace.strip('/') else ''
    topics = {
        'clock': ('/clock', 'rosgraph_msgs/msg/Clock'),
        'state': (f'{prefix}/actuator/state', 'sensor_msgs/msg/JointState'),
        'command': (f'{prefix}/actuator/valve_command', 'sensor_msgs/msg/JointState'),
        'reference': (f'{prefix}/scenario/reference', 'sensor_msgs/msg/JointState'),
    }
    if f is not None:
        topics['load'] = (f'{prefix}/scenario/load', 'geometry_msgs/msg/WrenchStamped')
    if diag:
        topics['diagnostics'] = (f'{prefix}/actuator/diagnostics', 'sensor_msgs/msg/JointState')
    stamps = int(start_time_ns) + np.round(t * _NS_PER_S).astype(np.int64)
    with BagWriter(path, metadata, compression=compression, overwrite=overwrite,
                   chunk_size=chunk_size, final_name=final_name) as bag:
        for name, type_name in topics.values():
            bag.add_topic(name, type_name, _RELIABLE_DEPTH_10)
        for k in range(n):
            stamp_ns = int(stamps[k])
            stamp = _stamp(stamp_ns)
            bag.write(topics['clock'][0], Clock(clock=stamp), stamp_ns)
            state = JointState(name=['piston'], position=[float(y[k])])
            state.header.stamp = stamp
            if v is not None:
                state.velocity = [float(v[k])]
            bag.write(topics['state'][0], state, stamp_ns)
            reference_message = JointState(name=['piston'], position=[float(r[k])])
            reference_message.header.stamp = stamp
            bag.write(topics['reference'][0], reference_message, stamp_ns)
            if f is not None:
                wrench = WrenchStamped()
                wrench.header.stamp = stamp
                wrench.wrench.force.x = float(f[k])
                bag.write(topics['load'][0], wrench, stamp_ns)
            command_message = JointState(name=['servo_valve'], effort=[float(u[k])])
            command_message.header.stamp = stamp
            bag.write(topics['command'][0], command_message, stamp_ns)
            if diag:
                names = sorted(diag)
                message = JointState(name=names, position=[float(diag[d][k]) for d in names])
                message.header.stamp = stamp
                bag.write(topics['diagnostics'][0], message, stamp_ns)
        counts = bag.message_counts
    return counts


def write_episode_result(path, result, metadata=None, **options):
    """Write an episode result (``ehas_pso_tuner.episode.EpisodeResult``) with :func:`write_run`.

    Only the completed steps (``result.steps``) are written. ``options`` go to
    :func:`write_run` (namespace, start_time_ns, compression, overwrite).
    """
    steps = int(result.steps)
    if steps <= 0:
        raise BagError(f'episode result has steps={steps}; nothing to write')
    rows = slice(0, steps)
    diagnostics = {name: np.asarray(getattr(result, name))[rows] for name in _DIAGNOSTIC_FIELDS}
    settings = dict(metadata or {})
    settings.setdefault('itae', float(result.itae))
    settings.setdefault('status', result.status)
    return write_run(path, result.time[rows], result.reference[rows], result.position[rows],
                     result.command[rows], load=result.load[rows],
                     velocity=result.velocity[rows], diagnostics=diagnostics, metadata=settings,
                     **options)
