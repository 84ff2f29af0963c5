"""Plant identification from recorded episodes: output-error fit of plant parameters (ROS-free).

:func:`identify` fits chosen plant parameters so that the replay of the recorded commands
(:func:`ehas_plant.replay.simulate_recorded`) matches the measurements of several experiments
at once: output error, bounded nonlinear least squares with multi-start, the loop delay searched
on its substep grid. :mod:`ehas_plant.identification_result` turns the optimum into estimates,
standard errors, correlations and identifiability. The method and its reasons are in
docs/identification.md.
"""
import dataclasses
import math

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from ehas_plant import model
from ehas_plant.errors import PlantError, check_number
from ehas_plant.identification_result import LOOP_DELAY, IdentificationResult, summarise
from ehas_plant.parameters import FRICTION_FIELDS, FRICTION_SCALE, PlantParameters
from ehas_plant.replay import (MINIMUM_DURATION, SIGNALS, Experiment, SimulatedRecord,
                               fit_percent, initial_state, replay_trace, simulate_recorded)

__all__ = ['DEFAULT_PARAMETER_NAMES', 'Experiment', 'IdentificationResult', 'MINIMUM_DURATION',
           'SIGNALS', 'SimulatedRecord', 'fit_percent', 'identifiable_names', 'identify',
           'initial_state', 'simulate_recorded']

#: The parameters :func:`identify` fits unless told otherwise.
DEFAULT_PARAMETER_NAMES = ('leakage_opening', 'bulk_modulus', FRICTION_SCALE, LOOP_DELAY)
#: Default search range of a positive parameter: its initial value divided and multiplied by this.
DEFAULT_RANGE_FACTOR = 100.0
#: Default upper bound of the loop delay search, in control periods.
DEFAULT_MAX_LOOP_DELAY_PERIODS = 5
#: Residual per sample (in signal ranges) after a simulation diverged, and the largest one
#: counted: finite, so that the optimiser can step back, and far above any fit (a replay ten
#: ranges off is as wrong as a diverged one, and must not outweigh the rest by 1e70).
_DIVERGED_RESIDUAL = 10.0
#: Relative finite-difference step in the fit coordinates: far above the round-off of a 20 s
#: replay (about 1e-14 of the signal) yet small against the curvature of the cost.
_DIFF_STEP = 1e-6
#: Screening samples per start (scrambled Sobol points in the bounds).
_SCREENING_PER_START = 32
#: The starts and the coarse loop delay search fit the first this many seconds of each
#: experiment: an open-loop replay accumulates every error of the parameters as drift, so a
#: short horizon has fewer local minima and costs less; the full records refine the result.
_OPENING_DURATION = 5.0


@dataclasses.dataclass(frozen=True)
class _Coordinate:
    """How one continuous parameter is fitted: ``theta = log(p / p0)`` or ``(p - p0) / span``.

    Positive parameters are fitted in the logarithm, so that parameters orders of magnitude
    apart take steps of the same size and a step can never make one negative.
    """

    name: str
    initial: float
    lower: float
    upper: float
    logarithmic: bool

    def to_fit(self, value):
        if self.logarithmic:
            return math.log(value / self.initial)
        return (value - self.initial) / (self.upper - self.lower)

    def from_fit(self, theta):
        if self.logarithmic:
            return self.initial * math.exp(theta)
        return self.initial + theta * (self.upper - self.lower)

    def derivative(self, value):
        """``dp / dtheta`` at ``value`` (the parameter's unit)."""
        return value if self.logarithmic else self.upper - self.lower


def identifiable_names():
    """Names :func:`identify` accepts: every numeric plant field and ``friction_scale``."""
    return tuple(name for name, spec in PlantParameters.specs().items()
                 if not spec.choices) + (FRICTION_SCALE,)


def _bounds_of(name, initial, spec, given):
    """Search range of a continuous parameter: ``given`` or the default around ``initial``."""
    minimum, maximum = (0.0, math.inf) if spec is None else (spec.minimum, spec.maximum)
    exclusive = spec is None or spec.exclusive_minimum
    if given is None:
        if initial > 0.0 and minimum >= 0.0:
            return initial / DEFAULT_RANGE_FACTOR, min(initial * DEFAULT_RANGE_FACTOR, maximum)
        if math.isfinite(minimum) and math.isfinite(maximum) and not exclusive:
            return minimum, maximum
        raise PlantError(f'{name} starts at {initial!r}, so it has no default search range; '
                         f'give bounds={{{name!r}: (lower, upper)}}')
    try:
        lower, upper = (check_number(f'bounds[{name!r}]', value, '') for value in given)
    except (TypeError, ValueError):
        raise PlantError(f'bounds[{name!r}] = {given!r} is not allowed; use (lower, upper) in '
                         f'its SI unit') from None
    low_ok = lower > minimum if exclusive else lower >= minimum
    if not (low_ok and lower < upper <= maximum and lower <= initial <= upper):
        allowed = f'{"(" if exclusive else "["}{minimum:g}, {maximum:g}]'
        raise PlantError(f'bounds[{name!r}] = {given!r} is not allowed; use lower < upper within '
                         f'the allowed range {allowed} that contain the initial value '
                         f'{initial!r}')
    return lower, upper


def _coordinates(base, names, bounds):
    specs = PlantParameters.specs()
    coordinates = []
    for name in names:
        if name == LOOP_DELAY:
            continue
        initial = 1.0 if name == FRICTION_SCALE else float(getattr(base, name))
        lower, upper = _bounds_of(name, initial, specs.get(name), bounds.get(name))
        coordinates.append(_Coordinate(name, initial, lower, upper, lower > 0.0))
    return tuple(coordinates)


def _delay_grid(base, control_period, substeps, given):
    """Loop delay search range as substep counts ``(lowest, highest, initial)``."""
    resolution = control_period / substeps
    if given is None:
        lower, upper = 0.0, DEFAULT_MAX_LOOP_DELAY_PERIODS * control_period
    else:
        spec = PlantParameters.specs()[LOOP_DELAY]
        lower, upper = _bounds_of(LOOP_DELAY, base.loop_delay, spec, given)
    lowest = math.ceil(lower / resolution - 1e-9)
    highest = math.floor(upper / resolution + 1e-9)
    if highest < lowest:
        raise PlantError(f'bounds[{LOOP_DELAY!r}] = {given!r} s holds no multiple of the '
                         f'resolution {resolution:g} s (control_period / substeps)')
    initial = min(max(round(base.loop_delay / resolution), lowest), highest)
    return lowest, highest, initial


def _check_experiments(experiments, base, fit_delay):
    if isinstance(experiments, Experiment):
        experiments = (experiments,)
    experiments = tuple(experiments)
    if not experiments or not all(isinstance(e, Experiment) for e in experiments):
        raise PlantError('experiments must be a non-empty sequence of Experiment')
    limit = base.max_command_voltage
    for experiment in experiments:
        label = f'experiment {experiment.name!r}'
        commands = experiment.commands
        if np.all(np.abs(commands) >= limit):
            raise PlantError(f'{label}: the command is saturated at +-{limit:g} V '
                             f'(max_command_voltage) throughout, so the valve is never in its '
                             f'working range; record under closed-loop control (scenario '
                             f"'identification') so that the command moves inside +-{limit:g} V")
        if np.ptp(commands) == 0.0:
            raise PlantError(f'{label}: the command is constant ({float(commands[0])!r} V) '
                             f'throughout: no excitation; record under closed-loop control '
                             f"(scenario 'identification') so that the command varies")
        for name, values in experiment.signals.items():
            if np.ptp(values) == 0.0:
                raise PlantError(f'{label}: the measured {name} is constant '
                                 f'({float(values[0])!r}) throughout: nothing to fit; record an '
                                 f'experiment in which the piston moves')
        start = float(experiment.position[0])
        if not 0.0 <= start <= base.stroke:
            raise PlantError(f'{label}: position[0] = {start!r} m is outside the stroke '
                             f'[0, {base.stroke:g}] m of the plant')
    periods = sorted({e.control_period for e in experiments})
    if fit_delay and len(periods) > 1:
        raise PlantError(f'the experiments have control periods {periods} s; fitting '
                         f'{LOOP_DELAY} needs one (its grid is control_period / substeps)')
    return experiments


class _Problem:
    """Weighted output-error residuals of a set of experiments as a function of the parameters.

    Every signal of every experiment is divided by its measured range, so that a position in m
    and a pressure in Pa weigh alike and each sample counts once.
    """

    def __init__(self, experiments, base, coordinates, substeps):
        self.experiments = experiments
        self.base = base
        self.coordinates = coordinates
        self.substeps = substeps
        self.lower = np.array([c.to_fit(c.lower) for c in coordinates])
        self.upper = np.array([c.to_fit(c.upper) for c in coordinates])
        self.resolution = experiments[0].control_period / substeps
        self.ranges = [{name: float(np.ptp(values)) for name, values in e.signals.items()}
                       for e in experiments]
        #: Lengths of the residual records (one per signal and experiment, in order).
        self.segments = [e.commands.size for e in experiments for _ in e.signals]
        self.size = sum(self.segments)
        #: Model evaluations (one replay of every experiment each) and fit iterations so far.
        self.evaluations = 0
        self.iterations = 0

    def parameters(self, theta, delay):
        """Plant at fit coordinates ``theta`` and loop delay ``delay`` substeps."""
        changes = {}
        for coordinate, value in zip(self.coordinates, theta):
            changes[coordinate.name] = coordinate.from_fit(float(value))
        scale = changes.pop(FRICTION_SCALE, None)
        if scale is not None:
            for name in FRICTION_FIELDS:
                changes[name] = getattr(self.base, name) * scale
        if delay is not None:
            changes[LOOP_DELAY] = delay * self.resolution
        return self.base.replace(**changes)

    def simulate(self, parameters):
        """Per experiment: ``(trace, periods)`` of :func:`~ehas_plant.replay.replay_trace`."""
        pvec = parameters.to_vector()
        runs = []
        for e in self.experiments:
            state = initial_state(parameters, **{name: values[0]
                                                 for name, values in e.signals.items()})
            runs.append(replay_trace(pvec, e.control_period, e.commands, e.loads, state,
                                     self.substeps, (e.tick_durations, e.tick_substeps)))
        return runs

    def residuals(self, theta, delay):
        self.evaluations += 1
        try:
            runs = self.simulate(self.parameters(theta, delay))
        except PlantError:
            # A combination the plant refuses (e.g. crossing a validation rule): far off.
            return np.full(self.size, _DIVERGED_RESIDUAL)
        parts = []
        for e, ranges, (trace, periods) in zip(self.experiments, self.ranges, runs):
            for name, measured in e.signals.items():
                part = (trace[:, SIGNALS.index(name)] - measured) / ranges[name]
                part[periods:] = _DIVERGED_RESIDUAL
                parts.append(np.clip(part, -_DIVERGED_RESIDUAL, _DIVERGED_RESIDUAL))
        return np.concatenate(parts)

    def fit(self, theta, delay, max_evaluations):
        """Least-squares fit of the continuous parameters at a fixed delay, from ``theta``."""
        if not self.coordinates:
            residuals = self.residuals(theta, delay)
            return _Fit(np.empty(0), delay, 0.5 * float(residuals @ residuals), residuals,
                        np.empty((residuals.size, 0)), True, 'no continuous parameter')
        theta = np.clip(theta, self.lower, self.upper)
        # A trial step into a diverging combination (the penalty residuals) can overflow
        # inside scipy's trust-region subproblem; that step is rejected, and the optimum is
        # checked for divergence and convergence afterwards.
        with np.errstate(over='ignore'):
            result = least_squares(self.residuals, theta, args=(delay,),
                                   bounds=(self.lower, self.upper), method='trf',
                                   x_scale='jac', diff_step=_DIFF_STEP,
                                   max_nfev=max_evaluations)
        self.iterations += result.njev
        return _Fit(result.x, delay, float(result.cost), result.fun, result.jac,
                    result.status > 0, result.message)


@dataclasses.dataclass(frozen=True, eq=False)
class _Fit:
    theta: np.ndarray
    delay: int
    cost: float
    residuals: np.ndarray
    jacobian: np.ndarray
    converged: bool
    message: str


def _opening(experiment):
    """The first :data:`_OPENING_DURATION` seconds of ``experiment`` (all of a shorter one)."""
    if experiment.on_ticks:
        periods = int(np.count_nonzero(
            experiment.time < _OPENING_DURATION - 1e-9 * experiment.control_period))
    else:
        periods = math.ceil(_OPENING_DURATION / experiment.control_period - 1e-9)
    if experiment.commands.size <= periods:
        return experiment
    cut = {name: getattr(experiment, name)[:periods] for name in ('commands', 'loads')}
    if experiment.on_ticks:
        cut.update(tick_durations=experiment.tick_durations[:periods],
                   tick_substeps=experiment.tick_substeps[:periods])
    cut.update({name: values[:periods] for name, values in experiment.signals.items()})
    return dataclasses.replace(experiment, **cut)


def _check_names(parameter_names):
    if isinstance(parameter_names, str):
        parameter_names = (parameter_names,)
    names = tuple(parameter_names)
    allowed = identifiable_names()
    unknown = [name for name in names if name not in allowed]
    if unknown or not names:
        raise PlantError(f'parameter names {unknown or list(names)} are not allowed; name one '
                         f'or more of {list(allowed)}')
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise PlantError(f'parameter names {repeated} are named more than once; name each once')
    overlap = sorted(set(names) & set(FRICTION_FIELDS))
    if FRICTION_SCALE in names and overlap:
        raise PlantError(f'{FRICTION_SCALE} and {overlap} are not allowed together: the scale '
                         f'multiplies {list(FRICTION_FIELDS)}; fit either the scale or fields')
    return names


def _starts(problem, delay_range, n_starts, seed, max_evaluations, progress):
    """Fits from the initial point and from the best screening points of a Sobol design."""
    lowest, highest, initial_delay = delay_range
    candidates = [(np.zeros(len(problem.coordinates)), initial_delay)]
    if n_starts > 1:
        dimension = len(problem.coordinates) + 1
        count = 2 ** math.ceil(math.log2(_SCREENING_PER_START * n_starts))
        unit = qmc.Sobol(d=dimension, scramble=True, seed=seed).random(count)
        screened = []
        for point in unit:
            theta = problem.lower + point[:-1] * (problem.upper - problem.lower)
            delay = None if initial_delay is None else min(
                lowest + int(point[-1] * (highest - lowest + 1)), highest)
            residuals = problem.residuals(theta, delay)
            screened.append((float(residuals @ residuals), theta, delay))
        screened.sort(key=lambda entry: entry[0])
        candidates += [(theta, delay) for _, theta, delay in screened[:n_starts - 1]]
    fits = []
    for number, (theta, delay) in enumerate(candidates, 1):
        fits.append(problem.fit(theta, delay, max_evaluations))
        progress(f'start {number}/{len(candidates)}: cost {fits[-1].cost:.6g}'
                 + ('' if delay is None else f' at loop delay {delay * problem.resolution:g} s'))
    return fits


def _search_delay(problem, best, delay_range, max_evaluations, progress, coarse):
    """Coarse-to-fine search of the loop delay on its substep grid, each point a full fit of
    the continuous parameters warm-started from the nearest delay fitted.

    The cost is a step function of the delay (the delay acts in whole substeps), so it is
    never differentiated. ``coarse``: first every ``substeps``-th grid point (whole periods),
    then halved steps around the best point down to one substep; otherwise one-substep steps
    from ``best`` until neither neighbour is better.
    """
    lowest, highest, _ = delay_range
    fits = {best.delay: best}

    def visit(delay):
        if lowest <= delay <= highest and delay not in fits:
            nearest = min(fits, key=lambda d: (abs(d - delay), fits[d].cost))
            fits[delay] = problem.fit(fits[nearest].theta, delay, max_evaluations)
            progress(f'loop delay {delay * problem.resolution:g} s: cost {fits[delay].cost:.6g}')
        return fits.get(delay)

    step = 1
    if coarse:
        for delay in range(lowest, highest + 1, problem.substeps):
            visit(delay)
        step = max(problem.substeps // 2, 1)
    while step >= 1:
        improved = True
        while improved:
            current = min(fits.values(), key=lambda fit: fit.cost)
            neighbours = [visit(current.delay + s) for s in (-step, step)]
            improved = any(f is not None and f.cost < current.cost for f in neighbours)
        step //= 2
    best = min(fits.values(), key=lambda fit: fit.cost)
    for delay in (best.delay - 1, best.delay + 1):
        visit(delay)
    return min(fits.values(), key=lambda fit: fit.cost), fits


def identify(experiments, parameter_names=DEFAULT_PARAMETER_NAMES, initial_parameters=None,
             bounds=None, n_starts=4, substeps=model.DEFAULT_SUBSTEPS, seed=0,
             max_evaluations=60, progress=None):
    """Fit plant parameters to recorded experiments (output error, shared parameters).

    Minimises ``sum over experiments, signals and periods of ((y_hat - y) / range(y))^2``,
    ``y_hat`` the :func:`simulate_recorded` replay of the recorded commands and loads (on
    the recorded ticks of a realtime plant where the experiment has them), by
    bounded trust-region least squares (``scipy.optimize.least_squares``, ``trf``) in log
    coordinates (positive parameters) from several starts: the initial parameters and the best
    points of a scrambled Sobol screening of the bounds. The loop delay acts in whole substeps,
    so it is searched on its grid (coarse to fine, each point a full fit of the rest) and its
    standard error is its resolution.

    Parameters
    ----------
    experiments : Experiment or sequence of Experiment
        Recordings fitted together (same control period when the loop delay is fitted).
    parameter_names : sequence of str
        Parameters to fit: numeric ``PlantParameters`` fields and ``friction_scale`` (a factor
        on ``static_friction``, ``coulomb_friction`` and ``viscous_friction``); see
        :func:`identifiable_names`.
    initial_parameters : PlantParameters, optional
        Start of the fit and the value of everything not fitted (default Table 2).
    bounds : dict of str to (float, float), optional
        Search range per parameter in its SI unit (``friction_scale``: the factor). Default:
        the initial value divided and multiplied by :data:`DEFAULT_RANGE_FACTOR` within the
        field's allowed range; loop delay from 0 to :data:`DEFAULT_MAX_LOOP_DELAY_PERIODS`
        control periods.
    n_starts : int
        Fits from different initial points, >= 1 (1: the initial parameters only).
    substeps : int
        RK4 substeps per control period of the replay, >= 1 (the loop delay resolution is
        ``control_period / substeps``).
    seed : int
        Seed of the screening design, >= 0.
    max_evaluations : int
        Budget of each least-squares fit: evaluations of the residuals not counting those of
        its finite-difference Jacobian (``max_nfev`` of ``least_squares``), >= 1.
    progress : callable, optional
        Called with one line of text after each start and each loop delay fitted.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    PlantError
        Bad input (the message names it and what is allowed), or a fit that does not converge.
    """
    progress = progress or (lambda message: None)
    base = PlantParameters() if initial_parameters is None else initial_parameters
    if not isinstance(base, PlantParameters):
        raise PlantError(f'initial_parameters = {initial_parameters!r} must be a '
                         f'PlantParameters')
    names = _check_names(parameter_names)
    bounds = dict(bounds or {})
    unknown = sorted(set(bounds) - set(names))
    if unknown:
        raise PlantError(f'bounds for {unknown} are not allowed; give bounds only for the '
                         f'fitted parameters {list(names)}')
    for name, value, low in (('n_starts', n_starts, 1), ('substeps', substeps, 1),
                             ('seed', seed, 0), ('max_evaluations', max_evaluations, 1)):
        if check_number(name, value, '', integer=True) < low:
            raise PlantError(f'{name} = {value!r} is not allowed; use an integer >= {low}')
    fit_delay = LOOP_DELAY in names
    experiments = _check_experiments(experiments, base, fit_delay)
    coordinates = _coordinates(base, names, bounds)
    delay_range = (_delay_grid(base, experiments[0].control_period, substeps,
                               bounds.get(LOOP_DELAY)) if fit_delay else (None, None, None))
    opening = _Problem(tuple(_opening(e) for e in experiments), base, coordinates, substeps)
    fits = _starts(opening, delay_range, n_starts, seed, max_evaluations, progress)
    best = min(fits, key=lambda fit: fit.cost)
    delay_fits = {}
    if fit_delay:
        best, delay_fits = _search_delay(opening, best, delay_range, max_evaluations, progress,
                                         coarse=True)
    problem = opening
    if any(o.commands.size < e.commands.size for o, e in zip(opening.experiments, experiments)):
        problem = _Problem(experiments, base, coordinates, substeps)
        problem.evaluations, problem.iterations = opening.evaluations, opening.iterations
        best = problem.fit(best.theta, best.delay, max_evaluations)
        progress(f'whole records: cost {best.cost:.6g}')
        if fit_delay:
            best, delay_fits = _search_delay(problem, best, delay_range, max_evaluations,
                                             progress, coarse=False)
    if not best.converged:
        best = problem.fit(best.theta, best.delay, max_evaluations)
    if not best.converged:
        raise PlantError(f'the fit did not converge within max_evaluations = {max_evaluations} '
                         f'({best.message.rstrip(".")}; cost {best.cost:.6g}); nothing is '
                         f'reported: give better initial_parameters, narrower bounds or a '
                         f'larger max_evaluations')
    return summarise(problem, names, best, delay_fits, delay_range, len(fits))
