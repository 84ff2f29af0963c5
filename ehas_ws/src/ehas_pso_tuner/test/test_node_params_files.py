"""A node started with a --params-file that does not fit it stops with one clear line, exit 1.

rcl itself ignores names a node never declares and sections for other nodes (the node would
start with its defaults); rclpy refuses a wrong type with a message, rcl a valid YAML file of
the wrong shape with a traceback. Each case runs the real node executable once.
"""
import subprocess
import sys

import pytest


def start_node(ros_env, module, params_text, tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(params_text)
    env = {key: value for key, value in ros_env.items()
           if key != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'}
    # A node that accepted the file would run until the timeout, which subprocess.run enforces
    # by killing it.
    done = subprocess.run([sys.executable, '-m', module, '--ros-args', '--params-file', str(path)],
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
], ids=['plant unknown name', 'plant wrong type', 'load profile section of another node'])
def test_node_refuses_a_params_file_that_does_not_fit(ros_env, tmp_path, module, node, text,
                                                      fragment):
    done, path = start_node(ros_env, module, text, tmp_path)
    assert done.returncode == 1, done.stderr
    assert 'Traceback' not in done.stderr
    # The node's own start-up log lines come first; the refusal is the last line.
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
