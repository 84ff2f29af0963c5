"""The spin loops and run_node (the main() of every node)."""
import math
import subprocess
import sys
import time

import pytest

pytest.importorskip('rclpy')

from ehas_graph.loops import spin_periodic  # noqa: E402


class _FakeExecutor:
    """Executor stand-in: counts passes, stops the loop after ``duration`` seconds."""

    def __init__(self, duration):
        self.passes = 0
        self.end = time.monotonic() + duration
        self.context = self

    def ok(self):
        return time.monotonic() < self.end

    def spin_once(self, timeout_sec):
        self.passes += 1


def test_spin_periodic_keeps_the_rate_and_skips_missed_ticks():
    ticks = []

    def tick():
        ticks.append(time.monotonic())
        if len(ticks) == 3:
            time.sleep(0.035)   # an overrun of 3.5 periods

    executor = _FakeExecutor(0.2)
    spin_periodic(executor, 0.01, [], tick)
    # Grid slots of the ticks (the first tick is at t_0): at most one tick per slot, never
    # early, and the slots covered by the 35 ms overrun are skipped rather than made up.
    slots = [math.floor((tick - ticks[0]) / 0.01 + 1e-3) for tick in ticks]
    assert all(later - earlier >= 1 for earlier, later in zip(slots, slots[1:]))
    assert slots[3] - slots[2] >= 3
    assert len(ticks) >= 5 and executor.passes >= len(ticks)


_RUN_NODE_PROBE = '''
import gc, sys
from ehas_graph.runtime import run_node
import rclpy.node

def spin(node, executor):
    # What the node's loop starts with: the start-up objects frozen, out of every collection.
    print('frozen', gc.get_freeze_count(), flush=True)

sys.exit(run_node('probe', lambda: rclpy.node.Node('probe'), spin, ()))
'''


def test_run_node_freezes_the_start_up_objects_before_spinning(ros_env):
    # A full collection of a node process's start-up objects takes 60-80 ms here: a stalled
    # control period unless they are frozen before the loop starts.
    result = subprocess.run([sys.executable, '-c', _RUN_NODE_PROBE], env=ros_env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    frozen = int(result.stdout.split('frozen', 1)[1].split()[0])
    assert frozen > 10000
