"""Where the paper's chattering comes from: the same episodes with coarse fixed-step
integrators beside the converged solution, over X0 and the (unpublished) dead volume."""
import numpy as np

from ehas_plant.model import DEFAULT_SUBSTEPS
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner import episode
from study import sweep

#: label -> (integrator, steps per 1 ms control period): what a 2013 fixed-step Simulink model
#: might have used (ode1 / ode4 at 1 ms or 0.5 ms), and the converged default.
SOLVERS = {
    'Euler 1 ms': ('euler', 1),
    'Euler 0.5 ms': ('euler', 2),
    'RK4 1 ms': ('rk4', 1),
    'RK4 0.5 ms': ('rk4', 2),
    'converged (RK4 0.25 ms)': ('rk4', DEFAULT_SUBSTEPS),
}
CONVERGED = 'converged (RK4 0.25 ms)'


def _ranges(flags, openings):
    """Runs of consecutive flagged openings as ``[[first, last], ...]`` (m)."""
    out = []
    for index in np.flatnonzero(flags):
        if out and out[-1][2] == index - 1:
            out[-1][1], out[-1][2] = float(openings[index]), index
        else:
            out.append([float(openings[index]), float(openings[index]), index])
    return [[a, b] for a, b, _ in out]


def solver_study(gain_sets, config, reference, load, progress=None):
    """Failure map of every solver x dead volume x gain set over ``config.solver_openings``.

    A row fails at an X0 when its episode aborts (diverged, stroke or error limit) or, for a
    coarse solver, when its command total variation exceeds ``sweep.CHATTER_TV_RATIO`` times
    the converged run's (same gains, dead volume and X0): the coarse solution chatters where the
    converged one does not.

    Returns
    -------
    list of dict
        ``gains``, ``dead_volume`` (m^3), ``solver``, ``onset`` (first failing X0, m, or None),
        ``failing`` (ranges of failing X0, m), ``kinds`` (status name or 'chatters' -> count),
        ``itae`` and ``total_variation`` per X0.
    """
    openings = np.sort(np.asarray(config.solver_openings))
    jobs = [(g, v) for g in gain_sets for v in config.dead_volumes]
    rows = []
    for done, (label, dead_volume) in enumerate(jobs, 1):
        gains = gain_sets[label]
        results = {}
        for solver, (integrator, steps) in SOLVERS.items():
            plant = PlantParameters(dead_volume=dead_volume, integrator=integrator)
            results[solver] = sweep.screen([gains], openings, reference, load, plant, steps)
        _, _, converged_tv = results[CONVERGED]
        for solver, (itae, status, tv) in results.items():
            status, tv, itae = status[0], tv[0], itae[0]
            aborted = status != episode.STATUS_OK
            chattering = ~aborted & (tv > sweep.CHATTER_TV_RATIO * converged_tv[0])
            if solver == CONVERGED:
                chattering[:] = False
            flags = aborted | chattering
            kinds = {}
            for a, c, s in zip(aborted, chattering, status):
                if a or c:
                    kind = episode.STATUS_NAMES[s] if a else 'chatters'
                    kinds[kind] = kinds.get(kind, 0) + 1
            rows.append({'gains': label, 'dead_volume': dead_volume, 'solver': solver,
                         'onset': sweep.onset(flags, openings),
                         'failing': _ranges(flags, openings), 'kinds': kinds,
                         'openings': openings.tolist(), 'itae': itae.tolist(),
                         'total_variation': tv.tolist(),
                         'status': [episode.STATUS_NAMES[s] for s in status]})
        if progress:
            progress(done, len(jobs))
    return rows


def onset_episode(gains, solver, dead_volume, x0, scenario, duration=None):
    """Traces and metrics of one solver run (for the onset's time and the figures).

    Returns
    -------
    result, row
        As :func:`sweep.run_row`.
    """
    integrator, steps = SOLVERS[solver]
    plant = PlantParameters(leakage_opening=x0, dead_volume=dead_volume, integrator=integrator)
    return sweep.run_row(plant, gains, scenario, duration, n_substeps=steps)
