"""run_node (the main() of every node): frozen start-up objects, one shutdown path."""
import subprocess
import sys

import pytest

pytest.importorskip('rclpy')

_RUN_NODE_PROBE = '''
import gc, os, signal, sys
from ehas_graph.runtime import run_node
import rclpy.node

def make_node():
    node = rclpy.node.Node('probe')
    def first_tick():
        # What the node's callbacks run with: the start-up objects frozen, out of collections.
        print('frozen', gc.get_freeze_count(), flush=True)
        os.kill(os.getpid(), signal.SIGTERM)
    node.create_timer(0.01, first_tick)
    return node

def on_shutdown(node):
    print('shutdown with a valid context', node.context.ok(), flush=True)

sys.exit(run_node('probe', make_node, (), on_shutdown))
'''


def test_run_node_freezes_start_up_objects_and_shuts_down_once_on_sigterm(ros_env):
    # A full collection of a node process's start-up objects takes 60-80 ms here: a stalled
    # control period unless they are frozen before the executor starts.
    result = subprocess.run([sys.executable, '-c', _RUN_NODE_PROBE], env=ros_env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    frozen = int(result.stdout.split('frozen', 1)[1].split()[0])
    assert frozen > 10000
    assert result.stdout.count('shutdown with a valid context True') == 1, result.stdout


def test_run_node_reports_a_configuration_error_with_status_1(ros_env):
    probe = ('import sys\nfrom ehas_graph.runtime import run_node\n'
             'def make_node():\n    raise ValueError("gain = -1 is not allowed")\n'
             'sys.exit(run_node("probe", make_node, (ValueError,)))\n')
    result = subprocess.run([sys.executable, '-c', probe], env=ros_env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 1
    assert 'probe: gain = -1 is not allowed' in result.stderr
