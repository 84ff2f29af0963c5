"""A node started with a --params-file that does not fit it stops with one clear line, exit 1.

rcl itself ignores names a node never declares and sections for other nodes (the node would
start with its defaults); rclpy refuses a wrong type with a message, rcl a valid YAML file of
the wrong shape with a traceback. Each case runs the real node executable once.
"""
import subprocess
import sys

import pytest

from ehas_bringup.launcher import config_file


def start_node(ros_env, module, params_text, tmp_path, before=(), after=()):
    """Run ``module`` with a parameter file of ``params_text`` between the ROS arguments
    ``before`` and ``after``; return the finished process and the file's path."""
    path = tmp_path / 'params.yaml'
    path.write_text(params_text)
    env = {key: value for key, value in ros_env.items()
           if key != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'}
    # A node that accepted the file would run until the timeout, which subprocess.run enforces
    # by killing it.
    done = subprocess.run([sys.executable, '-m', module, '--ros-args', *before, '--params-file',
                           str(path), *after],
                          env=env, capture_output=True, text=True, timeout=120, check=False)
    return done, str(path)


@pytest.mark.parametrize('module, node, text, fragment', [
    ('ehas_plant.plant_node', 'plant',
     'plant:\n  ros__parameters:\n    leakage_openin: 1.0e-4\n',
     "sets ['leakage_openin'], which node /plant does not have; its parameters: ["),
    ('ehas_plant.plant_node', 'plant',
     '/**:\n  ros__parameters:\n    leakage_opening: "abc"\n',
     "leakage_opening' to 'abc' of type 'STRING', expecting type 'DOUBLE'"),
    ('ehas_load_profile.load_profile_node', 'load_profile',
     'plant_node:\n  ros__parameters:\n    duration: 5.0\n',
     'has no section for node /load_profile'),
    # Within rclpy's 1e-6 relative tolerance of the documented 60 s maximum.
    ('ehas_fuzzy_controller.controller_node', 'fuzzy_controller',
     '/**:\n  ros__parameters:\n    feedback_timeout: 60.00001\n',
     'feedback_timeout = 60.00001 is not allowed: use a value in [0.0001, 60.0] (the ends of '
     'the range are exact)'),
], ids=['plant unknown name', 'plant wrong type', 'load profile section of another node',
        'controller timeout beyond its range'])
def test_node_refuses_a_params_file_that_does_not_fit(ros_env, tmp_path, module, node, text,
                                                      fragment):
    done, path = start_node(ros_env, module, text, tmp_path)
    assert done.returncode == 1, done.stderr
    assert 'Traceback' not in done.stderr
    # The node's own start-up log lines come first; the refusal is the last line. A refused
    # node never says it is ready.
    assert ' ready' not in done.stderr, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(f'{node}: ') and fragment in last, last
    if 'sets' in fragment or 'no section' in fragment:
        assert repr(path) in last


def test_params_file_refused_by_rcl_is_one_line(ros_env, tmp_path):
    # Valid YAML that rcl refuses: a list mixing types.
    done, path = start_node(ros_env, 'ehas_load_profile.load_profile_node',
                            '/**:\n  ros__parameters:\n    x: [1, "a"]\n', tmp_path)
    assert done.returncode == 1
    assert done.stderr.splitlines() == [
        f'load_profile: --params-file {path!r} is refused by rcl (Sequence should be of same '
        "type. Value type 'string' do not belong at line_num 3): use a YAML file \"<node>: "
        '{ros__parameters: {name: value}}"']


@pytest.mark.parametrize('section', ['/**', 'plant'])
def test_override_file_of_the_wrong_type_after_the_config_is_refused(ros_env, tmp_path, section):
    # The launcher's order: the package's config, then the user's file. rcl merges a name of
    # both into one value that kept the config's double, so the typo started the default X0.
    config = str(config_file('ehas_plant', 'plant_node'))
    done, path = start_node(ros_env, 'ehas_plant.plant_node',
                            f'{section}:\n  ros__parameters:\n    leakage_opening: abc\n',
                            tmp_path, before=['--params-file', config])
    assert done.returncode == 1, done.stderr
    assert 'Traceback' not in done.stderr and ' ready' not in done.stderr, done.stderr
    refusals = [line for line in done.stderr.splitlines() if line.startswith('plant: ')]
    assert len(refusals) == 1 and refusals[0] == done.stderr.strip().splitlines()[-1]
    assert 'leakage_opening' in refusals[0] and "'abc'" in refusals[0], refusals


def test_override_file_of_the_right_types_starts(ros_env, tmp_path):
    # rcl's scalars, not PyYAML's: 8e-5 is a double (PyYAML reads a string), 0x10 an integer,
    # on a bool; so a correct override file is not refused by the type check.
    config = str(config_file('ehas_plant', 'plant_node'))
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    leakage_opening: 8e-5\n'
                    '    clock_decimation: 0x10\n    lock_memory: off\n')
    env = {key: value for key, value in ros_env.items()
           if key != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'}
    line = ''
    with subprocess.Popen([sys.executable, '-m', 'ehas_plant.plant_node', '--ros-args',
                           '--params-file', config, '--params-file', str(path)],
                          env=env, stderr=subprocess.PIPE, text=True) as process:
        try:
            for line in process.stderr:
                if 'plant ready' in line or line.startswith('plant: '):
                    break
        finally:
            process.terminate()
            process.wait(timeout=30)
    assert 'plant ready (sim mode, X0 = 8e-05 m' in line, line


def test_unknown_override_name_is_refused_without_ready(ros_env, tmp_path):
    done, _ = start_node(ros_env, 'ehas_fuzzy_controller.controller_node',
                         '/**:\n  ros__parameters:\n    error_gain: 2000.0\n', tmp_path,
                         after=['-p', 'eror_gain:=1.0'])
    assert done.returncode == 1, done.stderr
    assert ' ready' not in done.stderr, done.stderr
    # The controller's last words (0 V) follow its refusal.
    refusals = [line for line in done.stderr.splitlines() if line.startswith('fuzzy_controller: ')]
    assert len(refusals) == 1 and refusals[0].startswith(
        "fuzzy_controller: -p sets ['eror_gain'], which node /fuzzy_controller does not have")
