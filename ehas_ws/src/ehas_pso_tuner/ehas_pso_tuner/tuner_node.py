"""ROS 2 tuner node: APSO over KI, KP, KU with ITAE fitness, batch, Dask or live-graph evaluation.

``ros2 run ehas_pso_tuner tuner_node --ros-args --params-file config/tuner_node.yaml`` (or
``python -m ehas_pso_tuner.tuner_node ...``). Every :class:`~ehas_pso_tuner.tuning.TuningSettings`
field is a read-only parameter (they define the run and its checkpoint); the whole set is
validated before anything runs and a bad one is refused with a message naming the setting. The
node then

1. connects to the graph copies in ``graph_namespaces`` if it needs them (``evaluator: graph``,
   ``verify_best`` or ``apply_best``) and runs the initial gains through the graph (recorded);
2. tunes with :func:`~ehas_pso_tuner.tuning.run_tuning`, checkpointing every iteration to
   ``output_dir/checkpoint.json`` (started again it resumes: no iteration lost or repeated),
   with a progress bar on the terminal and JSON progress on ``tuner/progress``;
3. writes ``results.yaml`` and ``best_gains.yaml`` (loads into the controller with
   ``--params-file``), re-runs the best through the graph and compares it with the batch ITAE
   (``verification.yaml``), optionally sets the best gains on the live controllers, and exits.
"""
import json
import math
import os
import sys
import threading
from pathlib import Path

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from std_msgs.msg import Float64, String
import yaml

from ehas_fuzzy_controller.fis import RULE_TABLES
from ehas_graph.node_help import NodeUsage, help_requested, print_help
from ehas_graph.runtime import stop_signals
from ehas_log.errors import LogError
from ehas_pso_tuner.apso import ALGORITHMS, BOUNDARY_MODES, SPACES
from ehas_pso_tuner.checkpoint import atomic_write_text, read_checkpoint
from ehas_pso_tuner.errors import GraphError, TunerError
from ehas_pso_tuner.fitness import AGGREGATES, COSTS
from ehas_pso_tuner.outputs import GAIN_NAMES
from ehas_pso_tuner.tuning import (ProgressBar, TuningSettings, make_batch_evaluator,
                                   make_evaluator, run_tuning, write_outputs)
from ehas_pso_tuner.tuning_settings import EVALUATORS, RECORD_MODES
from ehas_pso_tuner.uncertainty import SAMPLERS

CHECKPOINT = 'checkpoint.json'
PROGRESS_TOPIC = 'tuner/progress'
#: The same progress typed, for plotting tools (PlotJuggler, Foxglove): the best fitness so far
#: (m s^2, inf before a finite one) and a DiagnosticStatus whose values are the JSON fields.
BEST_FITNESS_TOPIC = 'tuner/best_fitness'
STATUS_TOPIC = 'tuner/status'
#: Late subscribers (a monitoring tool started mid-run) get the latest progress at once.
PROGRESS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Longest wait (s) per progress topic for its readers to acknowledge the final ``done`` before
#: the node goes on to exit: rmw sends a sample after ``publish`` returns, and a writer that is
#: gone cannot resend it (a monitor on a loaded machine once never got the ``done``).
FINAL_ACK_WAIT = 1.0

_UNBOUNDED = 1e300
#: Parameter descriptions: setting -> (description, unit, lower, upper). Ranges mirror the
#: checks of TuningSettings/SwarmSettings (which stay the authority, e.g. for open intervals).
_SETTINGS = {
    'algorithm': ("optimiser: 'apso' (accelerated PSO, the paper's) or 'pso' (eqs 30-32)", '',
                  None, None),
    'n_particles': ('swarm size (the paper: 25)', '', 1, 100000),
    'n_iterations': ('swarm evaluations including the first (the paper: 500)', '', 1, 10**7),
    'beta': ('APSO attraction to the best point, in (0, 1]', '', 0.0, 1.0),
    'alpha0': ('APSO initial random step, as a fraction of the normalised box, in (0, 1]', '',
               0.0, 1.0),
    'gamma': ('APSO step decay per iteration, alpha_t = alpha0 gamma^t, in (0, 1]', '', 0.0,
              1.0),
    'inertia': ('standard PSO inertia weight, in [0, 1)', '', 0.0, 1.0),
    'cognitive': ('standard PSO cognitive coefficient', '', 0.0, 4.0),
    'social': ('standard PSO social coefficient', '', 0.0, 4.0),
    'space': ("search space of the gains: 'log' (default) or 'linear'", '', None, None),
    'boundary': ("particles leaving the box: 'clip' or 'reflect'", '', None, None),
    'error_gain_bounds': ('search range [lower, upper] of KI', '1/m', None, None),
    'error_rate_gain_bounds': ('search range [lower, upper] of KP', 's/m', None, None),
    'output_gain_bounds': ('search range [lower, upper] of KU', 'V', None, None),
    'initial_gains': ('[KI, KP, KU] put into the first swarm and run through the graph first',
                      '1/m, s/m, V', None, None),
    'include_initial_gains': ('put initial_gains into the first swarm', '', None, None),
    'seed': ('random seed of the optimiser (same seed, same run)', '', 0, 2**62),
    'leakage_openings': ('leakage openings X0 each particle is evaluated at', 'm', None, None),
    'aggregate': ("robust fitness over the variants: 'mean', 'worst' or 'cvar'", '', None,
                  None),
    'cvar_level': ("aggregate 'cvar': mean of the worst (1 - cvar_level) of the variants", '',
                   0.0, 1.0),
    'cost': ("per-episode cost: 'itae' (the paper's) or 'relative_itae' (over the initial "
             "gains' ITAE on the same variant)", '', None, None),
    'chattering_limit': ('an episode whose command total variation exceeds this many times the '
                         "initial gains' on the same variant is infeasible (0: off; else >= 1)",
                         '1', 0.0, _UNBOUNDED),
    'plant': ('the nominal plant as changes to Table 2, "<field> <value>" entries separated by '
              "';' ('' = Table 2; batch and dask evaluators)", 'SI', None, None),
    'uncertainty': ('uncertainty set, "<name> <distribution> <lower> <upper>" entries '
                    "separated by ';' ('' = none; docs/scale-out.md)", 'SI', None, None),
    'include_nominal_plant': ('also evaluate the nominal plant itself at each leakage opening '
                              '(with an uncertainty set)', '', None, None),
    'n_variants': ('variants sampled from the uncertainty set', '', 1, 10**6),
    'variant_sampler': ("design of the variants: 'lhs' or 'sobol'", '', None, None),
    'variant_seed': ('seed of the variants (same seed, same variants)', '', 0, 2**62),
    'variation_weight': ('weight of the command total variation in the fitness (0: ITAE only)',
                         'm s^2/V', 0.0, _UNBOUNDED),
    'scenario': ("'excavator' or the path of a .csv/.yaml duty cycle", '', None, None),
    'duration': ('episode length', 's', 0.0, 3600.0),
    'control_period': ('controller period T (must match the graph)', 's', 0.0, 0.1),
    'n_substeps': ('plant RK4 substeps per control period (must match the graph)', '', 1,
                   1000),
    'rule_table': ("FIS rule table: 'literal' (Table 1) or 'odd_symmetric'", '', None, None),
    'rules_file': ("path of a .fis file whose rule table replaces rule_table ('' = rule_table); "
                   'a graph controller must run the same table', '', None, None),
    'output_limit': ('controller command saturation', 'V', 0.0, 1000.0),
    'error_limit': ('episode abort threshold on the tracking error', 'm', 0.0, _UNBOUNDED),
    'evaluator': ("'batch' (ROS-free episodes), 'dask' (the same on a Dask cluster) or 'graph' "
                  '(live nodes)', '', None, None),
    'scheduler_address': ("evaluator 'dask': tcp://host:8786 of a running scheduler ('' = a "
                          'local cluster)', '', None, None),
    'scheduler_timeout': ("evaluator 'dask': seconds to wait for the scheduler", 's', 0.0,
                          3600.0),
    'chunk_rows': ("evaluator 'dask': episodes per task (0 = about 4 tasks per worker)", '', 0,
                   10**6),
    'pruning': ('stop episodes early once their particle cannot change the optimiser (the same '
                'swarms and best, fewer control periods; batch and dask evaluators)', '', None,
                None),
    'output_dir': ('directory of checkpoint, results, parameter file and MCAP logs', '', None,
                   None),
    'record_episodes': ("graph episodes recorded: 'initial_and_best' or 'all'", '', None, None),
}
#: Node parameters beyond the tuning settings: name -> (default, description, read_only).
_NODE_PARAMETERS = {
    'graph_namespaces': ([''], "namespaces of the graph copies ('' = root); the graph "
                         'evaluator deals the particles out over them', True),
    'verify_best': (True, 're-run the best gains through the graph and compare its ITAE with '
                    'the batch ITAE (needs a running graph)', True),
    'apply_best': (False, 'set the best gains on the live controller(s) at the end', False),
    'resume': (True, 'continue from output_dir/checkpoint.json if it exists (false: start '
               'afresh and replace it)', True),
    'graph_timeout': (30.0, 'seconds to wait for the graph services and each answer [s]',
                      True),
}


_CHOICES = {name: f'one of {list(choices)}' for name, choices in (
    ('algorithm', ALGORITHMS), ('space', SPACES), ('boundary', BOUNDARY_MODES),
    ('aggregate', AGGREGATES), ('cost', COSTS), ('rule_table', tuple(RULE_TABLES)),
    ('evaluator', EVALUATORS),
    ('variant_sampler', SAMPLERS),
    ('record_episodes', RECORD_MODES))}
_KINDS = {int: 'an integer', float: 'a number with a decimal point', str: 'a string',
          bool: 'true or false', list: 'a list'}


def _descriptor(name, description, unit, lower, upper, read_only):
    text = description + (f' [{unit}]' if unit else '')
    descriptor = ParameterDescriptor(name=name, description=text, read_only=read_only,
                                     additional_constraints=_CHOICES.get(name, ''))
    if isinstance(lower, float):
        descriptor.floating_point_range = [FloatingPointRange(from_value=lower,
                                                              to_value=upper)]
    elif isinstance(lower, int):
        descriptor.integer_range = [IntegerRange(from_value=lower, to_value=upper, step=1)]
    return descriptor


def _parameter_default(value):
    # ROS parameters have no tuples; arrays of doubles must be lists of floats.
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


def progress_status(info, state='running'):
    """DiagnosticStatus of one progress report (``tuner/status``).

    Level OK, or WARN while no particle has a finite fitness; ``message`` says the iteration;
    ``values`` hold every field of :func:`progress_message` (numbers as text, ``null`` as
    ``inf``, the gains as ``error_gain``, ``error_rate_gain``, ``output_gain``).
    """
    fields = json.loads(progress_message(info, state))
    gains = fields.pop('best_gains') or dict.fromkeys(GAIN_NAMES)
    fields.update(gains)
    level = DiagnosticStatus.OK if math.isfinite(info.best_fitness) else DiagnosticStatus.WARN
    return DiagnosticStatus(
        level=level, name='tuner', hardware_id='',
        message=f'{state}: iteration {info.iteration} of {info.total}',
        values=[KeyValue(key=key, value='inf' if value is None else str(value))
                for key, value in fields.items()])


def progress_message(info, state='running'):
    """JSON text of one progress report (``tuner/progress``).

    Parameters
    ----------
    info : ehas_pso_tuner.progress.ProgressInfo
    state : str
        ``'running'`` or ``'done'``.

    Returns
    -------
    str
        ``{"state", "iteration", "total", "best_fitness", "best_gains": {error_gain,
        error_rate_gain, output_gain} or null, "iteration_best_fitness", "n_infinite",
        "elapsed_s", "eta_s", "episodes_per_s", "periods_saved", "pruning_saved_fraction"}``;
        an infinite fitness is ``null``.
    """
    def number(value):
        return value if math.isfinite(value) else None
    return json.dumps({
        'state': state, 'iteration': info.iteration, 'total': info.total,
        'best_fitness': number(info.best_fitness),
        'best_gains': None if info.best_gains is None else dict(zip(GAIN_NAMES,
                                                                    info.best_gains)),
        'iteration_best_fitness': number(info.iteration_best_fitness),
        'n_infinite': info.n_infinite, 'elapsed_s': info.elapsed_s,
        'eta_s': number(info.eta_s), 'episodes_per_s': info.episodes_per_s,
        'periods_saved': info.periods_saved,
        'pruning_saved_fraction': info.pruning_saved_fraction})


class TunerNode(Node):
    """The tuner: parameters, validation, progress topic; :meth:`run` does the work.

    Raises
    ------
    TunerError
        From the constructor, if the parameters do not make valid settings (the message names
        the setting).
    """

    def __init__(self):
        super().__init__('tuner')
        try:
            self._configure()
        except TunerError:
            # Destroyed here, not by the garbage collector after rclpy's shutdown: a refused
            # node's handles (parameter services) must go while its context is alive.
            self.destroy_node()
            raise

    def _configure(self):
        defaults = TuningSettings()
        for name, (description, unit, lower, upper) in _SETTINGS.items():
            self._declare(name, _parameter_default(getattr(defaults, name)),
                          _descriptor(name, description, unit, lower, upper, True))
        for name, (default, description, read_only) in _NODE_PARAMETERS.items():
            lower, upper = ((0.0, 3600.0) if name == 'graph_timeout' else (None, None))
            self._declare(name, default, _descriptor(name, description, '', lower, upper,
                                                     read_only))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.settings = self._settings()
        self.namespaces = list(self.get_parameter('graph_namespaces').value)
        if len(set(self.namespaces)) != len(self.namespaces) or not self.namespaces:
            raise TunerError(f'graph_namespaces={self.namespaces!r} is not allowed: use a '
                             'non-empty list of distinct namespaces')
        timeout = self.get_parameter('graph_timeout').value
        if not (isinstance(timeout, float) and 0.0 < timeout <= 3600.0):
            raise TunerError(f'graph_timeout={timeout!r} is not allowed: use a finite number '
                             'in (0, 3600] s')
        self.progress_publisher = self.create_publisher(String, PROGRESS_TOPIC, PROGRESS_QOS)
        self.best_fitness_publisher = self.create_publisher(Float64, BEST_FITNESS_TOPIC,
                                                            PROGRESS_QOS)
        self.status_publisher = self.create_publisher(DiagnosticStatus, STATUS_TOPIC,
                                                      PROGRESS_QOS)

    def _declare(self, name, default, descriptor):
        try:
            self.declare_parameter(name, default, descriptor)
        except Exception as error:  # rclpy raises several types for a bad override value
            raise TunerError(f'{name}: the value given is not allowed ({error}); use '
                             f'{_KINDS[type(default)]} like the default {default!r}') from None

    def _settings(self):
        values = {name: self.get_parameter(name).value for name in _SETTINGS}
        return TuningSettings.from_dict(values, source='tuner parameters')

    def _on_set_parameters(self, parameters):
        # The tuning settings are read-only (rclpy refuses changes to them); what is left is
        # checked here so a wrong type never reaches the run.
        for parameter in parameters:
            if parameter.name == 'apply_best' and not isinstance(parameter.value, bool):
                return SetParametersResult(successful=False, reason=(
                    f'apply_best={parameter.value!r} is not allowed: use true or false'))
        for parameter in parameters:
            if parameter.name in _NODE_PARAMETERS:
                self.get_logger().info(f'parameter {parameter.name}: '
                                       f'{self.get_parameter(parameter.name).value!r} -> '
                                       f'{parameter.value!r}')
        return SetParametersResult(successful=True)

    def publish_progress(self, info, state='running'):
        """Publish ``info`` (a ProgressInfo) on ``tuner/progress``, ``best_fitness``, ``status``.

        With ``state='done'`` (the last progress of a run) wait up to :data:`FINAL_ACK_WAIT` s per
        topic until its readers have acknowledged it.
        """
        publishers = (self.progress_publisher, self.best_fitness_publisher,
                      self.status_publisher)
        self.progress_publisher.publish(String(data=progress_message(info, state)))
        self.best_fitness_publisher.publish(Float64(data=float(info.best_fitness)))
        self.status_publisher.publish(progress_status(info, state))
        if state == 'done':
            for publisher in publishers:
                publisher.wait_for_all_acked(Duration(seconds=FINAL_ACK_WAIT))


def _checkpoint_iteration(path, settings):
    """Iterations already completed in the checkpoint at ``path`` (0 without one).

    The file is validated (a regular file, the schema, the run's settings) before it is read:
    opening a FIFO there would block the node.

    Raises
    ------
    TunerError
        If something other than a checkpoint of ``settings`` is at ``path``.
    """
    if not os.path.lexists(path):
        return 0
    return read_checkpoint(path, settings)['optimizer']['iteration']


class _Progress:
    """Progress callback: the terminal bar and the progress topic."""

    def __init__(self, node):
        self.node = node
        self.bar = ProgressBar()
        self.last = None

    def __call__(self, info):
        self.bar(info)
        self.node.publish_progress(info)
        self.last = info


def _verification_entry(verification):
    return {'gains': dict(zip(GAIN_NAMES, verification.gains)),
            'graph_fitness': verification.graph_fitness,
            'batch_fitness': verification.batch_fitness,
            'relative_difference': verification.relative_difference,
            **verification.run.outcomes()}


def run(node):
    """Run the tuning described by the node's parameters; return the exit code.

    Parameters
    ----------
    node : TunerNode

    Returns
    -------
    int
        0 on success.
    """
    from ehas_pso_tuner.graph.client import GraphClient
    from ehas_pso_tuner.graph.evaluator import GraphEvaluator, verify_gains

    settings = node.settings
    logger = node.get_logger()
    output = Path(settings.output_dir)
    checkpoint = output / CHECKPOINT
    if not node.get_parameter('resume').value and checkpoint.is_file():
        checkpoint.unlink()
    completed = _checkpoint_iteration(checkpoint, settings)
    batch = make_batch_evaluator(settings)
    verify = node.get_parameter('verify_best').value
    apply = node.get_parameter('apply_best').value
    if verify and settings.uncertainty:
        raise TunerError('verify_best=true is not allowed with an uncertainty set: the graph '
                         'runs the nominal plant, the robust fitness covers every variant; set '
                         'verify_best false')
    output.mkdir(parents=True, exist_ok=True)
    settings.to_yaml(output / 'settings.yaml')
    graph = None
    evaluator = None
    client_node = None
    clients = []
    verification = {}
    try:
        if settings.evaluator == 'graph' or verify or apply:
            # A node of its own, spun only by the graph clients (the tuner node's executor
            # runs in another thread).
            client_node = rclpy.create_node('tuner_graph_client', context=node.context,
                                            start_parameter_services=False)
            timeout = node.get_parameter('graph_timeout').value
            clients = [GraphClient(client_node, namespace, timeout=timeout)
                       for namespace in node.namespaces]
            for client in clients:
                client.wait_for_graph(timeout)
            graph = GraphEvaluator(clients, settings, record_dir=output / 'episodes',
                                   record=settings.record_episodes, logger=logger)
            graph.iteration = completed + 1
            if completed == 0:
                logger.info('initial gains through the graph: '
                            f'{dict(zip(GAIN_NAMES, settings.initial_gains))}')
                initial = verify_gains(graph, batch, settings.initial_gains,
                                       output / 'episodes' / 'initial.mcap',
                                       {'label': 'initial gains'})
                verification['initial'] = _verification_entry(initial)
        if completed:
            logger.info(f'resuming from {checkpoint} after iteration {completed}')
        progress = _Progress(node)
        evaluator = {'graph': graph, 'batch': batch}.get(settings.evaluator)
        if evaluator is None:
            evaluator = make_evaluator(settings)
        result = run_tuning(settings, evaluator, progress=progress, checkpoint_path=checkpoint)
        paths = write_outputs(result, output)
        if progress.last is not None:
            node.publish_progress(progress.last, state='done')
        best_gains = None if result.best_gains is None else dict(zip(GAIN_NAMES,
                                                                     result.best_gains))
        logger.info(f'best fitness {result.best_fitness!r} with {best_gains}; wrote '
                    f'{paths["results"]} and {paths["parameters"]}')
        if result.best_gains is None:
            logger.error('every particle failed (+inf): nothing to verify or apply')
            return 1
        if graph is not None and settings.evaluator == 'graph':
            graph.write_best_episodes()
        if verify:
            best = verify_gains(graph, batch, result.best_gains,
                                output / 'episodes' / 'verify_best.mcap',
                                {'label': 'best gains (verification)'})
            verification['best'] = _verification_entry(best)
            logger.info(f'best gains through the graph: ITAE graph {best.graph_fitness!r}, '
                        f'batch {best.batch_fitness!r}, relative difference '
                        f'{best.relative_difference:.3g}')
        if verification:
            atomic_write_text(output / 'verification.yaml',
                              yaml.safe_dump(verification, sort_keys=False))
        # Read again: apply_best may be switched during the run.
        if node.get_parameter('apply_best').value:
            if not clients:
                logger.error('apply_best was set during the run, but the node is not connected '
                             'to a graph (start it with apply_best true): gains not applied')
                return 1
            for client in clients:
                client.set_gains(*result.best_gains)
            logger.info(f'applied the best gains to {[c.namespace or "/" for c in clients]}')
        return 0
    finally:
        for client in clients:
            client.close()
        if client_node is not None:
            client_node.destroy_node()
        if evaluator not in (None, graph, batch):
            evaluator.close()


#: What ``tuner_node --help`` says besides the parameters.
USAGE = NodeUsage('ehas_pso_tuner', 'tuner_node', 'ehas_pso_tuner.tuner_node',
                  'tunes the fuzzy PI gains KI, KP, KU by (accelerated) PSO against ITAE on the '
                  'batch, Dask or live-graph evaluator, then writes best_gains.yaml and exits',
                  'tuner_node', ('docs/tuner.md', 'docs/demo.md'))


def main(args=None):
    """Entry point ``tuner_node``: exit code 0 on success (also after ``--help``), 2 for a
    refused configuration."""
    if help_requested(sys.argv if args is None else args):
        return print_help(USAGE, TunerNode)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    spinner = None
    code = 1
    try:
        # Ctrl-C and SIGTERM interrupt the main thread, where the tuning runs; the checkpoint
        # then holds every completed iteration.
        with stop_signals():
            try:
                node = TunerNode()
            except TunerError as error:
                print(f'tuner_node: configuration refused: {error}', file=sys.stderr)
                code = 2
                return code
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
            # Parameter services and the progress topic stay live while the tuning runs.
            spinner = threading.Thread(target=executor.spin, daemon=True)
            spinner.start()
            code = run(node)
    except (TunerError, LogError) as error:
        # A graph or a log that fails during the run is a runtime failure (1); anything else is
        # a configuration the tuner refused (2).
        runtime = isinstance(error, (GraphError, LogError))
        kind = 'graph error' if isinstance(error, GraphError) else (
            'log error' if isinstance(error, LogError) else 'error')
        print(f'tuner_node: {kind}: {error}', file=sys.stderr)
        code = 1 if runtime else 2
    except KeyboardInterrupt:
        print('\ntuner_node: interrupted; start it again with the same parameters to resume '
              'from the checkpoint', file=sys.stderr)
        code = 130
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if spinner is not None:
            spinner.join(timeout=2.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
