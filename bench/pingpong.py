"""The baseline of the lockstep's speed: a plain rclpy Float64 ping-pong between two processes.

What a straightforward node pair costs per exchange: the default executor
(``SingleThreadedExecutor``), reliable QoS, a message object per sample. One round trip is the
same hop count as one lockstep step (state out, command back), so ``lockstep_period_us`` over
this round trip says what the graph's fast path gains (``lockstep_speedup_vs_naive_pingpong``
of ``graph_lockstep``).

``python bench/pingpong.py --echo`` is the echoing process.
"""
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from ehas_bringup import launcher
from ehas_graph import ros_domain
from ehas_pso_tuner.errors import GraphError

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def echo():
    """Answer every Float64 on ``ping`` with the same value on ``pong`` until interrupted."""
    rclpy.init()
    node = rclpy.create_node('pingpong_echo')
    publisher = node.create_publisher(Float64, 'pong', QOS)
    node.create_subscription(Float64, 'ping', publisher.publish, QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def round_trip_us(exchanges=2000, warm_up=200, timeout=60.0):
    """Mean wall microseconds of one ping -> pong exchange with a second process.

    Parameters
    ----------
    exchanges : int
        Timed round trips.
    warm_up : int
        Untimed round trips first (discovery, first allocations).
    timeout : float
        Wall seconds for everything (s).
    """
    env = ros_domain.isolated_ros_env()
    log = Path(tempfile.mkdtemp(prefix='pingpong_')) / 'echo.log'
    peer = launcher.start_process([sys.executable, str(Path(__file__).resolve()), '--echo'], log,
                                  env=env, description='ping-pong echo')
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('pingpong', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    answers = []
    node.create_subscription(Float64, 'pong', lambda msg: answers.append(msg.data), QOS)
    publisher = node.create_publisher(Float64, 'ping', QOS)
    deadline = time.monotonic() + timeout
    try:
        def exchange(value):
            publisher.publish(Float64(data=value))
            while not answers or answers[-1] != value:
                if time.monotonic() > deadline or not peer.is_running():
                    raise GraphError(f'no pong for {value} within {timeout} s:\n'
                                     f'{peer.read_log()[-2000:]}')
                executor.spin_once(timeout_sec=0.1)
        while publisher.get_subscription_count() == 0 or node.count_publishers('pong') == 0:
            exchange_ready = time.monotonic() < deadline and peer.is_running()
            if not exchange_ready:
                raise GraphError(f'the echo process did not connect:\n{peer.read_log()[-2000:]}')
            executor.spin_once(timeout_sec=0.05)
        for k in range(warm_up):
            exchange(float(k))
        start = time.perf_counter()
        for k in range(exchanges):
            exchange(float(warm_up + k))
        return (time.perf_counter() - start) / exchanges * 1e6
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        peer.stop()


if __name__ == '__main__':
    if sys.argv[1:] == ['--echo']:
        sys.exit(echo())
    print(f'{round_trip_us():.1f} us per round trip')
