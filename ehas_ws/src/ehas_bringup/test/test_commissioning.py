"""The commissioning workflow of docs/identification.md on the simulated plant, end to end.

A plant far from Table 2 (X0 150e-5 m, 0.6 x the bulk modulus, 1.5 x the friction, a 1.25 ms
loop delay), which the identifier is not told, plays the rig: ``scripts/run_sim.sh --episode
--record`` records an identification episode on the lockstep graph, ``scripts/identify`` turns
it into a plant file and an uncertainty set, ``python -m ehas_pso_tuner.tuning`` tunes over that
set (a tiny budget), ``scripts/param load`` puts the gains on the controller of a running graph
of the same plant, and one more episode completes with them.
"""
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ehas_bringup import launcher
from ehas_bringup.run_graph import STARTED
from ehas_graph import parameter_files
from ehas_plant.parameters import FRICTION_FIELDS, PlantParameters
from ehas_pso_tuner.graph.client import GraphClient

SCRIPTS = Path(__file__).resolve().parents[4] / 'scripts'
TABLE2 = PlantParameters()
FRICTION = 1.5
#: The rig's plant (written as YAML floats: PyYAML reads 150e-5 as a string).
RIG = {'leakage_opening': 0.0015, 'bulk_modulus': 0.6 * TABLE2.bulk_modulus,
       'loop_delay': 0.00125,
       **{name: FRICTION * getattr(TABLE2, name) for name in FRICTION_FIELDS}}
#: The identification scenario's shortest default length (seven steps of 1.25 s and a chirp), s.
RECORD_DURATION = 10.0
#: run_sim.sh's summary of an episode the controller's watchdog ended (docs/interfaces.md).
WATCHDOG_ENDING = re.compile(r'episode \d+ (watchdog_disarm|driver_silence):')
#: The realtime recording's controller feedback timeout (s; default 0.05): see its test.
FEEDBACK_TIMEOUT = 1.0


def _run(run_reaping, env, *argv, timeout=180):
    done = run_reaping(argv, env, timeout)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


def test_record_identify_tune_load_and_run_again(run_reaping, ros_env, ros_node, processes,
                                                 tmp_path):
    log = tmp_path / 'identification.mcap'
    rig = [('-p', f'plant:{name}:={value!r}') for name, value in RIG.items()]
    out = _run(run_reaping, ros_env, 'bash', SCRIPTS / 'run_sim.sh', '--log-dir',
               tmp_path / 'record',
               '--episode', '--record', log, '--scenario', 'identification',
               '--duration', RECORD_DURATION, '-p', f'load_profile:duration:={RECORD_DURATION!r}',
               *[part for pair in rig for part in pair])
    assert 'completed: 10000 of 10000 steps' in out and f'episode log written to {log}' in out
    started = dict(STARTED.findall(out))
    assert not any(launcher.pid_running(int(pid)) for pid in started.values())

    out = _run(run_reaping, ros_env, SCRIPTS / 'identify', log, '--out', tmp_path / 'id')
    assert 'on the control grid (lockstep)' in out and 'NOT identifiable' not in out
    plant = parameter_files.load((tmp_path / 'id' / 'identified_plant.yaml').read_text())
    identified = TABLE2.replace(**plant['/**']['ros__parameters'])
    assert identified.leakage_opening == pytest.approx(RIG['leakage_opening'], rel=0.05)
    assert identified.bulk_modulus == pytest.approx(RIG['bulk_modulus'], rel=0.10)
    for name in FRICTION_FIELDS:
        assert getattr(identified, name) == pytest.approx(RIG[name], rel=0.10)

    settings = yaml.safe_load((tmp_path / 'id' / 'uncertainty.yaml').read_text())
    settings.update(n_particles=3, n_iterations=1, n_variants=2, duration=2.0,
                    output_dir=str(tmp_path / 'tuning'))
    config = tmp_path / 'tuning.yaml'
    config.write_text(yaml.safe_dump(settings))
    out = _run(run_reaping, ros_env, sys.executable, '-m', 'ehas_pso_tuner.tuning', '--config',
               config, '--quiet')
    assert 'best fitness' in out
    gains_file = tmp_path / 'tuning' / 'best_gains.yaml'
    gains = parameter_files.load(gains_file.read_text())
    gains = next(iter(parameter_files.sections(gains)))[1]

    processes.extend(launcher.start_graph(tmp_path / 'graph', 'rig', ros_env, plant=RIG))
    client = GraphClient(ros_node, 'rig', timeout=20.0)
    try:
        client.wait_for_graph(timeout=60.0)
        _run(run_reaping, ros_env, SCRIPTS / 'param', 'load', '/rig/fuzzy_controller', gains_file,
             '--timeout', '20')
        assert client.get_gains() == pytest.approx(
            (gains['error_gain'], gains['error_rate_gain'], gains['output_gain']))
        episode = client.run_episode(duration=2.0)
        assert episode.status == 'completed', episode.summary()
    finally:
        client.close()


@pytest.mark.serial  # its realtime episodes' jitter is what it identifies: run alone
def test_a_realtime_log_of_the_sim_plant_is_identified(run_reaping, ros_env, tmp_path):
    """The realtime goals of issue 22: X0 within 10 %, the bulk modulus and the friction within
    20 %, from a realtime log replayed on the ticks the plant recorded (actuator/diagnostics
    with diagnostics_decimation 1): the replay sees the input the plant integrated, however
    the timers jittered and missed periods, so the loop's latency is in the ticks and the loop
    delay left to fit is the plant's own, 0 (realtime mode emulates none). Resampled onto the
    control grid instead, the bulk modulus was off by 27-139 % on the loaded shared machine
    (performance-log, 2026-12-22)."""
    rig = {name: value for name, value in RIG.items() if name != 'loop_delay'}
    rig['diagnostics_decimation'] = 1
    # The test is of the identification, not of the loop: at load 10-15 on the two cores the
    # default 50 ms feedback_timeout disarmed the controller in most recordings (the plant
    # integrates a stall as at most 10 periods, and records it, so a longer one loses nothing
    # for the replay). It records again, at most three times in all, when a loaded machine
    # spoiled the recording all the same: the watchdog disarmed (the ending watchdog_disarm or
    # driver_silence), or the loop stalled for more than 50 periods without the plant's tick
    # record, which identify refuses to bridge.
    for attempt in range(3):
        log = tmp_path / f'realtime_{attempt}.mcap'
        recorded = run_reaping(
            ['bash', SCRIPTS / 'run_sim.sh', '--mode', 'realtime',
             '--log-dir', tmp_path / f'record_{attempt}', '--episode', '--record', log,
             '--scenario', 'identification', '--duration', RECORD_DURATION,
             '-p', f'load_profile:duration:={RECORD_DURATION!r}',
             '-p', f'fuzzy_controller:feedback_timeout:={FEEDBACK_TIMEOUT!r}',
             *[part for name, value in rig.items()
               for part in ('-p', f'plant:{name}:={value!r}')]], ros_env, 180)
        out = recorded.stdout
        if recorded.returncode != 0 and WATCHDOG_ENDING.search(out):
            continue
        assert recorded.returncode == 0 and f'episode log written to {log}' in out, (
            out[-3000:] + recorded.stderr[-3000:])
        identified = subprocess.run([str(SCRIPTS / 'identify'), str(log), '--out',
                                     str(tmp_path / 'id')], env=ros_env, capture_output=True,
                                    text=True, timeout=180)
        if identified.returncode == 0 or 'without a state' not in identified.stderr:
            break
    assert recorded.returncode == 0, out[-3000:]
    assert identified.returncode == 0, identified.stdout[-3000:] + identified.stderr[-3000:]
    out = identified.stdout
    assert 'replayed on the ticks it integrated' in out and 'chamber pressures fitted' in out
    report = yaml.safe_load((tmp_path / 'id' / 'identification.yaml').read_text())
    estimates = report['parameters']
    assert estimates['leakage_opening']['estimate'] == pytest.approx(RIG['leakage_opening'],
                                                                     rel=0.10)
    assert estimates['bulk_modulus']['estimate'] == pytest.approx(RIG['bulk_modulus'],
                                                                  rel=0.20)
    assert estimates['friction_scale']['estimate'] == pytest.approx(FRICTION, rel=0.20)
    best_delay = min(report['loop_delay_costs'], key=lambda entry: entry[1])[0]
    assert best_delay == 0.0, report['loop_delay_costs']
    assert report['fit_percent']['position'] > 95.0
