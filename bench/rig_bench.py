"""Benchmark figures of tuning for a rig (issue 21): do the main job's gains hold on real loops?

``scripts/bench.sh rig_batch`` (:func:`batch_figures`) tunes as the main job does by default
(the rig set of ``ehas_pso_tuner.rig``, 25 particles x 30 iterations) and, for comparison in the
same run, as the main job did before (the paper's plain ITAE in the ideal loop at X0 = 235e-5 m,
25 x 100), then judges both gain sets with the batch kernel on loops they were not tuned on.
``scripts/bench.sh rig_realtime`` (:func:`realtime_figures`) runs the main job's gains and the
default gains alternately on the realtime graph.
"""
import functools
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context

from ehas_fuzzy_controller.control_law import DEFAULT_GAINS
from ehas_load_profile.scenario import ExcavatorScenario, sample
from ehas_plant.parameters import PlantParameters
from ehas_bringup import launcher
from ehas_graph import ros_domain
from ehas_pso_tuner import rig
from ehas_pso_tuner.episode import STATUS_OK, run_episode_batch
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.graph.evaluator import GraphEvaluator
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator, run_tuning

DEFAULT = (DEFAULT_GAINS.error_gain, DEFAULT_GAINS.error_rate_gain, DEFAULT_GAINS.output_gain)
#: The judging conditions: one-period multiples of loop delay with the static valve, and the
#: 100 Hz second-order valve without delay, each at ten X0 from 8e-5 to 300e-5 m.
CONDITIONS = {'delay 0': {'loop_delay': 0.0}, 'delay 1 period': {'loop_delay': 1e-3},
              'delay 2 periods': {'loop_delay': 2e-3},
              '100 Hz valve': {'valve_dynamics': 'second_order'}}
OPENINGS = tuple(float(x) for x in np.linspace(8e-5, 300e-5, 10))
#: Chattering: command total variation over this many times the default gains' in the same
#: condition (the main job's own limit).
CHATTER_RATIO = rig.RIG_CHATTERING_LIMIT


@functools.lru_cache(maxsize=None)
def _tuned(mode):
    """Best gains and tuning wall time of the main job's tuning ``'rig'`` or the old ``'paper'``."""
    if mode == 'rig':
        settings = TuningSettings(**rig.rig_settings(n_particles=25, n_iterations=30))
    else:
        settings = TuningSettings(n_particles=25, n_iterations=100)
    evaluator = make_batch_evaluator(settings)
    evaluator.evaluate([settings.initial_gains])   # numba cache load, outside the timing
    with tempfile.TemporaryDirectory() as directory:
        start = time.perf_counter()
        result = run_tuning(settings, evaluator, checkpoint_path=Path(directory) / 'c.json')
        elapsed = time.perf_counter() - start
    return tuple(result.best_gains), elapsed


def _judge(gains):
    """(chattering or aborted conditions, ITAE ratio at 235e-5 m with a one-period delay)."""
    _, reference, load = sample(ExcavatorScenario(), 1e-3, 20.0)
    vectors, rows = [], []
    for changes in CONDITIONS.values():
        for x0 in OPENINGS:
            vector = PlantParameters(leakage_opening=x0, **changes).to_vector()
            vectors += [vector, vector]
            rows += [DEFAULT, gains]
    itae, status, variation = run_episode_batch(vectors, rows, reference, load,
                                                return_total_variation=True)
    bad = 0
    for default, tuned in zip(range(0, len(rows), 2), range(1, len(rows), 2)):
        bad += bool(status[tuned] != STATUS_OK
                    or variation[tuned] > CHATTER_RATIO * variation[default])
    delayed = PlantParameters(leakage_opening=235e-5, loop_delay=1e-3).to_vector()
    itae_delayed, _ = run_episode_batch([delayed, delayed], [DEFAULT, gains], reference, load)
    return bad, float(itae_delayed[1] / itae_delayed[0])


def batch_figures():
    """Figures of the main job's gains against the default ones, batch kernel.

    Returns
    -------
    list of (str, float, str)
        ``tuned_vs_default_itae_delay1`` (ITAE ratio at 235e-5 m, one-period delay; goal <=
        0.5), ``tuned_chattering_conditions`` (of the 40 conditions, how many abort or chatter;
        goal 0), ``robust_main_job_tuning_s`` (s) and the same two judging figures for the old
        main job's plain-ITAE ideal-loop tuning (``..._paper_tuning``), plus the gains.
    """
    figures = []
    for mode, suffix in (('rig', ''), ('paper', '_paper_tuning')):
        gains, elapsed = _tuned(mode)
        bad, ratio = _judge(gains)
        figures += [(f'tuned_vs_default_itae_delay1{suffix}', round(ratio, 4), '1'),
                    (f'tuned_chattering_conditions{suffix}', bad, f'of {4 * len(OPENINGS)}')]
        figures += [(f'tuned_gain_{name}{suffix}', round(value, 6), unit) for name, value, unit
                    in zip(('KI', 'KP', 'KU'), gains, ('1/m', 's/m', 'V'))]
        if mode == 'rig':
            figures.append(('robust_main_job_tuning_s', round(elapsed, 2), 's'))
    return figures


def realtime_figures(episodes=5):
    """Median realtime ITAE of the main job's gains over the default gains' (alternating).

    Parameters
    ----------
    episodes : int
        20 s realtime episodes per gain set.

    Returns
    -------
    list of (str, float, str)
        ``realtime_tuned_vs_default_itae`` (median ratio; goal <= 0.8), the spread of each set
        (``realtime_itae_spread_default``/``_tuned``: max/min over its episodes, how noisy one
        episode is) and the medians (m s^2).
    """
    gains, _ = _tuned('rig')
    env = ros_domain.isolated_ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        os.environ[key] = env[key]
    nominal = TuningSettings(leakage_openings=(235e-5,))
    with tempfile.TemporaryDirectory() as directory:
        processes = launcher.start_graph(Path(directory), '', env, time_mode='realtime',
                                         plant={'leakage_opening': 235e-5})
        context = Context()
        rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
        node = rclpy.create_node('rig_bench', context=context)
        try:
            client = GraphClient(node, '', timeout=30.0)
            client.wait_for_graph(120.0)
            runs = rig.run_alternating(GraphEvaluator([client], nominal),
                                       {'FLC': DEFAULT, 'PSO-FLC': gains}, episodes)
            client.close()
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            launcher.stop_all(reversed(processes))
    judgement = rig.verdict(runs)
    figures = [('realtime_tuned_vs_default_itae', round(judgement['itae_ratio'], 4), '1')]
    for label, name in (('FLC', 'default'), ('PSO-FLC', 'tuned')):
        values = [run.itae for run in runs[label]]
        finite = [v for v in values if math.isfinite(v)]
        figures.append((f'realtime_itae_median_{name}',
                        statistics.median(values) if len(finite) == len(values) else math.inf,
                        'm s^2'))
        figures.append((f'realtime_itae_spread_{name}',
                        round(max(finite) / min(finite), 3) if finite else math.nan, '1'))
    return figures
