"""The X0 sweep: per-row metrics of gain sets over leakage openings, plant variants, and the
documented search for a paper-like hand-tuned FLC."""
import itertools
import math

import numpy as np

from ehas_fuzzy_controller.control_law import DEFAULT_GAINS, FuzzyPIGains
from ehas_plant.model import DEFAULT_SUBSTEPS
from ehas_plant.parameters import PlantParameters
from ehas_log import analysis
from ehas_pso_tuner import episode

#: Paper's chattering onset (m) and its tuning opening (m).
PAPER_ONSET = 229e-5
PAPER_TUNING_OPENING = 235e-5
#: Reversal threshold (V) that resolves the few-millivolt converged chattering of stiff gains;
#: the default threshold (1 % of the command's range, at least 1 mV) is about 50 mV here.
FINE_AMPLITUDE = 2e-3
#: A row "chatters" for the screening searches when its command total variation exceeds this
#: multiple of the smooth default-gain run at the same X0 (20-31 V over 20 s), or it aborts.
CHATTER_TV_RATIO = 2.0
#: Plant variants of the sweep: label -> (plant parameter changes, command delay in periods).
VARIANTS = {
    'static valve': {},
    '100 Hz valve': {'valve_dynamics': 'second_order'},
    'delay 1 ms': {'loop_delay': 1e-3},
    'delay 2 ms': {'loop_delay': 2e-3},
}


def gains_tuple(gains):
    """``(KI, KP, KU)`` of a ``FuzzyPIGains`` or a sequence (1/m, s/m, V)."""
    if isinstance(gains, FuzzyPIGains):
        return (float(gains.error_gain), float(gains.error_rate_gain), float(gains.output_gain))
    return tuple(float(g) for g in gains)


def default_gains():
    """The project's default FLC gains ``(KI, KP, KU)``."""
    return gains_tuple(DEFAULT_GAINS)


def run_row(plant, gains, scenario, duration=None, n_substeps=DEFAULT_SUBSTEPS):
    """One episode with traces and its metrics.

    Parameters
    ----------
    plant : PlantParameters
    gains : sequence of float
        ``(KI, KP, KU)``.
    scenario : ExcavatorScenario or FileScenario
    duration : float or None
        Episode length (s).
    n_substeps : int
        Plant integration steps per 1 ms period.

    Returns
    -------
    result : episode.EpisodeResult
    row : dict
        ``status``, ``itae`` (m s^2, inf if aborted), ``max_error`` (m), ``overshoot`` (m),
        ``steady_state_error`` (m), ``total_variation`` (V), ``chattering`` (intervals, s, of
        the default detector), ``fine_chattering`` (with ``FINE_AMPLITUDE``),
        ``fine_amplitude`` (median swing of the fine intervals, V), ``abort_time`` (s or None).
    """
    result = episode.run_episode(plant, FuzzyPIGains(*gains), scenario, duration,
                                 n_substeps=n_substeps)
    n = result.steps
    if n < 2:
        return result, {'status': result.status, 'itae': math.inf, 'max_error': math.nan,
                        'overshoot': math.nan, 'steady_state_error': math.nan,
                        'total_variation': result.total_variation, 'chattering': [],
                        'fine_chattering': [], 'fine_amplitude': 0.0, 'abort_time': 0.0}
    rows = slice(0, n)
    values = analysis.metrics(result.time[rows], result.reference[rows],
                              result.position[rows], result.command[rows])
    fine = analysis.chattering(result.time[rows], result.command[rows],
                               analysis.ChatteringSettings(min_amplitude=FINE_AMPLITUDE))
    row = {
        'status': result.status,
        'itae': result.itae,
        'max_error': values['max_error'],
        'overshoot': values['overshoot'],
        'steady_state_error': values['steady_state_error'],
        'total_variation': result.total_variation,
        'chattering': [list(i) for i in values['chattering']],
        'fine_chattering': [list(i) for i in fine.as_tuples()],
        'fine_amplitude': (float(np.median([i.amplitude for i in fine.intervals]))
                           if fine.intervals else 0.0),
        'abort_time': None if result.status == 'ok' else float(result.time[n - 1]),
    }
    return result, row


def x0_sweep(gain_sets, openings, scenario, duration=None, variants=None, progress=None):
    """Rows of every gain set x plant variant x X0.

    Parameters
    ----------
    gain_sets : dict of str to sequence of float
        Label -> ``(KI, KP, KU)``.
    openings : sequence of float
        X0 (m).
    scenario : ExcavatorScenario or FileScenario
    duration : float or None
        Episode length (s).
    variants : dict or None
        Label -> plant changes (valve dynamics, ``loop_delay``); default ``VARIANTS``.
    progress : callable or None
        ``progress(done, total)`` after each row.

    Returns
    -------
    list of dict
        One row per episode: ``gains`` (label), ``gain_values``, ``variant``, ``x0`` and the
        keys of :func:`run_row`.
    """
    variants = VARIANTS if variants is None else variants
    jobs = list(itertools.product(gain_sets.items(), variants.items(), openings))
    rows = []
    for done, ((label, gains), (variant, changes), x0) in enumerate(jobs, 1):
        plant = PlantParameters(leakage_opening=x0, **changes)
        _, row = run_row(plant, gains, scenario, duration)
        rows.append({'gains': label, 'gain_values': list(gains), 'variant': variant, 'x0': x0,
                     **row})
        if progress:
            progress(done, len(jobs))
    return rows


def screen(gains, openings, reference, load, plant=None, n_substeps=DEFAULT_SUBSTEPS):
    """ITAE, status and command total variation of gain sets x openings in batches.

    Parameters
    ----------
    gains : array_like, shape (G, 3)
        ``[KI, KP, KU]`` rows.
    openings : sequence of float
        X0 (m).
    reference, load : ndarray
        Scenario on the control grid.
    plant : PlantParameters or None
        Base plant (default ``PlantParameters()``).
    n_substeps : int
        Plant integration steps per period.

    Returns
    -------
    itae, status, total_variation : ndarray, shape (G, len(openings))
    """
    gains = np.atleast_2d(np.asarray(gains, dtype=np.float64))
    pvecs = episode.plant_vectors(plant or PlantParameters(), openings)
    n_open = len(openings)
    itae, status, tv = episode.run_episode_batch(
        np.tile(pvecs, (gains.shape[0], 1)), np.repeat(gains, n_open, axis=0), reference, load,
        n_substeps=n_substeps, return_total_variation=True)
    shape = (gains.shape[0], n_open)
    return itae.reshape(shape), status.reshape(shape), tv.reshape(shape)


def chatters(status, total_variation, smooth_total_variation):
    """Screening flag: aborted, or total variation above ``CHATTER_TV_RATIO`` x the smooth run."""
    return (status != episode.STATUS_OK) | (
        total_variation > CHATTER_TV_RATIO * np.asarray(smooth_total_variation))


def onset(flags, openings):
    """First X0 (m) whose flag is set, or None."""
    hits = np.flatnonzero(flags)
    return float(openings[hits[0]]) if hits.size else None


def paper_like_search(config, reference, load, progress=None):
    """Search gains that track at 8e-5 m and start chattering as close as possible to 229e-5 m.

    Grid ``config.search_*_gains`` x ``config.search_openings``, screened by
    :func:`chatters` against the default gains at each X0. Admissible: no chattering and an
    ITAE no worse than the default gains' at the smallest X0 (it tracks as in Fig. 15). Score:
    ``|log(onset / 229e-5)|``; ties go to the lower ITAE at the smallest X0. The winner's onset
    is then refined by bisection between its last smooth and first chattering X0 (8 steps).

    Returns
    -------
    dict
        ``gains``, ``onset`` (refined, m, None if it never chatters), ``grid_onset``,
        ``itae_small`` (m s^2), ``candidates`` (grid size), ``admissible`` (count),
        ``onset_histogram`` (grid onset -> count of admissible gain sets).
    """
    openings = np.asarray(config.search_openings)
    grid = np.array(list(itertools.product(config.search_error_gains,
                                           config.search_error_rate_gains,
                                           config.search_output_gains)))
    _, _, smooth_tv = screen([default_gains()], openings, reference, load)
    base_itae, _, _ = screen([default_gains()], openings[:1], reference, load)
    itae = np.empty((grid.shape[0], openings.size))
    status = np.empty_like(itae, dtype=np.int64)
    tv = np.empty_like(itae)
    chunk = 25
    for start in range(0, grid.shape[0], chunk):
        block = slice(start, start + chunk)
        itae[block], status[block], tv[block] = screen(grid[block], openings, reference, load)
        if progress:
            progress(min(start + chunk, grid.shape[0]), grid.shape[0])
    flags = chatters(status, tv, smooth_tv[0])
    admissible = ~flags[:, 0] & (itae[:, 0] <= base_itae[0, 0])
    onsets = [onset(f, openings) for f in flags]
    histogram = {}
    best, best_key = None, None
    for index in np.flatnonzero(admissible):
        x = onsets[index]
        histogram[x] = histogram.get(x, 0) + 1
        key = (abs(math.log(x / PAPER_ONSET)) if x else math.inf, itae[index, 0])
        if best_key is None or key < best_key:
            best, best_key = index, key
    if best is None:
        return {'gains': None, 'onset': None, 'grid_onset': None, 'itae_small': None,
                'candidates': int(grid.shape[0]), 'admissible': 0, 'onset_histogram': {}}
    gains = tuple(float(g) for g in grid[best])
    refined = onsets[best]
    if refined is not None:
        first = int(np.flatnonzero(flags[best])[0])
        low, high = float(openings[first - 1]), float(openings[first])
        for _ in range(8):
            middle = 0.5 * (low + high)
            _, s, t = screen([gains], [middle], reference, load)
            _, _, smooth = screen([default_gains()], [middle], reference, load)
            if chatters(s, t, smooth[0])[0, 0]:
                high = middle
            else:
                low = middle
        refined = high
    return {'gains': gains, 'onset': refined, 'grid_onset': onsets[best],
            'itae_small': float(itae[best, 0]), 'candidates': int(grid.shape[0]),
            'admissible': int(np.count_nonzero(admissible)),
            'onset_histogram': {('never' if k is None else f'{k:.3g}'): v
                                for k, v in sorted(histogram.items(),
                                                   key=lambda kv: math.inf if kv[0] is None
                                                   else kv[0])}}
