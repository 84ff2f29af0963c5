"""Fault injection into the tuning command line: every bad input ends in one clear line.

Each case damages one input (checkpoint, config, scenario, output directory) and asserts the
documented exit code 2, exactly one line on stderr that names the input and says what is
allowed, no traceback, and that nothing is written that looks like a result.
"""
import copy
import json
import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from ehas_pso_tuner import tuning
from ehas_pso_tuner.checkpoint import atomic_write_text
from ehas_pso_tuner.tuning import TuningSettings, run_tuning

# Small enough that a run costs well under a second once the episode code is compiled.
SMALL = {'n_particles': 3, 'n_iterations': 2, 'duration': 1.5}


class SquareEvaluator:
    episodes_per_particle, prunes, last_periods = 1, False, None

    def evaluate(self, particles, bounds=None):
        return np.sum(np.asarray(particles) ** 2, axis=1)

    def close(self):
        pass


def run_cli(capsys, *args):
    """Exit code and stderr lines of the tuning command line; an uncaught error fails here."""
    code = tuning.main([*args, '--quiet'])
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert 'Traceback' not in err
    return code, lines


def assert_one_line_error(capsys, args, *fragments):
    code, lines = run_cli(capsys, *args)
    assert code == 2
    assert len(lines) == 1, lines
    assert lines[0].startswith('error: ')
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope='module')
def good_checkpoint(tmp_path_factory):
    """A real checkpoint document of the default settings (the CLI run's settings)."""
    path = tmp_path_factory.mktemp('good') / 'checkpoint.json'
    run_tuning(TuningSettings(n_particles=3, n_iterations=2), SquareEvaluator(),
               checkpoint_path=path)
    return json.loads(path.read_text())


def _damaged(document, change):
    damaged = copy.deepcopy(document)
    change(damaged)
    return damaged


CHECKPOINT_DAMAGE = {
    'missing optimizer': (lambda d: d.pop('optimizer'), 'no field optimizer'),
    'missing elapsed_s': (lambda d: d.pop('elapsed_s'), 'no field elapsed_s'),
    'missing settings': (lambda d: d.pop('settings'), 'no field settings'),
    'elapsed_s abc': (lambda d: d.update(elapsed_s='abc'), "elapsed_s='abc' is not a number"),
    'elapsed_s negative': (lambda d: d.update(elapsed_s=-1.0), 'finite number >= 0'),
    'settings a list': (lambda d: d.update(settings=[1, 2]), 'settings=[1, 2] is not a mapping'),
    'optimizer a list': (lambda d: d.update(optimizer=[]), 'optimizer=[] is not a mapping'),
    'version a string': (lambda d: d.update(version='1'), 'not a ehas_pso_tuner.checkpoint'),
    'no history': (lambda d: d['optimizer'].pop('history'), 'no field optimizer.history'),
    'rng a number': (lambda d: d['optimizer'].update(rng=5), 'optimizer.rng=5 is not a mapping'),
    'iteration a float': (lambda d: d['optimizer'].update(iteration=1.5),
                          'optimizer.iteration=1.5 is not an integer'),
    'best_fitness a bool': (lambda d: d['optimizer'].update(best_fitness=True),
                            'optimizer.best_fitness=True is not a number'),
}


@pytest.mark.parametrize('case', sorted(CHECKPOINT_DAMAGE))
def test_damaged_checkpoint_is_refused_naming_the_field(tmp_path, capsys, good_checkpoint, case):
    change, fragment = CHECKPOINT_DAMAGE[case]
    (tmp_path / 'checkpoint.json').write_text(json.dumps(_damaged(good_checkpoint, change)))
    line = assert_one_line_error(capsys, ['--output-dir', str(tmp_path)], 'checkpoint.json',
                                 fragment)
    assert 'delete it to start afresh' in line
    assert not (tmp_path / 'results.yaml').exists()


def test_checkpoint_of_random_bytes_or_a_fifo_is_refused(tmp_path, capsys):
    (tmp_path / 'checkpoint.json').write_bytes(bytes(range(128, 256)) * 4)
    assert_one_line_error(capsys, ['--output-dir', str(tmp_path)], 'checkpoint.json',
                          'not UTF-8 JSON')
    os.unlink(tmp_path / 'checkpoint.json')
    os.mkfifo(tmp_path / 'checkpoint.json')
    # Opening a FIFO without a writer would block: it must be refused before that.
    assert_one_line_error(capsys, ['--output-dir', str(tmp_path)], 'checkpoint.json',
                          'not a regular file')


@pytest.mark.parametrize('content, fragment', [
    (bytes(range(128, 256)) * 4, 'is not UTF-8 text'),
    (b'n_particles: 3\nseed: 1\nn_particles: 4\n', "duplicate key 'n_particles'"),
    (b'n_particles: [3\n', 'is not valid YAML'),
    (b'- 1\n- 2\n', 'use a mapping of setting names'),
], ids=['binary', 'duplicate key', 'invalid yaml', 'a list'])
def test_bad_config_file_is_refused(tmp_path, capsys, content, fragment):
    config = tmp_path / 'tuning.yaml'
    config.write_bytes(content)
    assert_one_line_error(capsys, ['--config', str(config), '--output-dir', str(tmp_path / 'o')],
                          'tuning.yaml', fragment)
    assert not (tmp_path / 'o').exists()


def test_config_fifo_and_missing_config_are_refused(tmp_path, capsys):
    os.mkfifo(tmp_path / 'fifo.yaml')
    assert_one_line_error(capsys, ['--config', str(tmp_path / 'fifo.yaml')], 'fifo.yaml',
                          'not a regular file')
    assert_one_line_error(capsys, ['--config', str(tmp_path / 'missing.yaml')], 'missing.yaml',
                          'No such file')


def _config(tmp_path, **settings):
    config = tmp_path / 'tuning.yaml'
    TuningSettings(**SMALL, **settings).to_yaml(config)
    return config


def test_bad_scenario_file_is_refused(tmp_path, capsys):
    binary = tmp_path / 'binary.csv'
    binary.write_bytes(bytes(range(128, 256)) * 4)
    config = _config(tmp_path, scenario=str(binary), output_dir=str(tmp_path / 'o'))
    assert_one_line_error(capsys, ['--config', str(config)], 'binary.csv', 'not UTF-8 text',
                          'allowed')
    fifo = tmp_path / 'fifo.csv'
    os.mkfifo(fifo)
    config.write_text(f'scenario: {fifo}\n')
    assert_one_line_error(capsys, ['--config', str(config)], 'fifo.csv', 'existing scenario file')


def test_scenario_that_fails_every_episode_stops_without_gains(tmp_path, capsys):
    absurd = tmp_path / 'absurd.csv'
    absurd.write_text('time,load\n0,1e12\n1,1e12\n')
    config = _config(tmp_path, scenario=str(absurd), output_dir=str(tmp_path / 'o'))
    assert_one_line_error(capsys, ['--config', str(config)], 'absurd.csv', 'every episode failed',
                          'error_limit')
    for name in ('results.yaml', 'best_gains.yaml', 'checkpoint.json'):
        assert not (tmp_path / 'o' / name).exists()


def test_resume_with_another_table_under_the_same_rules_file_is_refused(tmp_path, capsys):
    # The settings keep only the path; the checkpoint keeps the table's hash.
    from ehas_fuzzy_controller import fis, fis_io
    rules = tmp_path / 'rules.fis'
    fis_io.write_fis(rules, fis.LITERAL_RULES)
    config = _config(tmp_path, rules_file=str(rules), output_dir=str(tmp_path / 'o'))
    code, lines = run_cli(capsys, '--config', str(config))
    assert code == 0, lines
    checkpoint = json.loads((tmp_path / 'o' / 'checkpoint.json').read_text())
    assert checkpoint['rules_sha256'] == fis.rules_sha256(fis.LITERAL_RULES)
    fis_io.write_fis(rules, fis.ODD_SYMMETRIC_RULES)
    line = assert_one_line_error(capsys, ['--config', str(config)], 'checkpoint.json',
                                 f'rule table sha256 {checkpoint["rules_sha256"][:12]}',
                                 'not allowed to change on resume', 'the odd_symmetric table')
    assert str(rules) in line


@pytest.mark.parametrize('settings, fragments', [
    ({'n_variants': 0}, ('n_variants=0 is not allowed',)),
    ({'duration': 0.5}, ('duration=0.5 s is not allowed', 'nothing would be tuned')),
], ids=['no variants', 'nothing moves'])
def test_settings_that_leave_nothing_to_evaluate_are_refused(tmp_path, capsys, settings,
                                                             fragments):
    config = tmp_path / 'tuning.yaml'
    config.write_text(''.join(f'{key}: {value}\n' for key, value in {**SMALL, **settings}.items()))
    assert_one_line_error(capsys, ['--config', str(config), '--output-dir', str(tmp_path / 'o')],
                          *fragments)
    assert not (tmp_path / 'o' / 'results.yaml').exists()


@pytest.mark.parametrize('output_dir, fragment', [
    ('a_file', 'it exists and is not a directory'),
    ('a_file/below', 'a part of the path is a file, not a directory'),
    ('/proc/ehas_no_such/out', 'No such file or directory'),
])
def test_unwritable_output_dir_is_refused(tmp_path, capsys, output_dir, fragment):
    (tmp_path / 'a_file').write_text('')
    directory = output_dir if output_dir.startswith('/') else str(tmp_path / output_dir)
    assert_one_line_error(capsys, ['--output-dir', directory], 'cannot be written', fragment,
                          'use a path in a writable directory')


def test_outputs_get_the_umask_mode(tmp_path, capsys):
    old = os.umask(0o022)
    try:
        code, _ = run_cli(capsys, '--config', str(_config(tmp_path)), '--output-dir',
                          str(tmp_path / 'o'))
        os.umask(0o077)
        atomic_write_text(tmp_path / 'strict' / 'file.txt', 'x')
    finally:
        os.umask(old)
    assert code == 0
    for name in ('settings.yaml', 'checkpoint.json', 'results.yaml', 'best_gains.yaml'):
        assert stat.S_IMODE((tmp_path / 'o' / name).stat().st_mode) == 0o644, name
    assert stat.S_IMODE((tmp_path / 'strict' / 'file.txt').stat().st_mode) == 0o600


def run_module(*args):
    env = {key: value for key, value in os.environ.items()
           if key != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'}
    return subprocess.run([sys.executable, '-m', *args], env=env, capture_output=True,
                          text=True, timeout=120, check=False)


def test_command_line_process_exits_2_with_one_line(tmp_path):
    """The real process: exit status 2 and one stderr line, nothing from the interpreter."""
    (tmp_path / 'tuning.yaml').write_bytes(b'seed: 1\nseed: 2\n')
    done = run_module('ehas_pso_tuner.tuning', '--config', str(tmp_path / 'tuning.yaml'))
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        f"error: settings file '{tmp_path / 'tuning.yaml'}' is not valid YAML: duplicate key "
        f"'seed' (allowed: each key once) in \"{tmp_path / 'tuning.yaml'}\", line 2, column 1"]


def test_demo_refuses_an_unwritable_out_before_starting_anything():
    done = run_module('ehas_bringup.demo', '--out', '/proc/ehas_demo_out')
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        "demo: error: --out '/proc/ehas_demo_out' is not allowed: '/proc/ehas_demo_out': No such "
        'file or directory; use a path in a writable directory']


@pytest.mark.parametrize('content, fragment', [
    (None, 'does not exist'),
    ('fifo', 'is not a regular file'),
    (bytes(range(128, 256)) * 4, 'is not UTF-8 text'),
    (b'plant: {ros__parameters: {a: [1,\n', 'is not valid YAML'),
    (b'- 1\n', 'holds a list'),
], ids=['missing', 'fifo', 'binary', 'malformed', 'a list'])
def test_bad_params_file_of_a_node_is_named_before_rclpy_init(tmp_path, content, fragment):
    from ehas_graph.node_arguments import params_file_error
    path = tmp_path / 'params.yaml'
    if content == 'fifo':
        os.mkfifo(path)
    elif content is not None:
        path.write_bytes(content)
    good = tmp_path / 'good.yaml'
    good.write_text('plant: {ros__parameters: {leakage_opening: 1.0e-4}}\n')
    message = params_file_error(['plant_node', '--ros-args', '--params-file', str(good),
                                 '--params-file', str(path)])
    assert message.startswith(f'--params-file {str(path)!r} ') and fragment in message
    assert 'use a YAML file' in message or 'cannot be read' in message
    assert params_file_error(['plant_node', '--ros-args', '--params-file', str(good)]) is None


def test_node_with_a_malformed_params_file_exits_1_with_one_line(tmp_path, ros_env):
    (tmp_path / 'params.yaml').write_text('plant: {ros__parameters: {a: [1,\n')
    done = subprocess.run([sys.executable, '-m', 'ehas_plant.plant_node', '--ros-args',
                           '--params-file', str(tmp_path / 'params.yaml')],
                          env={k: v for k, v in ros_env.items()
                               if k != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'},
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 1
    assert done.stderr.splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith(f"plant: --params-file '{tmp_path / 'params.yaml'}' is not valid")


def test_controller_with_a_rules_file_it_cannot_run_exits_1_with_one_line(tmp_path, ros_env):
    (tmp_path / 'rules.fis').write_text("[System]\nName='half'\n")
    done = subprocess.run([sys.executable, '-m', 'ehas_fuzzy_controller.controller_node',
                           '--ros-args', '-p', f'rules_file:={tmp_path / "rules.fis"}'],
                          env={k: v for k, v in ros_env.items()
                               if k != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'},
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 1
    path = str(tmp_path / 'rules.fis')
    assert done.stderr.splitlines() == [
        f'fuzzy_controller: rules_file = {path!r} is not allowed: {path}:2: section [Input1] is '
        "missing; use a readable .fis file of this controller's FIS (2 inputs and 1 output on "
        "[-1 1], 7 trimf terms each, Mamdani min/max/centroid; `scripts/fis export` writes one) "
        "or '' for the built-in rule_table"]
