"""Tuning for a real rig: the rig-like uncertainty set and the realtime verification.

The paper tunes in the ideal loop: the command computed from the sample at ``t_k`` acts over
``[t_k, t_{k+1})`` on a valve without dynamics. A rig delivers the command later (sampling,
computation, bus, driver) to a valve with its own lag, and gains tuned at the edge of a limit
cycle of the ideal loop chatter there (docs/rig-tuning.md has the numbers). The main job
therefore tunes over :data:`RIG_UNCERTAINTY` (worst case of the ITAE relative to the default
gains, chattering counted as infeasible) and judges the result where it will run: on the
realtime graph, alternating episodes of the default and the tuned gains
(:func:`run_alternating`, :func:`verdict`).
"""
import dataclasses
import math
import statistics

import numpy as np

from ehas_plant.parameters import PlantParameters
from ehas_log import analysis
from ehas_pso_tuner.errors import GraphError, TunerError, check_integer

#: A gain margin: the valve gain k_v (flow per volt: the valve, the supply, the oil's
#: temperature) up to this factor above Table 2. Without it the worst case pushes the gains to
#: the edge of the ideal corner's limit cycle, where 5 % more loop gain made them chatter
#: (docs/rig-tuning.md).
RIG_VALVE_GAIN_MARGIN = 1.3
_HIGH_VALVE_GAIN = RIG_VALVE_GAIN_MARGIN * PlantParameters().valve_gain
#: The rig-like uncertainty set of the main job: the ideal static valve and a second-order
#: servo valve of 50-200 Hz (314-1257 rad/s), a loop delay from none to two control periods
#: (the realtime graph's measured sample-to-valve latency lies inside it), the leakage
#: opening X0 from new (8e-5 m) to worn (300e-5 m), log-uniform because chattering sets in at
#: small X0 and the paper's phenomenon at large X0, and the valve gain up to the margin.
RIG_UNCERTAINTY = ('valve_dynamics choice static second_order',
                   'valve_natural_frequency loguniform 314 1257',
                   'loop_delay uniform 0 2e-3',
                   'leakage_opening loguniform 8e-5 300e-5',
                   f'valve_gain uniform {PlantParameters().valve_gain!r} {_HIGH_VALVE_GAIN!r}')
#: Variants sampled from the rig set: 8 per valve model.
RIG_VARIANTS = 16
#: The ideal loop (no delay, static valve) at the smallest and the largest X0 of the set, at
#: the high valve gain, are variants too: the design rarely lands in that corner, where the
#: stiffest gains chatter first (at 8e-5 m), and the paper's own case lies at the large end.
RIG_NOMINAL_LEAKAGE_OPENINGS = (8e-5, 300e-5)
#: The nominal plant of the rig set (the corners): Table 2 with the high valve gain.
RIG_PLANT = f'valve_gain {_HIGH_VALVE_GAIN!r}'
#: A tuned episode is chattering (infeasible) past this many times the default gains' command
#: total variation on the same variant: tracking gains stay within 1.0-1.7 x of it, gains at
#: a limit cycle reach 15-1000 x (docs/rig-tuning.md).
RIG_CHATTERING_LIMIT = 2.0
#: Loop delay of the lockstep verification episodes (s): one control period, the delay a
#: sampled loop with a command issued right after its sample has at the least.
NOMINAL_LOOP_DELAY = 1e-3
#: Realtime episodes per gain set in the verification (alternating default, tuned, ...).
REALTIME_EPISODES = 3


def rig_settings(**settings):
    """Tuning settings of the rig-like robust tuning (a dict for ``TuningSettings``).

    Parameters
    ----------
    **settings
        Further settings (budget, seed, duration, ...), applied last.

    Returns
    -------
    dict
    """
    return dict(plant=RIG_PLANT, uncertainty='; '.join(RIG_UNCERTAINTY), n_variants=RIG_VARIANTS,
                include_nominal_plant=True, leakage_openings=RIG_NOMINAL_LEAKAGE_OPENINGS,
                aggregate='worst', cost='relative_itae', chattering_limit=RIG_CHATTERING_LIMIT,
                **settings)


@dataclasses.dataclass(frozen=True)
class RealtimeRun:
    """One realtime episode of the verification and what it measured.

    Attributes
    ----------
    label : str
        Gain set label (``'FLC'`` or ``'PSO-FLC'``).
    gains : tuple of float
        ``(KI, KP, KU)``.
    status, reason : str
        How the episode ended (``'completed'``, a limit, ``'failed'``) and why.
    ending : str
        Why it ended, from the nodes' own accounting (``GraphEpisode.ending``; ``'failed'``
        when no episode result came back).
    itae : float
        ITAE on the wall-clock grid (m s^2), ``inf`` unless completed.
    total_variation : float
        Command total variation over the recorded commands (V).
    chattering : list
        Chattering intervals of the command, ``[start, end]`` (s).
    chattering_time : float
        Their total duration (s).
    missed_fraction : float
        Largest missed share of the plant's and the controller's periods.
    latency : dict
        The loop's latencies in the episode (``GraphEpisode.latency``: ``sample_to_command``,
        ``sample_to_apply``, ``arrival_to_apply``, each with ``median_s`` and ``p99_s``), the
        delay the gains really met; empty when none was reported.
    log : str
        File name of the episode's MCAP log ('' if none was written).
    """

    label: str
    gains: tuple
    status: str
    reason: str
    ending: str
    itae: float
    total_variation: float
    chattering: list
    chattering_time: float
    missed_fraction: float
    latency: dict
    log: str

    def to_dict(self):
        """Plain builtins for ``summary.yaml``."""
        return dataclasses.asdict(self)


def _measure(label, gains, episode, error, log_name):
    if episode is None:
        return RealtimeRun(label, gains, 'failed', error, 'failed', math.inf, math.nan, [],
                           math.nan, math.nan, {}, '')
    columns = [np.asarray(getattr(episode, name), dtype=np.float64)
               for name in ('time', 'reference', 'position', 'command')]
    # An aborted episode's arrays end in NaN where the loop stopped, not all at the same sample
    # (the reference runs ahead of the state): its metrics are those of the samples it has.
    finite = np.logical_and.reduce([np.isfinite(column) for column in columns])
    total_variation, intervals, chattering_time = math.nan, [], math.nan
    if finite.sum() >= 2:
        metrics = analysis.metrics(*(column[finite] for column in columns))
        total_variation = metrics['total_variation']
        intervals = [list(interval) for interval in metrics['chattering']]
        chattering_time = metrics['chattering_time']
    return RealtimeRun(label, gains, episode.status, episode.reason, episode.ending,
                       float(episode.itae), total_variation, intervals, chattering_time,
                       float(episode.missed_fraction), dict(episode.latency or {}), log_name)


def run_alternating(graph_evaluator, gain_sets, episodes, record_dir=None, announce=None):
    """Run each gain set ``episodes`` times on a realtime graph, alternating between the sets.

    Alternating spreads the machine's slow drifts (load, thermal) over every set alike, so
    that their difference measures the gains, not the moment they ran.

    Parameters
    ----------
    graph_evaluator : ehas_pso_tuner.graph.evaluator.GraphEvaluator
        On a realtime graph (one copy, one leakage opening).
    gain_sets : dict
        Label -> ``(KI, KP, KU)``.
    episodes : int
        Episodes per gain set, >= 1.
    record_dir : pathlib.Path, optional
        Directory of the episodes' MCAP logs (``<label>_<n>.mcap``); None records nothing.
    announce : callable, optional
        ``announce(text)`` before each episode (a progress line).

    Returns
    -------
    dict
        Label -> list of :class:`RealtimeRun`, in run order.

    Raises
    ------
    TunerError
        If the graph is not in realtime mode or ``episodes`` < 1.
    """
    if graph_evaluator.mode != 'realtime':
        raise TunerError(f'the realtime verification needs a realtime graph, not '
                         f'{graph_evaluator.mode!r} mode')
    episodes = check_integer('episodes', episodes, 1, 1000)
    runs = {label: [] for label in gain_sets}
    for number in range(1, episodes + 1):
        for label, gains in gain_sets.items():
            name = f'{label.lower().replace("-", "_")}_{number}.mcap'
            path = None if record_dir is None else record_dir / name
            if announce is not None:
                announce(f'{label} realtime episode {number} of {episodes}')
            try:
                run = graph_evaluator.run_gains(gains, path, {'label': f'{label} (realtime)'})
                episode, error = run.episodes[0], run.errors[0]
            except GraphError as failure:
                episode, error = None, str(failure)
            written = path is not None and episode is not None and path.exists()
            runs[label].append(_measure(label, tuple(gains), episode, error,
                                        name if written else ''))
    return runs


def _median(values):
    values = [v for v in values if not math.isnan(v)]
    return statistics.median(values) if values else math.nan


def verdict(runs, default_label='FLC', tuned_label='PSO-FLC'):
    """Whether the realtime episodes say the tuned gains beat the default ones.

    The tuned gains are better only if every one of their episodes completed, their median
    ITAE is below the default's, and they chatter no longer than the default gains (median
    chattering time, +0.1 s of tolerance for the detector's edges).

    Parameters
    ----------
    runs : dict
        From :func:`run_alternating`.
    default_label, tuned_label : str

    Returns
    -------
    dict
        ``tuned_better`` (bool), ``reason`` (str), ``itae_ratio`` (median tuned / median
        default), the medians of ITAE (m s^2), chattering time (s) and total variation (V)
        per label, and the run-to-run spread ``itae_spread`` (max/min per label).
    """
    summary = {}
    for label in (default_label, tuned_label):
        values = [run.itae for run in runs[label]]
        finite = [v for v in values if math.isfinite(v)]
        summary[label] = {
            'itae_median': _median(values) if len(finite) == len(values) else math.inf,
            'itae_spread': max(finite) / min(finite) if finite and min(finite) > 0 else math.nan,
            'chattering_time_median': _median([run.chattering_time for run in runs[label]]),
            'total_variation_median': _median([run.total_variation for run in runs[label]]),
            'completed': sum(run.status == 'completed' for run in runs[label]),
            # The delay these episodes met: the median over episodes of each one's median.
            'sample_to_apply_median_s': _median(
                [(run.latency.get('sample_to_apply') or {}).get('median_s', math.nan)
                 for run in runs[label]]),
            'episodes': len(values),
        }
    default, tuned = summary[default_label], summary[tuned_label]
    ratio = (tuned['itae_median'] / default['itae_median']
             if math.isfinite(default['itae_median']) and default['itae_median'] > 0
             else math.nan)
    if tuned['completed'] < tuned['episodes']:
        better, reason = False, (f"{tuned['episodes'] - tuned['completed']} of "
                                 f"{tuned['episodes']} realtime episodes of the tuned gains "
                                 'did not complete')
    elif not math.isfinite(ratio):
        better, reason = False, 'the default gains did not complete their realtime episodes'
    elif ratio >= 1.0:
        better, reason = False, (f'their median realtime ITAE is {ratio:.2f} x the default '
                                 "gains'")
    elif tuned['chattering_time_median'] > default['chattering_time_median'] + 0.1:
        better, reason = False, (f"they chatter {tuned['chattering_time_median']:.2f} s "
                                 f"(median) against {default['chattering_time_median']:.2f} s")
    else:
        better, reason = True, (f'median realtime ITAE {ratio:.2f} x the default gains\', no '
                                'more chattering')
    return {'tuned_better': better, 'reason': reason, 'itae_ratio': ratio,
            default_label: default, tuned_label: tuned}
