"""scripts/ros_env.sh: the scripts keep a graph on this host unless the caller chose otherwise."""
import os
import subprocess
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[4] / 'scripts'
PRELUDE = SCRIPTS / 'ros_env.sh'
#: The scripts that start or talk to a graph (or read its logs); all source the prelude.
GRAPH_SCRIPTS = ('param', 'topic_echo', 'info', 'plot', 'record', 'replay', 'repair', 'identify',
                 'run_sim.sh')


def prelude(*args, range_=None):
    """Source the prelude as the scripts do; return (code, range, remaining args, stderr)."""
    env = {key: value for key, value in os.environ.items()
           if key != 'ROS_AUTOMATIC_DISCOVERY_RANGE'}
    if range_ is not None:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = range_
    done = subprocess.run(
        ['bash', '-c', 'set -euo pipefail; source "$0"; echo "$ROS_AUTOMATIC_DISCOVERY_RANGE";'
         ' for a in "$@"; do printf "%s\\n" "$a"; done', str(PRELUDE), *args],
        env=env, capture_output=True, text=True, timeout=30, check=False)
    lines = done.stdout.splitlines()
    return done.returncode, lines[0] if lines else None, lines[1:], done.stderr


def test_default_is_localhost_and_arguments_pass_unchanged():
    assert prelude('list', 'a b', '-x') == (0, 'LOCALHOST', ['list', 'a b', '-x'], '')
    assert prelude() == (0, 'LOCALHOST', [], '')


def test_a_range_the_caller_set_is_kept():
    assert prelude('list', range_='SUBNET')[:3] == (0, 'SUBNET', ['list'])


@pytest.mark.parametrize('args', [('--discovery', 'subnet', 'list'), ('list', '--discovery=SUBNET')])
def test_discovery_option_sets_the_range_and_is_removed(args):
    assert prelude(*args, range_='LOCALHOST')[:3] == (0, 'SUBNET', ['list'])


@pytest.mark.parametrize('args, fragment', [
    (('--discovery', 'everywhere'), "--discovery 'everywhere' is not allowed: use localhost"),
    (('list', '--discovery'), '--discovery needs a value'),
])
def test_bad_discovery_option_is_one_line_exit_2(args, fragment):
    code, _, _, err = prelude(*args)
    assert code == 2
    assert err.splitlines() == [err.strip()] and fragment in err and err.startswith('error: ')


@pytest.mark.parametrize('name', GRAPH_SCRIPTS)
def test_graph_scripts_source_the_prelude_before_starting_python(name):
    text = (SCRIPTS / name).read_text()
    assert 'source "$repo/scripts/ros_env.sh"' in text
    assert text.index('scripts/ros_env.sh') < text.index('exec "$repo/.venv/bin/python"')


def test_a_tool_sees_the_option_removed_and_refuses_a_bad_one():
    env = {key: value for key, value in os.environ.items()
           if key not in ('ROS_AUTOMATIC_DISCOVERY_RANGE', '_ROS_WHEELS_BOOTSTRAP_COMPLETE')}
    done = subprocess.run([str(SCRIPTS / 'param'), '--discovery', 'subnet', '--help'], env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0 and done.stdout.startswith('usage: param')
    done = subprocess.run([str(SCRIPTS / 'param'), '--discovery', 'wan', 'list'], env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1
