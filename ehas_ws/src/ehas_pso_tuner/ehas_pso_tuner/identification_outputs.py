"""What ``identify`` writes: the identified plant, the report, the uncertainty set, the fit plot.

Every file is written under a temporary name and renamed into place
(:func:`~ehas_pso_tuner.checkpoint.atomic_write_text`), and only after the fit succeeded, so a
failed run leaves nothing that looks like a result. A parameter that is not identifiable is
never written as a number: the plant file keeps its base value, the report gives ``estimate:
null`` and the reason, the uncertainty set has no entry for it.
"""
import math
from pathlib import Path

import yaml

from ehas_graph import parameter_files
from ehas_plant.identification import SIGNALS
from ehas_pso_tuner.checkpoint import atomic_write_text
from ehas_pso_tuner.errors import TunerError, os_error_reason

PLANT_FILE = 'identified_plant.yaml'
REPORT_FILE = 'identification.yaml'
UNCERTAINTY_FILE = 'uncertainty.yaml'
PLOT_FILE = 'fit.png'


def _number(value):
    """A float for YAML; None for NaN and infinity (not determined)."""
    value = float(value)
    return value if math.isfinite(value) else None


def report(result, experiments, digests, extra):
    """The content of ``identification.yaml`` (plain types).

    Parameters
    ----------
    result : ehas_plant.identification.IdentificationResult
    experiments : sequence of Experiment
        As fitted (their ``name`` is the log's path).
    digests : dict of str to str
        Log path -> sha256 (hex).
    extra : dict
        Further top-level entries (command line, wall time).

    Returns
    -------
    dict
    """
    parameters = {}
    for name in result.parameter_names:
        identifiable = bool(result.identifiable[name])
        estimate, error = result.estimates[name], result.standard_errors[name]
        parameters[name] = {
            'identifiable': identifiable,
            'estimate': _number(estimate) if identifiable else None,
            'standard_error': _number(error) if identifiable else None,
            'relative_standard_error': (_number(error / abs(estimate))
                                        if identifiable and estimate else None),
            'reason': result.reasons[name]}
    names = result.parameter_names
    correlation = {a: {b: _number(result.correlation[i, j]) for j, b in enumerate(names)}
                   for i, a in enumerate(names)}
    logs = [{'file': e.name, 'sha256': digests[e.name], 'periods': int(e.commands.size),
             'control_period': e.control_period, 'signals': list(e.signals),
             'fit_percent': {k: _number(v) for k, v in fits.items()}}
            for e, fits in zip(experiments, result.experiment_fit_percent)]
    return dict(extra, **{
        'parameters': parameters,
        'correlation': correlation,
        'fit_percent': {k: _number(v) for k, v in result.fit_percent.items()},
        'cost': _number(result.cost),
        'residual_standard_deviation': _number(result.residual_standard_deviation),
        'residual_autocorrelation': _number(result.residual_autocorrelation),
        'iterations': int(result.iterations),
        'function_evaluations': int(result.function_evaluations),
        'starts': int(result.n_starts),
        'converged': bool(result.converged),
        'loop_delay_costs': [[_number(d), _number(c)] for d, c in result.loop_delay_costs],
        'logs': logs,
    })


def tuning_settings(result):
    """The content of ``uncertainty.yaml``: tuning settings ``plant`` and ``uncertainty``.

    ``plant`` is the identified plant as changes to Table 2 (the plant file's values), the
    nominal plant the uncertainty set varies; ``uncertainty`` the estimate +- 2 standard errors
    of each identifiable parameter (``friction_scale`` relative to that plant's friction).
    ``TuningSettings.from_yaml`` reads the file as it is; its two keys can also be copied into a
    tuning configuration.
    """
    values = result.parameter_file()['/**']['ros__parameters']
    return {'plant': '; '.join(f'{name} {value!r}' for name, value in values.items()),
            'uncertainty': list(result.uncertainty_entries())}


def plot_fit(path, result, experiments):
    """``fit.png``: per log, measured and simulated position, the command, the residuals."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, len(experiments), sharex='col', squeeze=False,
                                figsize=(7.0 * len(experiments), 8.0))
    for column, (experiment, simulated) in enumerate(zip(experiments, result.simulated)):
        time_s = simulated.time
        position, command, residual = axes[:, column]
        position.plot(time_s, 1e3 * experiment.position, label='measured')
        position.plot(time_s, 1e3 * simulated.position, '--', label='simulated')
        position.set_ylabel('position (mm)')
        fits = ', '.join(f'{name} {value:.2f} %' for name, value in
                         result.experiment_fit_percent[column].items())
        position.set_title(f'{Path(experiment.name).name}: fit {fits}', fontsize=9)
        position.legend(loc='best', fontsize=8)
        command.plot(time_s, experiment.commands, color='tab:green')
        command.set_ylabel('valve command (V)')
        residual.plot(time_s, 1e6 * (experiment.position - simulated.position),
                      color='tab:red', label='position')
        residual.set_ylabel('measured - simulated (um)')
        residual.set_xlabel('time (s)')
        pressures = [name for name in SIGNALS[1:] if name in experiment.signals]
        twin = residual.twinx() if pressures else None
        for name in pressures:
            twin.plot(time_s, 1e-5 * (experiment.signals[name] - getattr(simulated, name)),
                      lw=0.6, alpha=0.6, label=name)
        if twin is not None:
            twin.set_ylabel('pressure residual (bar)')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def write_outputs(directory, result, experiments, digests, extra):
    """Write the four outputs into ``directory`` (created); return their paths.

    Raises
    ------
    TunerError
        If the directory or a file cannot be written.
    """
    directory = Path(directory)
    plant = result.parameter_file()['/**']['ros__parameters']
    untouched = [name for name in result.parameter_names if not result.identifiable[name]]
    plant_header = ('# Identified plant (scripts/identify): the plant node\'s and the tuner\'s '
                    'parameter file.\n')
    if untouched:
        plant_header += (f'# Not identifiable, kept at their base values: '
                         f'{", ".join(untouched)} (see {REPORT_FILE}).\n')
    settings_header = ('# Tuning settings (python -m ehas_pso_tuner.tuning --config FILE, or '
                       'copy the keys):\n# the identified plant and the estimate +- 2 '
                       'standard errors of each identifiable parameter.\n')
    if untouched:
        settings_header += f'# Not identifiable, so not in the set: {", ".join(untouched)}.\n'
    texts = {
        PLANT_FILE: plant_header + parameter_files.dump('/**', plant),
        REPORT_FILE: yaml.safe_dump(report(result, experiments, digests, extra),
                                    sort_keys=False),
        UNCERTAINTY_FILE: settings_header + yaml.safe_dump(tuning_settings(result),
                                                           sort_keys=False),
    }
    try:
        directory.mkdir(parents=True, exist_ok=True)
        plot = directory / PLOT_FILE
        partial = directory / f'.{PLOT_FILE}.part.png'
        plot_fit(partial, result, experiments)
        partial.replace(plot)
        for name, text in texts.items():
            atomic_write_text(directory / name, text)
    except OSError as error:
        raise TunerError(f'cannot write the identification into {directory}: '
                         f'{os_error_reason(error)}; use --out with a writable directory') \
            from None
    return [directory / name for name in texts] + [plot]

