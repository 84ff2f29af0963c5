"""Tuning run: settings validation, checkpoint/resume, outputs, progress bar."""
import io
import json
import math
import os

import numpy as np
import pytest
import yaml

from ehas_pso_tuner import tuning
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.checkpoint import atomic_write_text
from ehas_pso_tuner.progress import EpisodeProgress
from ehas_pso_tuner.outputs import GAIN_NAMES
from ehas_pso_tuner.tuning import (ProgressBar, ProgressInfo, TuningSettings,
                                   make_batch_evaluator, run_tuning, write_outputs)

OPTIMUM = np.array([1500.0, 40.0, 0.02])
BOX = dict(error_gain_bounds=(100.0, 10000.0), error_rate_gain_bounds=(1.0, 1000.0),
           output_gain_bounds=(1e-3, 0.1), initial_gains=(1000.0, 100.0, 0.01))


def small_settings(**changes):
    values = dict(BOX, n_particles=6, n_iterations=12, seed=5)
    values.update(changes)
    return TuningSettings(**values)


class QuadraticEvaluator:
    """Analytic stand-in for the episodes: minimum 0 at OPTIMUM (log coordinates)."""

    episodes_per_particle, prunes, last_periods = 1, False, None

    def __init__(self, fail_at_call=None):
        self.calls = []
        self.fail_at_call = fail_at_call

    def close(self):
        pass

    def evaluate(self, particles, bounds=None):
        if self.fail_at_call is not None and len(self.calls) + 1 == self.fail_at_call:
            raise KeyboardInterrupt
        self.calls.append(np.array(particles))
        values = np.sum(np.log(particles / OPTIMUM) ** 2, axis=1)
        # Some failed episodes, as the real evaluator produces.
        return np.where(particles[:, 0] > 8000.0, math.inf, values)


def test_defaults_are_the_paper_apso_in_a_decade_box_around_the_default_gains():
    from ehas_pso_tuner.episode import DEFAULT_GAINS

    settings = TuningSettings()
    assert (settings.algorithm, settings.n_particles, settings.n_iterations, settings.beta,
            settings.alpha0, settings.gamma) == ('apso', 25, 500, 0.5, 0.2, 0.95)
    assert (settings.space, settings.boundary, settings.duration) == ('log', 'clip', 20.0)
    assert settings.leakage_openings == (235e-5,) and settings.variation_weight == 0.0
    gains = (DEFAULT_GAINS.error_gain, DEFAULT_GAINS.error_rate_gain, DEFAULT_GAINS.output_gain)
    assert settings.initial_gains == gains and settings.include_initial_gains
    np.testing.assert_allclose(settings.bounds, [[g / 10.0, g * 10.0] for g in gains])


def test_interrupted_run_resumes_without_losing_or_repeating_an_iteration(tmp_path):
    settings = small_settings()
    uninterrupted = QuadraticEvaluator()
    expected = run_tuning(settings, uninterrupted, checkpoint_path=tmp_path / 'a.json')

    checkpoint = tmp_path / 'b.json'
    first = QuadraticEvaluator(fail_at_call=6)
    with pytest.raises(KeyboardInterrupt):
        run_tuning(settings, first, checkpoint_path=checkpoint)
    saved = json.loads(checkpoint.read_text())
    assert saved['optimizer']['iteration'] == 5
    second = QuadraticEvaluator()
    resumed = run_tuning(settings, second, checkpoint_path=checkpoint)

    assert resumed.resumed_at == 5
    assert len(first.calls) + len(second.calls) == settings.n_iterations
    for got, want in zip(first.calls + second.calls, uninterrupted.calls):
        np.testing.assert_array_equal(got, want)
    assert resumed.history == expected.history
    assert resumed.best_gains == expected.best_gains
    assert resumed.best_fitness == expected.best_fitness
    assert not [p for p in tmp_path.iterdir() if p.name.endswith('.tmp')]


def test_finished_checkpoint_returns_without_evaluating(tmp_path):
    settings = small_settings()
    done = run_tuning(settings, QuadraticEvaluator(), checkpoint_path=tmp_path / 'c.json')
    again = QuadraticEvaluator()
    result = run_tuning(settings, again, checkpoint_path=tmp_path / 'c.json')
    assert again.calls == [] and result.history == done.history and result.resumed_at == 12


def test_checkpoint_of_other_settings_is_refused(tmp_path):
    checkpoint = tmp_path / 'd.json'
    run_tuning(small_settings(n_iterations=3), QuadraticEvaluator(), checkpoint_path=checkpoint)
    with pytest.raises(TunerError, match=r'written with seed=5.*now 6'):
        run_tuning(small_settings(n_iterations=3, seed=6), QuadraticEvaluator(),
                   checkpoint_path=checkpoint)
    # Where the outputs go does not change the run, so it may change on resume.
    run_tuning(small_settings(n_iterations=3, output_dir=str(tmp_path / 'elsewhere')),
               QuadraticEvaluator(), checkpoint_path=checkpoint)
    checkpoint.write_text('{"format": "something else"}')
    with pytest.raises(TunerError, match='is not a ehas_pso_tuner.checkpoint'):
        run_tuning(small_settings(n_iterations=3), QuadraticEvaluator(),
                   checkpoint_path=checkpoint)


def test_run_converges_and_is_never_worse_than_the_initial_gains():
    settings = small_settings(n_particles=10, n_iterations=120)
    evaluator = QuadraticEvaluator()
    result = run_tuning(settings, evaluator)
    np.testing.assert_array_equal(evaluator.calls[0][0], settings.initial_gains)
    initial_fitness = np.sum(np.log(np.array(settings.initial_gains) / OPTIMUM) ** 2)
    assert result.best_fitness <= initial_fitness
    np.testing.assert_allclose(result.best_gains, OPTIMUM, rtol=1e-2)
    assert result.evaluations == 1200 and len(result.best_fitness_per_iteration) == 120
    assert all(a >= b for a, b in zip(result.best_fitness_per_iteration,
                                      result.best_fitness_per_iteration[1:]))


def test_outputs_results_and_controller_parameter_file(tmp_path):
    from rclpy.parameter import parameter_dict_from_yaml_file

    settings = small_settings(output_dir=str(tmp_path / 'out'))
    result = run_tuning(settings, QuadraticEvaluator())
    paths = write_outputs(result)
    document = yaml.safe_load(paths['results'].read_text())
    assert document['best_gains'] == dict(zip(GAIN_NAMES, result.best_gains))
    assert document['best_fitness'] == result.best_fitness
    assert document['best_fitness_per_iteration'] == result.best_fitness_per_iteration
    assert document['seed'] == 5
    assert TuningSettings.from_dict(document['settings']) == settings
    assert {'python', 'numpy', 'scipy', 'numba', 'ehas_pso_tuner'} <= set(document['software'])
    # The parameter file is what `--params-file` reads; rclpy's own parser must accept it.
    parameters = parameter_dict_from_yaml_file(str(paths['parameters']), use_wildcard=True)
    values = {name: parameters[name].value.double_value for name in GAIN_NAMES}
    assert values == dict(zip(GAIN_NAMES, result.best_gains))


def test_settings_yaml_round_trip_and_ros_parameter_form(tmp_path):
    settings = small_settings(leakage_openings=(8e-5, 235e-5), aggregate='worst')
    settings.to_yaml(tmp_path / 's.yaml')
    assert TuningSettings.from_yaml(tmp_path / 's.yaml') == settings
    ros_form = {'tuner_node': {'ros__parameters': dict(BOX, seed=3, control_period='1e-3',
                                                       duration=5)}}
    for key in ('error_gain_bounds', 'error_rate_gain_bounds', 'output_gain_bounds',
                'initial_gains'):
        ros_form['tuner_node']['ros__parameters'][key] = list(BOX[key])
    (tmp_path / 'r.yaml').write_text(yaml.safe_dump(ros_form))
    loaded = TuningSettings.from_yaml(tmp_path / 'r.yaml')
    assert loaded.seed == 3 and loaded.control_period == 1e-3 and loaded.duration == 5.0
    (tmp_path / 'u.yaml').write_text('n_particle: 3\n')
    with pytest.raises(TunerError, match=r"u.yaml'.*setting 'n_particle' is not allowed"):
        TuningSettings.from_yaml(tmp_path / 'u.yaml')
    with pytest.raises(TunerError, match='cannot be read'):
        TuningSettings.from_yaml(tmp_path / 'missing.yaml')


@pytest.mark.parametrize('changes, match', [
    (dict(n_particles=0), '^n_particles=0'),
    # Without an uncertainty set too: a count that samples nothing is refused, not ignored.
    (dict(n_variants=0), r'^n_variants=0 is not allowed: use an integer in \[1, '),
    (dict(algorithm='de'), '^algorithm='),
    (dict(error_gain_bounds=(10.0, 1.0)), '^error_gain_bounds='),
    (dict(error_rate_gain_bounds=(0.0, 1.0), initial_gains=(1000.0, 0.5, 0.01)),
     "^error_rate_gain_bounds=.*space='log'"),
    (dict(output_gain_bounds=(1e-3,)), r'^output_gain_bounds='),
    (dict(initial_gains=(1e6, 100.0, 0.01)), r'^initial_gains\[0\]=1000000.0.*error_gain_bounds'),
    (dict(include_initial_gains='yes'), '^include_initial_gains='),
    (dict(seed=-3), '^seed='),
    (dict(leakage_openings=(0.0,)), r'^leakage_openings\[0\]='),
    (dict(scenario='no_such_file.csv'), "^scenario='no_such_file.csv'"),
    (dict(duration=0.0), '^duration='),
    (dict(control_period=1.0), '^control_period='),
    (dict(n_substeps=0), '^n_substeps='),
    (dict(rule_table='mirror'), '^rule_table='),
    (dict(rules_file='no_such_rules.fis'), "^rules_file = 'no_such_rules.fis' is not allowed: "
                                           'no_such_rules.fis: cannot be read'),
    (dict(output_limit=-1.0), '^output_limit='),
    (dict(error_limit=0.0), '^error_limit='),
    (dict(evaluator='cluster'), '^evaluator='),
    (dict(output_dir=''), '^output_dir='),
    (dict(record_episodes='best'), '^record_episodes='),
    (dict(plant='loop_delay'), '^plant entry .loop_delay. is not allowed'),
    (dict(plant='loop_delay -1e-3'), r'^plant=.* loop_delay = -0.001 s is outside'),
    (dict(plant='leak 1e-3'), r"^plant=.* unknown plant parameter\(s\) \['leak'\]"),
    (dict(plant='mass 20; mass 30'), '^plant entry .mass 30. is not allowed: mass is set twice'),
    (dict(plant='valve_dynamics fourth_order'), "^plant=.*valve_dynamics = 'fourth_order'"),
    (dict(plant='mass 20', evaluator='graph'), "^plant='mass 20.0' is not allowed with "
                                               "evaluator='graph'"),
    (dict(chattering_limit=2.0, evaluator='graph'), '^cost=.* is not allowed with '
                                                    "evaluator='graph'"),
    (dict(cost='ise'), "^cost='ise'"),
])
def test_bad_settings_are_refused_naming_the_setting(changes, match):
    with pytest.raises(TunerError, match=match):
        small_settings(**changes)


def test_plant_setting_is_the_nominal_plant_of_the_batch_episodes():
    settings = small_settings(plant='valve_dynamics  second_order;loop_delay 1e-3\n mass 20',
                              duration=1.5)
    assert settings.plant == 'valve_dynamics second_order; loop_delay 0.001; mass 20.0'
    assert TuningSettings.from_dict(settings.to_dict()) == settings
    plant = settings.plant_parameters()
    assert (plant.valve_dynamics, plant.loop_delay, plant.mass) == ('second_order', 1e-3, 20.0)
    gains = [settings.initial_gains]
    from_settings = make_batch_evaluator(settings).evaluate(gains)
    assert from_settings == make_batch_evaluator(settings, plant_params=plant).evaluate(gains)
    assert from_settings != make_batch_evaluator(settings.replace(plant='')).evaluate(gains)


def test_rules_file_is_the_batch_table(tmp_path):
    from ehas_fuzzy_controller import fis, fis_io
    from ehas_fuzzy_controller.control_law import FuzzyPIGains
    from ehas_load_profile.scenario import load_scenario
    from ehas_plant.parameters import PlantParameters
    from ehas_pso_tuner.episode import run_episode
    full_rate = np.clip(np.add.outer(np.arange(7), np.arange(7)) - 3, 0, 6)
    fis_io.write_fis(tmp_path / 'full_rate.fis', full_rate)
    settings = TuningSettings(duration=2.0, rules_file=str(tmp_path / 'full_rate.fis'))
    np.testing.assert_array_equal(settings.rules, full_rate)
    assert settings.rule_base.startswith(f"rules_file {str(tmp_path / 'full_rate.fis')!r} (49 "
                                         'rules, not a built-in table, sha256 ')
    assert settings.to_dict()['rules_file'] == str(tmp_path / 'full_rate.fis')
    gains = np.array([[2000.0, 10.0, 0.5]])
    fitness = make_batch_evaluator(settings).evaluate(gains)[0]
    plant = PlantParameters(leakage_opening=settings.leakage_openings[0])
    episode = run_episode(plant, FuzzyPIGains(*gains[0]), load_scenario('excavator'), 2.0,
                          rules=fis.validate_rules(full_rate))
    assert fitness == episode.itae
    assert fitness != make_batch_evaluator(settings.replace(rules_file='')).evaluate(gains)[0]
    with pytest.raises(TunerError, match="rule_table = 'odd_symmetric' is not allowed with "
                                         'rules_file'):
        settings.replace(rule_table='odd_symmetric')


def test_initial_gains_outside_the_box_allowed_when_not_included():
    settings = small_settings(initial_gains=(1e6, 100.0, 0.01), include_initial_gains=False)
    evaluator = QuadraticEvaluator()
    run_tuning(settings.replace(n_iterations=1), evaluator)
    assert evaluator.calls[0][0, 0] <= 10000.0


def test_progress_bar_lines():
    stream = io.StringIO()
    bar = ProgressBar(stream, width=10)
    for iteration in range(1, 21):
        bar(ProgressInfo(iteration=iteration, total=20, best_fitness=1.0 / iteration,
                         best_gains=(1000.0, 100.0, 0.01), iteration_best_fitness=1.0,
                         n_infinite=2, elapsed_s=iteration * 1.5, eta_s=(20 - iteration) * 1.5,
                         episodes_per_s=16.5))
    lines = stream.getvalue().splitlines()
    # Not a terminal: the first iteration, then one line per tenth of the run.
    assert len(lines) == 11
    assert lines[0].startswith('[----------] 1/20 best 1 KI=1000 KP=100 KU=0.01 inf=2 16.5 '
                               'episodes/s')
    assert lines[1].startswith('[#---------] 2/20 best 0.5 ')
    assert lines[-1].endswith('elapsed 00:30 ETA 00:00') and lines[-1].startswith('[##########]')

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = Terminal()
    ProgressBar(terminal)(ProgressInfo(1, 2, math.inf, None, math.inf, 25, 0.5, 0.5, 50.0))
    assert terminal.getvalue().startswith('\r[') and 'best inf' in terminal.getvalue()


def test_episode_progress_is_throttled_and_gives_the_eta():
    now = [100.0]
    stream = io.StringIO()
    progress = EpisodeProgress('demo: FLC: graph episode', stream, interval=5.0,
                               clock=lambda: now[0])
    # Polled every 10 ms for 40 s (a 20 s episode at half real-time speed): a line every 5 s.
    for step in range(4001):
        now[0] = 100.0 + step / 100
        progress(5 * step, 20000)
    lines = stream.getvalue().splitlines()
    assert lines[0] == 'demo: FLC: graph episode:   0 % (0/20000 control periods) elapsed 00:00 ' \
                       'ETA --:--'
    assert len(lines) == 9
    assert lines[2] == 'demo: FLC: graph episode:  25 % (5000/20000 control periods) elapsed ' \
                       '00:10 ETA 00:30'
    assert lines[-1].endswith('100 % (20000/20000 control periods) elapsed 00:40 ETA 00:00')
    progress.finish()
    assert stream.getvalue().count('\n') == 9

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = Terminal()
    progress = EpisodeProgress('x', terminal, clock=lambda: 0.0)
    progress(1, 4)
    progress.finish()
    assert terminal.getvalue() == '\rx:  25 % (1/4 control periods) elapsed 00:00 ETA 00:00\n'


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / 'file.txt'
    atomic_write_text(target, 'old')

    def failing_replace(source, destination):
        raise OSError('disk full')

    monkeypatch.setattr(os, 'replace', failing_replace)
    with pytest.raises(OSError):
        atomic_write_text(target, 'new')
    assert target.read_text() == 'old'
    assert [p.name for p in tmp_path.iterdir()] == ['file.txt']


def test_an_episode_in_which_nothing_moves_is_refused_not_scored_zero():
    # The excavator reference holds r_0 for its first second without load: every gain would
    # score ITAE 0, and the default gains would be reported as the best.
    # Refused whatever the evaluator, before anything is evaluated.
    with pytest.raises(TunerError, match=r'^duration=0.5 s is not allowed with this scenario: '
                       r'its reference holds 0.05 m and no load acts .* nothing would be tuned; '
                       r'use a duration over 1.001 s'):
        run_tuning(small_settings(duration=0.5), QuadraticEvaluator())


def test_batch_evaluator_from_settings_runs_real_episodes():
    settings = small_settings(n_particles=4, n_iterations=2, duration=1.5,
                              leakage_openings=(8e-5, 235e-5))
    evaluator = make_batch_evaluator(settings)
    result = run_tuning(settings, evaluator)
    assert evaluator.last_itae.shape == (4, 2)
    assert math.isfinite(result.best_fitness)


def test_command_line_runs_resumes_and_refuses_bad_config(tmp_path, capsys):
    config = tmp_path / 'tuning.yaml'
    small_settings(n_particles=3, n_iterations=2, duration=1.5,
                   output_dir=str(tmp_path / 'run')).to_yaml(config)
    assert tuning.main(['--config', str(config), '--quiet']) == 0
    for name in ('settings.yaml', 'checkpoint.json', 'results.yaml', 'best_gains.yaml'):
        assert (tmp_path / 'run' / name).is_file()
    first = yaml.safe_load((tmp_path / 'run' / 'results.yaml').read_text())
    # Second start finds the finished checkpoint: same result, nothing re-run.
    assert tuning.main(['--config', str(config), '--quiet']) == 0
    again = yaml.safe_load((tmp_path / 'run' / 'results.yaml').read_text())
    assert again['history'] == first['history']
    config.write_text('n_particles: -1\n')
    assert tuning.main(['--config', str(config)]) == 2
    assert 'n_particles=-1 is not allowed' in capsys.readouterr().err


def test_the_three_evaluators_implement_the_one_interface():
    from ehas_pso_tuner.dask_evaluator import DaskEvaluator
    from ehas_pso_tuner.evaluators import Evaluator
    from ehas_pso_tuner.graph.evaluator import GraphEvaluator
    batch = make_batch_evaluator(small_settings(duration=0.5))
    assert isinstance(batch, Evaluator) and batch.prunes and batch.episodes_per_particle == 1
    # The other two need a cluster or a live graph to be built: their classes carry the
    # interface (properties and class attributes), which every instance then has.
    members = ('evaluate', 'close', 'episodes_per_particle', 'prunes', 'last_periods')
    for cls in (DaskEvaluator, GraphEvaluator):
        assert all(hasattr(cls, name) for name in members), cls
    assert DaskEvaluator.prunes and not GraphEvaluator.prunes
    assert GraphEvaluator.last_periods is None


def test_an_object_that_is_not_an_evaluator_is_refused_naming_the_interface():
    class EvaluateOnly:
        def evaluate(self, particles):
            return np.zeros(len(particles))
    with pytest.raises(TunerError, match='use an Evaluator'):
        run_tuning(small_settings(), EvaluateOnly())
