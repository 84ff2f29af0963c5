"""pytest fixtures for tests that start real ROS node processes (every package's node tests).

Every test run gets its own ROS_DOMAIN_ID with discovery limited to localhost, the in-process
client node joins the same domain, and every process a test starts is stopped by its PID when
the test ends, pass or fail.
"""
import os

import pytest

from ehas_graph import ros_domain


@pytest.fixture(scope='session')
def ros_env():
    """Environment of the isolated ROS graph of this test run (also applied to os.environ)."""
    # A free id of its own even where the shell exported one: test graphs must meet nobody.
    # Reserved, so that parallel test workers never share one.
    domain_id, reservation = ros_domain.reserve_domain_id()
    env = ros_domain.isolated_ros_env(domain_id)
    keys = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS')
    saved = {key: os.environ.get(key) for key in keys}
    # The in-process client reads these at rclpy init; it must join the children's domain.
    for key in keys:
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
    try:
        yield env
    finally:
        reservation.close()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@pytest.fixture(scope='session')
def ros_node(ros_env):
    """An rclpy node in its own context on the test run's domain (shared by the session).

    It is on an events executor for the whole session (``ros_node.executor``): a node must be
    spun by one executor only, and every GraphClient and test spins that one.
    """
    import rclpy
    from rclpy.context import Context
    from ehas_graph.runtime import make_executor
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('ehas_test_client', context=context,
                             start_parameter_services=False)
    executor = make_executor(context=context)
    executor.add_node(node)
    try:
        yield node
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.fixture
def processes():
    """List that tests append started processes to (anything with ``stop(timeout)``, e.g. the
    launcher's NodeProcess); all are stopped afterwards, by PID."""
    started = []
    yield started
    for proc in reversed(started):
        proc.stop(timeout=5.0)


def dump_thread_stacks(pid, path, timeout=60.0):
    """Write the native stacks of every thread of process ``pid`` (gdb) to ``path``.

    For a process a test waited on in vain (a hang in rclpy or Fast DDS shows there, below the
    Python frames); where gdb is missing or cannot attach, ``path`` says why.

    Parameters
    ----------
    pid : int
    path : pathlib.Path
    timeout : float
        Longest wait for gdb, s.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import subprocess
    with open(path, 'w') as stream:
        try:
            subprocess.run(['gdb', '-p', str(pid), '-batch', '-ex', 'thread apply all bt'],
                           stdout=stream, stderr=subprocess.STDOUT, timeout=timeout)
        except (OSError, subprocess.TimeoutExpired) as exc:
            stream.write(f'no stacks of process {pid}: {exc}\n')
    return path


def transports_of(pid):
    """The Fast DDS transports process ``pid`` has open: shared-memory segments and UDP sockets.

    Parameters
    ----------
    pid : int

    Returns
    -------
    tuple
        ``(segments, addresses)``: the ``/dev/shm`` files of Fast DDS (``fastrtps_*``) it maps,
        and the local IPv4 addresses (dotted) of its UDP sockets, both sorted.
    """
    with open(f'/proc/{pid}/maps') as stream:
        segments = sorted({line.split()[-1] for line in stream
                           if '/dev/shm/fastrtps_' in line})
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            target = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue   # closed meanwhile
        if target.startswith('socket:['):
            inodes.add(target[len('socket:['):-1])
    addresses = set()
    with open(f'/proc/{pid}/net/udp') as stream:
        for line in stream.readlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                # Little-endian hex of the address, then the port.
                address = bytes.fromhex(fields[1].split(':')[0])[::-1]
                addresses.add('.'.join(str(byte) for byte in address))
    return segments, sorted(addresses)
