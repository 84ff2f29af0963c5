"""Statistics of an identification optimum: standard errors, correlations, identifiability.

From the Jacobian of the weighted residuals at the optimum of
:func:`ehas_plant.identification.identify`: the covariance ``s^2 (J^T J)^-1`` (with a serial
correlation correction of the residual variance), the correlations, and per parameter whether
the data pin it down; the loop delay, searched on a grid, is judged by its cost profile. The
rules are in docs/identification.md.
"""
import dataclasses
import math

import numpy as np
from scipy.stats import chi2

from ehas_plant.errors import PlantError
from ehas_plant.parameters import FRICTION_FIELDS, FRICTION_SCALE, PlantParameters
from ehas_plant.replay import SIGNALS, SimulatedRecord, fit_percent

LOOP_DELAY = 'loop_delay'
#: A parameter is not identifiable above these (relative standard error, |correlation|).
MAX_RELATIVE_STANDARD_ERROR = 0.5
MAX_CORRELATION = 0.95
#: Below this NRMSE fit of the position (%) the model does not reproduce the motion: its
#: parameters describe a model of another structure, and none is identifiable. A position
#: sensor's noise is small against the motion (10 um of noise on the identification scenario
#: still fits 99.9 %); pressures are not judged, their sensors can be noisy.
MIN_POSITION_FIT_PERCENT = 95.0
#: Significance of the loop delay: the cost at a neighbouring delay must be worse than the
#: optimum by the chi-square(1) quantile of this probability.
LOOP_DELAY_CONFIDENCE = 0.95


def _serial_correlation(residuals, segments):
    """Lag-one autocorrelation of the residuals, pooled over the records (one per signal and
    experiment, of the lengths ``segments``)."""
    products = squares = 0.0
    start = 0
    for length in segments:
        part = residuals[start:start + length]
        start += length
        products += float(part[1:] @ part[:-1])
        squares += float(part @ part)
    return products / squares if squares > 0.0 else 0.0


def _covariance(jacobian, residuals, n_parameters, segments):
    """Covariance of the fit coordinates from the Jacobian at the optimum.

    ``s^2 (J^T J)^-1`` with ``s^2 = c |r|^2 / (m - p)`` (``p`` counts the loop delay too) and
    ``c = (1 + rho) / (1 - rho)`` (at least 1, at most m) for the lag-one autocorrelation rho of
    the residuals: the long-run variance of an AR(1) residual. White measurement noise gives
    ``c = 1``; a model of another structure leaves smooth residuals, far fewer independent
    samples than periods, and standard errors that say so. The columns are normalised before
    the pseudo-inverse so that the rank test does not depend on the parameters' units; a
    direction without information gets an infinite variance.

    Returns
    -------
    covariance : numpy.ndarray
    variance : float
        ``s^2``.
    rho : float
    """
    rho = _serial_correlation(residuals, segments)
    if rho >= 1.0:
        factor = residuals.size
    elif rho > 0.0:
        factor = min((1.0 + rho) / (1.0 - rho), residuals.size)
    else:
        factor = 1.0
    dof = max(residuals.size - n_parameters, 1)
    variance = factor * float(residuals @ residuals) / dof
    norms = np.linalg.norm(jacobian, axis=0)
    effective = norms > 0.0
    size = jacobian.shape[1]
    covariance = np.full((size, size), np.nan)
    if effective.any():
        normalised = jacobian[:, effective] / norms[effective]
        _, singular, rows = np.linalg.svd(normalised, full_matrices=False)
        informative = singular > singular[0] * max(normalised.shape) * np.finfo(float).eps
        inverse = rows[informative].T @ np.diag(singular[informative] ** -2.0) @ rows[informative]
        block = variance * inverse / np.outer(norms[effective], norms[effective])
        # Weight of the uninformative directions in each parameter: any makes it undetermined.
        undetermined = np.sum(rows[~informative] ** 2, axis=0) > 1e-12
        np.fill_diagonal(block, np.where(undetermined, math.inf, np.diag(block)))
        index = np.flatnonzero(effective)
        covariance[np.ix_(index, index)] = block
    covariance[~effective, ~effective] = math.inf
    return covariance, variance, rho


@dataclasses.dataclass(frozen=True, eq=False)
class IdentificationResult:
    """Outcome of :func:`identify` (SI units; ``friction_scale`` is a factor, 1 = as given).

    Attributes
    ----------
    parameter_names : tuple of str
        The fitted parameters, in the order of ``correlation``.
    estimates, standard_errors : dict of str to float
        Estimate and standard error per parameter (the loop delay's standard error is its
        resolution, ``control_period / substeps``; inf: not determined by the data).
    correlation : numpy.ndarray, shape (p, p)
        Correlation of the estimates from the Jacobian at the optimum (NaN where a variance is
        infinite, and for the loop delay, which is searched on a grid, not differentiated).
    identifiable : dict of str to bool
        Whether the data pin the parameter down (see ``reasons``).
    reasons : dict of str to str
        Why, per parameter (standard error, correlation, bound, delay cost profile).
    fit_percent : dict of str to float
        NRMSE fit (%) per measured signal over all experiments.
    experiment_fit_percent : tuple of dict
        The same per experiment.
    cost : float
        ``0.5 sum r^2`` of the weighted residuals (each signal divided by its measured range).
    residual_standard_deviation : float
        ``sqrt(sum r^2 / (m - p))`` (in signal ranges).
    residual_autocorrelation : float
        Lag-one autocorrelation rho of the residuals; the standard errors are those of
        ``(1 + rho) / (1 - rho)`` times the residual variance (serially correlated residuals
        hold fewer independent samples).
    iterations : int
        Trust-region iterations (Jacobian evaluations) of all fits.
    function_evaluations : int
        Model evaluations (one replay of every experiment each, whole or its opening 5 s),
        screening and finite differences included.
    n_starts : int
        Fits started from different initial points before the loop delay search.
    converged : bool
        The final fit stopped on a tolerance (always True: :func:`identify` raises otherwise).
    loop_delay_costs : tuple of (float, float)
        ``(loop delay s, cost)`` of every delay fitted to the whole records, ascending (empty
        if the loop delay is not fitted).
    base_parameters : PlantParameters
        The plant the fit started from (the values of everything not fitted).
    fitted_parameters : PlantParameters
        The plant at the estimates, identifiable or not.
    simulated : tuple of SimulatedRecord
        Replay of each experiment with ``fitted_parameters``.
    """

    parameter_names: tuple
    estimates: dict
    standard_errors: dict
    correlation: np.ndarray
    identifiable: dict
    reasons: dict
    fit_percent: dict
    experiment_fit_percent: tuple
    cost: float
    residual_standard_deviation: float
    residual_autocorrelation: float
    iterations: int
    function_evaluations: int
    n_starts: int
    converged: bool
    loop_delay_costs: tuple
    base_parameters: PlantParameters
    fitted_parameters: PlantParameters
    simulated: tuple

    def parameter_file(self):
        """Parameter file of the identified plant for the plant node and the tuner.

        Holds the identifiable estimates (``friction_scale`` applied to the three friction
        fields) and the fields of ``base_parameters`` that differ from Table 2; a parameter that
        is not identifiable keeps its base value, never its fitted one.

        Returns
        -------
        dict
            ``{'/**': {'ros__parameters': {field: value}}}`` (plain floats and strings).
        """
        defaults = PlantParameters()
        values = {name: getattr(self.base_parameters, name)
                  for name in PlantParameters.specs()
                  if getattr(self.base_parameters, name) != getattr(defaults, name)}
        for name in self.parameter_names:
            if not self.identifiable[name]:
                continue
            if name == FRICTION_SCALE:
                for field in FRICTION_FIELDS:
                    values[field] = getattr(self.base_parameters, field) * self.estimates[name]
            else:
                values[name] = self.estimates[name]
        ordered = {name: values[name] if isinstance(values[name], str) else float(values[name])
                   for name in PlantParameters.specs() if name in values}
        return {'/**': {'ros__parameters': ordered}}

    def uncertainty_entries(self):
        """Uncertainty-set entries ``"<name> uniform <lower> <upper>"``: estimate +- 2 standard
        errors of each identifiable parameter, within its allowed range.

        ``friction_scale`` is relative to the identified plant (the friction of
        :meth:`parameter_file`), so its range is about 1. The entries are those
        ``ehas_pso_tuner.uncertainty.UncertainParameter.parse`` reads; a standard error of 0
        (a noise-free record reproduced exactly) leaves no range, hence no entry.

        Returns
        -------
        tuple of str
        """
        specs = PlantParameters.specs()
        entries = []
        for name in self.parameter_names:
            if not self.identifiable[name]:
                continue
            estimate, error = self.estimates[name], self.standard_errors[name]
            if name == FRICTION_SCALE:
                lower, upper = 1.0 - 2.0 * error / estimate, 1.0 + 2.0 * error / estimate
            else:
                lower = max(estimate - 2.0 * error, specs[name].minimum)
                upper = min(estimate + 2.0 * error, specs[name].maximum)
            if lower < upper:
                entries.append(f'{name} uniform {lower!r} {upper!r}')
        return tuple(entries)


def _judge(coordinate, estimate, error, correlation_row, names, at_bound):
    """``(identifiable, reason)`` of a continuous parameter (rules in docs/identification.md)."""
    problems = []
    if at_bound is not None:
        problems.append(f'at its search bound {at_bound:g}: the data push it out of '
                        f'[{coordinate.lower:g}, {coordinate.upper:g}]')
    if not math.isfinite(error):
        problems.append('not determined by the data (no effect on the replay, or one that '
                        'other parameters reproduce exactly)')
    elif error > MAX_RELATIVE_STANDARD_ERROR * abs(estimate):
        problems.append(f'standard error {error:.3g} is {100 * error / abs(estimate):.3g} % of '
                        f'the estimate (over {100 * MAX_RELATIVE_STANDARD_ERROR:g} %)')
    others = [(abs(value), name) for value, name in zip(correlation_row, names)
              if name != coordinate.name and math.isfinite(value)]
    strongest = max(others, default=(0.0, None))
    if strongest[0] > MAX_CORRELATION:
        problems.append(f'|correlation| {strongest[0]:.3f} with {strongest[1]} (over '
                        f'{MAX_CORRELATION:g})')
    if problems:
        return False, '; '.join(problems)
    described = '' if strongest[1] is None else (f', largest |correlation| {strongest[0]:.3f} '
                                                 f'with {strongest[1]}')
    return True, (f'standard error {100 * error / abs(estimate):.3g} % of the estimate'
                  f'{described}')


def _judge_delay(best, fits, variance, resolution, delay_range):
    """``(identifiable, reason)`` of the loop delay from the fit costs at its neighbours.

    Moving the delay by one substep must raise ``sum r^2`` by more than ``s^2`` times the
    chi-square(1) quantile on each side inside the search range (a likelihood-ratio test).
    """
    lowest, highest, _ = delay_range
    if lowest == highest:
        return False, 'the search range holds a single delay'
    # A delay of 0 is the physical limit, any other end of the range only the search's.
    for end, side in ((highest, 'upper'), (lowest, 'lower')):
        if best.delay == end and end > 0:
            return False, (f'at the {side} end of the search range ({end * resolution:g} s): '
                           f'widen bounds[{LOOP_DELAY!r}]')
    threshold = chi2.ppf(LOOP_DELAY_CONFIDENCE, 1) * variance
    rises = {d: 2.0 * (fits[d].cost - best.cost) for d in (best.delay - 1, best.delay + 1)
             if d in fits}
    flat = [d for d, rise in rises.items() if not rise > threshold]
    if flat:
        return False, (f'the cost at {flat[0] * resolution:g} s is not significantly worse '
                       f'than at the estimate: the data do not resolve the delay to its '
                       f'resolution {resolution:g} s')
    margin = (f'by at least {min(rises.values()) / variance:.3g} residual variances'
              if variance > 0.0 else 'from the exact reproduction at the estimate')
    return True, (f'one substep ({resolution:g} s, its resolution) either side raises sum r^2 '
                  f'{margin}')


def _fits(experiments, simulated):
    """NRMSE fit (%) per signal over all experiments, and per experiment."""
    per_experiment = tuple({name: fit_percent([measured], [getattr(record, name)])
                            for name, measured in e.signals.items()}
                           for e, record in zip(experiments, simulated))
    overall = {}
    for name in SIGNALS:
        pairs = [(e.signals[name], getattr(record, name))
                 for e, record in zip(experiments, simulated) if name in e.signals]
        if pairs:
            overall[name] = fit_percent(*zip(*pairs))
    return overall, per_experiment


def summarise(problem, names, best, delay_fits, delay_range, n_starts):
    """The :class:`IdentificationResult` of the optimum ``best`` of ``problem``.

    Parameters
    ----------
    problem : ehas_plant.identification._Problem
        The residuals of the whole records.
    names : tuple of str
        Fitted parameters, in the caller's order.
    best : ehas_plant.identification._Fit
        The optimum.
    delay_fits : dict of int to _Fit
        Fits per loop delay (substeps) of the whole records.
    delay_range : tuple
        ``(lowest, highest, initial)`` substeps, or Nones without a loop delay.
    n_starts : int
        Starts of the fit.

    Raises
    ------
    PlantError
        If the replay at the optimum diverges.
    """
    fitted = problem.parameters(best.theta, best.delay)
    runs = problem.simulate(fitted)
    for experiment, (_, periods) in zip(problem.experiments, runs):
        if periods < experiment.commands.size:
            raise PlantError(f'the fit did not converge: the replay of experiment '
                             f'{experiment.name!r} diverges at the optimum (t = '
                             f'{experiment.time[periods]:g} s); nothing is reported: '
                             f'use more substeps or narrower bounds')
    n_parameters = len(problem.coordinates) + (best.delay is not None)
    covariance, variance, rho = _covariance(best.jacobian, best.residuals, n_parameters,
                                            problem.segments)
    deviations = np.sqrt(np.diag(covariance))
    with np.errstate(invalid='ignore', divide='ignore'):
        correlation = covariance / np.outer(deviations, deviations)
    undetermined = ~np.isfinite(deviations)
    correlation[undetermined, :] = np.nan
    correlation[:, undetermined] = np.nan
    np.fill_diagonal(correlation, 1.0)
    continuous = [c.name for c in problem.coordinates]
    estimates, errors, identifiable, reasons = {}, {}, {}, {}
    for i, coordinate in enumerate(problem.coordinates):
        name = coordinate.name
        estimates[name] = coordinate.from_fit(float(best.theta[i]))
        errors[name] = float(coordinate.derivative(estimates[name]) * deviations[i])
        at_bound = next((bound for bound, theta in ((coordinate.lower, problem.lower[i]),
                                                    (coordinate.upper, problem.upper[i]))
                         if abs(best.theta[i] - theta) <= 1e-6 * max(1.0, abs(theta))), None)
        identifiable[name], reasons[name] = _judge(coordinate, estimates[name], errors[name],
                                                   correlation[i], continuous, at_bound)
    if best.delay is not None:
        estimates[LOOP_DELAY] = best.delay * problem.resolution
        errors[LOOP_DELAY] = problem.resolution
        identifiable[LOOP_DELAY], reasons[LOOP_DELAY] = _judge_delay(
            best, delay_fits, variance, problem.resolution, delay_range)
    # The loop delay has no Jacobian column: its correlations are NaN.
    index = [continuous.index(n) if n != LOOP_DELAY else None for n in names]
    ordered = np.array([[correlation[a, b] if a is not None and b is not None else np.nan
                         for b in index] for a in index]).reshape(len(names), len(names))
    np.fill_diagonal(ordered, 1.0)
    ordered.flags.writeable = False
    simulated = tuple(SimulatedRecord.from_trace(trace, e.time)
                      for e, (trace, _) in zip(problem.experiments, runs))
    overall, per_experiment = _fits(problem.experiments, simulated)
    if overall['position'] < MIN_POSITION_FIT_PERCENT:
        poor = (f'the model does not reproduce the measured motion (position fit '
                f'{overall["position"]:.3g} % < {MIN_POSITION_FIT_PERCENT:g} %): the estimate '
                f'is that of a model of another structure')
        identifiable = dict.fromkeys(identifiable, False)
        reasons = {name: f'{poor}; {reason}' for name, reason in reasons.items()}
    residual_variance = float(best.residuals @ best.residuals) / max(
        best.residuals.size - n_parameters, 1)
    return IdentificationResult(
        parameter_names=names, estimates={n: estimates[n] for n in names},
        standard_errors={n: errors[n] for n in names}, correlation=ordered,
        identifiable={n: identifiable[n] for n in names}, reasons={n: reasons[n] for n in names},
        fit_percent=overall, experiment_fit_percent=per_experiment, cost=best.cost,
        residual_standard_deviation=math.sqrt(residual_variance), residual_autocorrelation=rho,
        iterations=problem.iterations, function_evaluations=problem.evaluations,
        n_starts=n_starts, converged=best.converged,
        loop_delay_costs=tuple((d * problem.resolution, f.cost)
                               for d, f in sorted(delay_fits.items())),
        base_parameters=problem.base, fitted_parameters=fitted, simulated=simulated)
