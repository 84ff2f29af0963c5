"""The ``identify`` command line: MCAP logs in, the plant file, report, uncertainty set and plot
out; every bad input one line and exit code 2, a fit that does not converge exit code 1 and no
output.

The logs are the closed-loop episodes of ``identification_cases`` (a plant far from Table 2,
6 s of the identification scenario) written as contract-topic MCAP logs on the control grid
(``ehas_log.bag.episode_log.write_run``, the layout of a lockstep recording). The live graph's
recording is identified in ``ehas_bringup/test/test_commissioning.py``.
"""
import hashlib
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from ehas_graph import parameter_files
from ehas_load_profile.identification import IdentificationScenario
from ehas_log.bag.episode_log import write_run
from ehas_plant.identification import initial_state, simulate_recorded
from ehas_plant.parameters import FRICTION_FIELDS, PlantParameters
from ehas_pso_tuner import identify
from ehas_pso_tuner.tuning_settings import TuningSettings

sys.path.insert(0, str(Path(__file__).resolve().parent))
from identification_cases import PERIOD, TRUE_PLANT, plant_recording  # noqa: E402

SCENARIO = IdentificationScenario(duration=6.0, step_hold_time=0.4, chirp_fade_time=0.3)


def _write(path, episode, rows=slice(None), command=None, load=True, pressures=False):
    time_s = np.arange(episode.position.size)[rows] * PERIOD
    diagnostics = ({'chamber1_pressure': episode.chamber1_pressure[rows],
                    'chamber2_pressure': episode.chamber2_pressure[rows]} if pressures else None)
    write_run(path, time_s, episode.reference[rows], episode.position[rows],
              episode.command[rows] if command is None else command,
              load=episode.load[rows] if load else None, diagnostics=diagnostics,
              metadata={'label': 'test'})
    return path


@pytest.fixture(scope='module')
def episode():
    return plant_recording(SCENARIO)


@pytest.fixture(scope='module')
def log(episode, tmp_path_factory):
    return _write(tmp_path_factory.mktemp('logs') / 'episode.mcap', episode, pressures=True)


def _run(capsys, *argv):
    code = identify.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_log_is_identified_into_files_the_plant_and_the_tuner_read(log, tmp_path, capsys):
    code, out, err = _run(capsys, log, '--out', tmp_path / 'id')
    assert code == 0, err
    assert 'chamber pressures fitted' in out and 'first sample: mean of' in out
    assert 'start 1/4' in out and 'wrote' in out
    plant_file = parameter_files.load((tmp_path / 'id' / 'identified_plant.yaml').read_text())
    plant = PlantParameters().replace(**plant_file['/**']['ros__parameters'])
    assert plant.leakage_opening == pytest.approx(TRUE_PLANT.leakage_opening, rel=0.05)
    assert plant.bulk_modulus == pytest.approx(TRUE_PLANT.bulk_modulus, rel=0.10)
    for name in FRICTION_FIELDS:
        assert getattr(plant, name) == pytest.approx(getattr(TRUE_PLANT, name), rel=0.10)
    assert abs(plant.loop_delay - TRUE_PLANT.loop_delay) <= 0.5e-3
    report = yaml.safe_load((tmp_path / 'id' / 'identification.yaml').read_text())
    assert report['logs'][0]['sha256'] == hashlib.sha256(log.read_bytes()).hexdigest()
    assert set(report['fit_percent']) == {'position', 'chamber1_pressure', 'chamber2_pressure'}
    assert all(p['identifiable'] for p in report['parameters'].values())
    assert report['converged'] and report['starts'] == 4 and report['iterations'] > 0
    assert report['correlation']['leakage_opening']['leakage_opening'] == 1.0
    settings = TuningSettings.from_yaml(tmp_path / 'id' / 'uncertainty.yaml')
    assert settings.uncertainty_set().names == ('leakage_opening', 'bulk_modulus',
                                                'friction_scale', 'loop_delay')
    assert (tmp_path / 'id' / 'fit.png').stat().st_size > 10_000


def test_a_parameter_that_is_not_identifiable_is_one_line_and_never_a_number(
        episode, tmp_path, capsys):
    log = _write(tmp_path / 'position_only.mcap', episode)
    code, out, err = _run(capsys, log, '--params', 'leakage_opening,end_stop_stiffness',
                          '--initial', _plant_file(tmp_path), '--starts', '2',
                          '--out', tmp_path / 'id')
    assert code == 0, err
    lines = [line for line in out.splitlines() if 'NOT identifiable' in line]
    assert len(lines) == 1 and lines[0].startswith('identify: end_stop_stiffness is NOT')
    report = yaml.safe_load((tmp_path / 'id' / 'identification.yaml').read_text())
    assert report['parameters']['end_stop_stiffness']['estimate'] is None
    assert report['parameters']['leakage_opening']['identifiable']
    plant = (tmp_path / 'id' / 'identified_plant.yaml').read_text()
    assert 'end_stop_stiffness' not in plant.split('ros__parameters')[1]
    assert 'Not identifiable, kept at their base values: end_stop_stiffness' in plant
    uncertainty = yaml.safe_load((tmp_path / 'id' / 'uncertainty.yaml').read_text())
    assert [entry.split()[0] for entry in uncertainty['uncertainty']] == ['leakage_opening']


def _plant_file(tmp_path):
    """The true plant but Table 2's X0 (the known plant of a rig, X0 to be found)."""
    values = {name: getattr(TRUE_PLANT, name) for name in
              ('bulk_modulus', 'loop_delay') + FRICTION_FIELDS}
    path = tmp_path / 'initial.yaml'
    path.write_text(parameter_files.dump('/**', values))
    return path


@pytest.mark.parametrize('case, message', [
    ('missing', 'no such file or directory; identify needs MCAP logs'),
    ('not mcap', 'not an MCAP file'),
    ('no load', 'no scenario/load (the load); identify needs a log with actuator/state, '
                'actuator/valve_command, scenario/load'),
    ('too short', 'identify needs at least 0.5 s'),
    ('saturated', 'the valve command is saturated at +-10 V in 100.0 % of the 2000 periods; '
                  'identify needs a command that leaves saturation'),
    ('zero command', 'the valve command is 0 V throughout: nothing was excited'),
    ('bad params', "--params leakage_opening,wear: ['wear'] not allowed; name one or more of"),
])
def test_bad_input_is_one_line_naming_what_is_missing_and_exit_code_2(
        episode, tmp_path, capsys, case, message):
    path = tmp_path / 'log.mcap'
    argv = [path, '--out', tmp_path / 'id']
    if case == 'not mcap':
        path.write_text('time,position\n0,0.05\n')
    elif case == 'no load':
        _write(path, episode, load=False)
    elif case == 'too short':
        _write(path, episode, rows=slice(0, 300))
    elif case == 'saturated':
        _write(path, episode, rows=slice(0, 2000),
               command=np.where(np.arange(2000) % 400 < 200, 10.0, -10.0))
    elif case == 'zero command':
        _write(path, episode, command=np.zeros(episode.position.size))
    elif case == 'bad params':
        _write(path, episode, rows=slice(0, 600))
        argv += ['--params', 'leakage_opening,wear']
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not (tmp_path / 'id').exists()


def test_a_fit_that_does_not_converge_says_so_and_writes_nothing(log, tmp_path, capsys):
    code, out, err = _run(capsys, log, '--params', 'leakage_opening', '--starts', '1',
                          '--max-evaluations', '1', '--out', tmp_path / 'id')
    assert code == 1
    assert 'the fit did not converge' in err and 'nothing written to' in err
    assert not (tmp_path / 'id').exists()


def test_a_realtime_log_is_replayed_on_the_ticks_the_plant_recorded(episode, tmp_path, capsys):
    """A realtime plant's log: states at jittered ticks, each with the tick record the plant
    puts in its diagnostics (docs/interfaces.md), one record lost on the way. It is replayed on
    those ticks, the intervals beside the lost one estimated from the stamps and counted in one
    line."""
    rng = np.random.default_rng(4)
    size = episode.command.size
    durations = PERIOD * rng.uniform(0.7, 1.3, size)
    substeps = np.ceil(4 * durations / PERIOD - 1e-9)
    plant = TRUE_PLANT.replace(loop_delay=0.0)   # a realtime plant emulates no delay
    replay = simulate_recorded(plant, PERIOD, episode.command, episode.load,
                               initial_state(plant, float(episode.position[0])),
                               tick_durations=durations, tick_substeps=substeps)
    # The record of row k is what the tick before state k integrated: interval k - 1.
    ticks = {'tick': np.arange(size) + 1.0,
             'tick_duration': np.concatenate(([PERIOD], durations[:-1])),
             'tick_substeps': np.concatenate(([4.0], substeps[:-1])),
             'applied_command': np.concatenate(([0.0], episode.command[:-1])),
             'applied_load': np.concatenate(([0.0], episode.load[:-1]))}
    lost = 2500
    for values in ticks.values():
        values[lost] = np.nan
    log = tmp_path / 'realtime.mcap'
    write_run(log, replay.time, episode.reference, replay.position, episode.command,
              load=episode.load, diagnostics=ticks, metadata={'label': 'test'})
    code, out, err = _run(capsys, log, '--out', tmp_path / 'id')
    assert code == 0, err
    assert f'{size} ticks of the realtime plant' in out and 'replayed on the ticks' in out
    # Both intervals beside the state without its record: after it, the tick numbers cannot
    # show whether a state was lost in between.
    assert '2 interval(s) between states without their tick record' in out, out
    report = yaml.safe_load((tmp_path / 'id' / 'identification.yaml').read_text())
    estimates = {name: entry['estimate'] for name, entry in report['parameters'].items()}
    assert estimates['leakage_opening'] == pytest.approx(plant.leakage_opening, rel=1e-3)
    assert estimates['bulk_modulus'] == pytest.approx(plant.bulk_modulus, rel=0.02)
    assert estimates['friction_scale'] == pytest.approx(1.5, rel=1e-3)
    assert estimates['loop_delay'] == 0.0
