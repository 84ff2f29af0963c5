"""apply_scheduling: the realtime default, one warning line where it is not permitted, the policy
the process got (ROS-free: a stand-in node logger)."""
import errno
import os

from ehas_graph import runtime


class _Logger:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(('warning', text))

    def info(self, text):
        self.lines.append(('info', text))


class _Node:
    def __init__(self):
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


class _Libc:
    @staticmethod
    def mlockall(flags):
        return -1


def _refuse(*args):
    raise PermissionError(errno.EPERM, os.strerror(errno.EPERM))


def test_realtime_mode_asks_for_a_realtime_priority_by_default():
    assert runtime.DEFAULT_SCHEDULING == {'realtime_priority': 50, 'lock_memory': False}


def test_not_permitted_is_one_warning_line_and_the_policy_is_logged(monkeypatch):
    monkeypatch.setattr(os, 'sched_setscheduler', _refuse)
    monkeypatch.setattr(runtime.ctypes, 'CDLL', lambda *args, **kwargs: _Libc())
    monkeypatch.setattr(runtime.ctypes, 'get_errno', lambda: errno.EPERM)
    node = _Node()
    policy = runtime.apply_scheduling(node, {'realtime_priority': 50, 'lock_memory': True})
    warnings = [text for level, text in node.logger.lines if level == 'warning']
    assert len(warnings) == 1 and '\n' not in warnings[0]
    assert 'SCHED_FIFO priority 50 is not permitted' in warnings[0]
    assert 'mlockall is not permitted' in warnings[0] and 'setcap' in warnings[0]
    assert policy == runtime.scheduling_policy()
    assert ('info', f'scheduling: {policy}') in node.logger.lines
    assert policy.startswith(('SCHED_OTHER', 'SCHED_FIFO', 'SCHED_RR', 'SCHED_BATCH'))
    assert policy.endswith(('memory locked', 'memory not locked'))


def test_normal_scheduling_asked_is_no_warning():
    node = _Node()
    runtime.apply_scheduling(node, {'realtime_priority': 0, 'lock_memory': False})
    assert [level for level, _ in node.logger.lines] == ['info']
