"""Benchmark figures of plant identification (issue 22), registered in scripts/bench.py.

``scripts/bench.sh identify`` (:func:`identify_figures`) records a 20 s closed-loop episode of
the default ``identification`` scenario (fuzzy PI controller, default gains) on a plant far from
Table 2 (``identification_cases.TRUE_PLANT``), identifies it from the position alone with the
default parameters of ``ehas_plant.identification.identify``, and reports the wall time and
the accuracy; then the same with 10 um of white noise on the recorded position (the first
sample kept clean, so the replay starts where the plant did), and the reference driver's
first-order cylinder (another model structure) on the same scenario; last the command line
(``python -m ehas_pso_tuner.identify``, a process of its own as a user runs it) on the 20 s
episode written as a lockstep MCAP log: its wall time from start to the outputs written.
"""
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ehas_load_profile.identification import IdentificationScenario
from ehas_log.bag.episode_log import write_episode_result
from ehas_plant.identification import Experiment, identify, initial_state, simulate_recorded

# The recordings are the identification tests' (beside them, outside the shipped package).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'ehas_ws' / 'src' / 'ehas_pso_tuner'
                       / 'test'))
from identification_cases import (PERIOD, TRUE_PLANT, cylinder_experiment,  # noqa: E402
                                  plant_recording, relative_errors)

#: Standard deviation of the position noise of the noisy run (m), and its seed.
POSITION_NOISE = 10e-6
NOISE_SEED = 1


def _timed_identification(experiment):
    """``(result, wall s, CPU s)``: the machine is shared, the CPU time is the load-free one."""
    start, cpu_start = time.perf_counter(), time.process_time()
    result = identify(experiment)
    return result, time.perf_counter() - start, time.process_time() - cpu_start


def _accuracy(prefix, result):
    errors = relative_errors(result.estimates)
    return [
        (f'{prefix}_leakage_opening_error_percent', _figure(100 * errors['leakage_opening']),
         '%'),
        (f'{prefix}_bulk_modulus_error_percent', _figure(100 * errors['bulk_modulus']), '%'),
        (f'{prefix}_friction_scale_error_percent', _figure(100 * errors['friction_scale']), '%'),
        (f'{prefix}_loop_delay_error_ms', _figure(1e3 * errors['loop_delay']), 'ms'),
        (f'{prefix}_position_fit_percent', round(result.fit_percent['position'], 4), '%'),
        (f'{prefix}_identifiable_parameters', sum(result.identifiable.values()), 'of 4'),
    ]


def _figure(value):
    """Three significant digits: an error of 1e-11 % is a figure, not a zero."""
    return float(f'{value:.3g}')


def _command_line_seconds(episode):
    """Wall time (s) of ``identify LOG --out DIR`` on ``episode`` written as an MCAP log."""
    with tempfile.TemporaryDirectory() as directory:
        log = Path(directory) / 'identification.mcap'
        write_episode_result(log, episode)
        start = time.perf_counter()
        subprocess.run([sys.executable, '-m', 'ehas_pso_tuner.identify', str(log), '--out',
                        str(Path(directory) / 'out')], check=True, capture_output=True)
        return time.perf_counter() - start


def identify_figures():
    """Wall time and accuracy of identifying a 20 s log with the default parameters.

    Returns
    -------
    list of (str, float, str)
        ``identify_20s_s`` (s, goal <= 60), ``identify_20s_cpu_s`` (s),
        ``identify_function_evaluations`` (replays of the experiment, whole or its opening),
        the errors of the four default parameters (%, loop delay in ms), fit (%) and
        identifiable count of the noise-free run, of the noisy run (``identify_noisy_*``,
        with its wall time), of the first-order cylinder (``identify_cylinder_*``), and
        ``identify_command_line_20s_s`` (s): the command line on the 20 s log, Python's
        start, reading the log, fitting and writing the four outputs included.
    """
    scenario = IdentificationScenario()
    episode = plant_recording(scenario)
    # Numba cache load outside the timed runs.
    simulate_recorded(TRUE_PLANT, PERIOD, episode.command[:10], episode.load[:10],
                      initial_state(TRUE_PLANT, episode.position[0]))
    clean = Experiment(PERIOD, episode.command, episode.load, episode.position, name='20 s')
    result, seconds, cpu_seconds = _timed_identification(clean)
    figures = [('identify_20s_s', round(seconds, 2), 's'),
               ('identify_20s_cpu_s', round(cpu_seconds, 2), 's'),
               ('identify_function_evaluations', result.function_evaluations, '')]
    figures += _accuracy('identify', result)
    noise = POSITION_NOISE * np.random.default_rng(NOISE_SEED).standard_normal(
        episode.position.size)
    noise[0] = 0.0
    noisy = Experiment(PERIOD, episode.command, episode.load, episode.position + noise,
                       name='20 s, 10 um noise')
    result, seconds, _ = _timed_identification(noisy)
    figures += [('identify_noisy_20s_s', round(seconds, 2), 's')]
    figures += _accuracy('identify_noisy', result)
    cylinder, seconds, _ = _timed_identification(cylinder_experiment(scenario))
    figures += [('identify_cylinder_20s_s', round(seconds, 2), 's'),
                ('identify_cylinder_position_fit_percent',
                 round(cylinder.fit_percent['position'], 4), '%'),
                ('identify_cylinder_identifiable_parameters',
                 sum(cylinder.identifiable.values()), 'of 4')]
    figures += [('identify_command_line_20s_s', round(_command_line_seconds(episode), 2), 's')]
    return figures
