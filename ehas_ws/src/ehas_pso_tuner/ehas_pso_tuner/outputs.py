"""Outputs of a tuning run: the results file and the controller's parameter file."""
import datetime
import importlib.metadata
import platform
from pathlib import Path

import yaml

from ehas_graph import parameter_files
from ehas_pso_tuner.checkpoint import atomic_write_text
from ehas_pso_tuner.errors import TunerError

RESULTS_FORMAT = 'ehas_pso_tuner.results'
GAIN_NAMES = ('error_gain', 'error_rate_gain', 'output_gain')


def software_versions():
    """Versions of Python, numpy, scipy, numba, dask and the project packages (dict of str)."""
    versions = {'python': platform.python_version()}
    for distribution in ('numpy', 'scipy', 'numba', 'dask', 'distributed', 'ehas_plant',
                         'ehas_fuzzy_controller', 'ehas_load_profile', 'ehas_pso_tuner'):
        try:
            versions[distribution] = importlib.metadata.version(distribution)
        except importlib.metadata.PackageNotFoundError:
            versions[distribution] = 'not installed'
    return versions


def gain_mapping(gains):
    return None if gains is None else dict(zip(GAIN_NAMES, (float(g) for g in gains)))


def results_document(result):
    """The results file content of ``result`` as plain builtins.

    Parameters
    ----------
    result : TuningResult

    Returns
    -------
    dict
        ``best_gains`` (KI/KP/KU by controller parameter name), ``best_fitness``,
        ``initial_gains``, ``best_fitness_per_iteration``, ``history``, ``iterations``,
        ``evaluations``, ``elapsed_s``, ``periods_run``, ``pruning_periods_saved``,
        ``pruning_saved_fraction``, ``seed``, ``settings``, ``software``, ``written``.
    """
    settings = result.settings
    return {
        'format': RESULTS_FORMAT,
        'best_gains': gain_mapping(result.best_gains),
        'best_fitness': result.best_fitness,
        'fitness': settings.fitness_settings().describe(),
        'initial_gains': gain_mapping(settings.initial_gains),
        'iterations': result.iterations,
        'evaluations': result.evaluations,
        'elapsed_s': result.elapsed_s,
        # Control periods: run, and not run thanks to pruning (share of a run without it).
        'periods_run': result.periods_run,
        'pruning_periods_saved': result.periods_saved,
        'pruning_saved_fraction': result.pruning_saved_fraction,
        'seed': settings.seed,
        'best_fitness_per_iteration': result.best_fitness_per_iteration,
        'history': result.history,
        'settings': settings.to_dict(),
        'software': software_versions(),
        'written': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
    }


def controller_parameters_text(gains, node_name='/**'):
    """The text of a ROS parameter file that sets the controller's gains.

    Parameters
    ----------
    gains : sequence of float
        ``(KI, KP, KU)``.
    node_name : str
        Node the file addresses: the default wildcard ``/**`` (as the packages' config files)
        applies to a controller in any namespace and under any name; the rcl parser matches a
        bare ``fuzzy_controller`` key only to a node of that name in the root namespace, and a
        namespaced controller would keep its defaults without a warning.

    Returns
    -------
    str
        YAML ``{node_name: {ros__parameters: {error_gain: KI, error_rate_gain: KP,
        output_gain: KU}}}``.
    """
    if gains is None:
        raise TunerError('gains=None is not allowed: the run found no finite fitness, so there '
                         'are no gains to write')
    return parameter_files.dump(node_name, gain_mapping(gains))


def write_outputs(result, output_dir=None):
    """Write ``results.yaml`` and ``best_gains.yaml`` (controller ``--params-file``) atomically.

    Parameters
    ----------
    result : TuningResult
    output_dir : str or pathlib.Path, optional
        Default ``result.settings.output_dir``.

    Returns
    -------
    dict
        ``{'results': Path, 'parameters': Path or None}``; no parameter file when no gain set
        had a finite fitness.
    """
    directory = Path(result.settings.output_dir if output_dir is None else output_dir)
    paths = {'results': directory / 'results.yaml', 'parameters': None}
    atomic_write_text(paths['results'], yaml.safe_dump(results_document(result),
                                                       sort_keys=False))
    if result.best_gains is not None:
        paths['parameters'] = directory / 'best_gains.yaml'
        header = (f'# Fuzzy PI gains found by ehas_pso_tuner ({result.settings.algorithm}, '
                  f'seed {result.settings.seed}), fitness {result.best_fitness!r}.\n'
                  '# Use: fuzzy_controller_node --ros-args [-r __ns:=/NS] --params-file '
                  'best_gains.yaml\n')
        atomic_write_text(paths['parameters'],
                          header + controller_parameters_text(result.best_gains))
    return paths
