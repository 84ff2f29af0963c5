"""``--help`` of every node: usage, its installed parameter file, its declared parameters, exit 0.

The help makes the node once with its config file (discovery off) and lists what it declared, so
the same output says whether each config file lists every parameter its node declares: the
launch files rely on that to send each name of a ``params_file`` to the nodes that have it
(``ehas_bringup.launch_arguments``). All helps run at once, one process each (about 2-5 s each
on a loaded machine, the plant's numba kernels being the longest).
"""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ehas_bringup import launch_arguments
from ehas_graph import parameter_files

SOURCE_SPACE = Path(__file__).resolve().parents[2]
TIMEOUT = 120.0  # s
#: Module -> (package, executable, config stem).
NODES = {
    'ehas_plant.plant_node': ('ehas_plant', 'plant_node', 'plant_node'),
    'ehas_fuzzy_controller.controller_node': ('ehas_fuzzy_controller', 'fuzzy_controller_node',
                                              'fuzzy_controller_node'),
    'ehas_load_profile.load_profile_node': ('ehas_load_profile', 'load_profile_node',
                                            'load_profile_node'),
    'ehas_plant.reference_driver': ('ehas_plant', 'reference_driver', 'reference_driver'),
    'ehas_pso_tuner.tuner_node': ('ehas_pso_tuner', 'tuner_node', 'tuner_node'),
}
PAIR = 'ehas_bringup.lockstep_pair'
#: "  name (type[, read-only]) = value", then the description lines indented by six.
PARAMETER = re.compile(r'^  (\w+) \((bool|integer|double|string|\w+\[\])(, read-only)?\) = (.+)\n'
                       r'((?:      .+\n)+)', re.MULTILINE)


@pytest.fixture(scope='module')
def helps(ros_env):
    """Module -> CompletedProcess-like (returncode, stdout, stderr) of ``python -m MODULE
    --help``, all started together."""
    started = {module: subprocess.Popen([sys.executable, '-m', module, '--help'], env=ros_env,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, start_new_session=True)
               for module in (*NODES, PAIR)}
    results = {}
    try:
        for module, proc in started.items():
            stdout, stderr = proc.communicate(timeout=TIMEOUT)
            results[module] = (proc.returncode, stdout, stderr)
    finally:
        for proc in started.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return results


def _parameters(text):
    """{name: (type, read-only, value, description)} of a help's parameter list."""
    return {name: (kind, bool(read_only), value, ' '.join(description.split()))
            for name, kind, read_only, value, description in PARAMETER.findall(text)}


def _config_names(package, stem):
    with open(SOURCE_SPACE / package / 'config' / f'{stem}.yaml', encoding='utf-8') as stream:
        return set(parameter_files.parameters_for(parameter_files.load(stream), '/any'))


@pytest.mark.parametrize('module', NODES)
def test_help_prints_the_usage_and_every_declared_parameter_then_exits_0(helps, module):
    package, executable, stem = NODES[module]
    returncode, stdout, stderr = helps[module]
    assert returncode == 0, stderr
    assert 'Traceback' not in stderr and 'ready' not in stdout + stderr
    assert stdout.startswith(f'{executable}: ')
    assert f'  ros2 run {package} {executable} [--help]' in stdout
    assert f'  python -m {module} [--help]' in stdout
    config = Path(re.search(r'--ros-args --params-file (\S+)', stdout).group(1))
    assert config.parts[-3:] == (package, 'config', f'{stem}.yaml')   # share/<pkg>/config
    assert config.read_bytes() == (SOURCE_SPACE / package / 'config'
                                   / f'{stem}.yaml').read_bytes()
    parameters = _parameters(stdout)
    # Every parameter the node declares is in its config file (rclpy's own two aside).
    assert set(parameters) == _config_names(package, stem) | set(
        launch_arguments.RCLPY_PARAMETERS)
    for name, (kind, read_only, value, description) in parameters.items():
        assert description, name
    assert parameters['start_type_description_service'][1]   # rclpy's, read-only
    documentation = stdout.rstrip().splitlines()[-1]
    assert documentation.startswith('Documentation: ')
    for page in documentation.removeprefix('Documentation: ').split(', '):
        assert Path(page).is_file(), page


def test_help_shows_descriptors_ranges_choices_and_config_values(helps):
    plant = _parameters(helps['ehas_plant.plant_node'][1])
    assert plant['leakage_opening'][:3] == ('double', False, '8e-05')
    assert 'equivalent null leakage opening X_0 (m); range [' in plant['leakage_opening'][3]
    assert plant['time_mode'][:3] == ('string', True, "'sim'")
    assert "one of ['sim', 'realtime']" in plant['time_mode'][3]
    controller = _parameters(helps['ehas_fuzzy_controller.controller_node'][1])
    assert controller['error_gain'] == (
        'double', False, '2000.0', 'KI: scales the position error into the FIS input E (1/m); '
        'range [0.0, 1000000.0]')
    assert controller['use_sim_time'][2] == 'true'   # the config file's value, not rclpy's
    tuner = _parameters(helps['ehas_pso_tuner.tuner_node'][1])
    assert tuner['initial_gains'][:3] == ('double[]', True, '[2000.0, 10.0, 0.5]')


def test_the_lockstep_pair_help_lists_its_options_and_both_nodes(helps):
    returncode, stdout, stderr = helps[PAIR]
    assert returncode == 0, stderr
    assert stdout.startswith('usage: lockstep_pair [--help] --fuzzy-controller-params-file FILE '
                             '--plant-params-file FILE')
    for option, stem in (('--fuzzy-controller-params-file', 'fuzzy_controller_node'),
                         ('--plant-params-file', 'plant_node')):
        assert re.search(rf'^  {option} \S+/config/{stem}\.yaml$', stdout, re.MULTILINE)
    headings = re.findall(r'^Parameters of (/\w+) \((\d+);', stdout, re.MULTILINE)
    assert headings == [('/fuzzy_controller', '17'), ('/plant', '44')]
    parameters = _parameters(stdout)
    assert {'error_gain', 'leakage_opening'} <= set(parameters)


def test_help_after_ros_arguments_is_left_to_the_node():
    from ehas_graph.node_help import help_requested
    assert help_requested(['plant_node', '--help'])
    assert help_requested(['plant_node', '--ros-args', '-p', 'a:=1', '--', '-h'])
    assert not help_requested(['plant_node', '--ros-args', '-p', 'a:=1', '--help'])
    assert not help_requested(['plant_node'])
