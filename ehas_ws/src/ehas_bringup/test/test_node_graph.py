"""The three nodes in one process (one executor): lockstep equality, parameters, episodes, safety.

Cross-process tests of the same protocol (run script, driver swap, shutdown) are in the
integration tests; these run the real node classes without process start-up so they stay fast.
"""
import json
import math
import struct
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from ehas_fuzzy_controller import fis, fis_cli, fis_io  # noqa: E402
from ehas_fuzzy_controller.control_law import FuzzyPIGains  # noqa: E402
from ehas_fuzzy_controller.errors import FuzzyControllerError  # noqa: E402
from ehas_fuzzy_controller.controller_node import (  # noqa: E402
    FuzzyControllerNode, LockstepControl)
from ehas_load_profile.load_profile_node import LoadProfileNode  # noqa: E402
from ehas_load_profile.scenario import ExcavatorScenario, IdentificationScenario  # noqa: E402
from ehas_plant.parameters import PlantParameters  # noqa: E402
from ehas_plant.plant_node import LockstepSimulation, PlantNode  # noqa: E402
from ehas_pso_tuner.episode import run_episode  # noqa: E402
from ehas_pso_tuner.errors import TunerError  # noqa: E402
from ehas_pso_tuner.fitness import BatchEvaluator, FitnessSettings  # noqa: E402
from ehas_pso_tuner.graph.client import GraphClient  # noqa: E402
from ehas_pso_tuner.graph.evaluator import GraphEvaluator  # noqa: E402
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator  # noqa: E402

GAINS = dict(error_gain=20.0, error_rate_gain=0.5, output_gain=2.0)
DURATION = 0.3
PERIOD_NS = 1_000_000


class Graph:
    """Plant, controller and load profile in sim mode plus a client, on one executor."""

    def __init__(self, context, plant_overrides=(), controller_overrides=(),
                 load_profile_overrides=()):
        overrides = [Parameter(name, value=value) for name, value in GAINS.items()]
        self.plant = PlantNode(context=context, parameter_overrides=[
            Parameter('episode_duration', value=DURATION), *plant_overrides])
        self.controller = FuzzyControllerNode(
            context=context, parameter_overrides=[*overrides, *controller_overrides])
        self.load_profile = LoadProfileNode(context=context,
                                            parameter_overrides=list(load_profile_overrides))
        self.client = rclpy.create_node('graph_test_client', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes = [self.plant, self.controller, self.load_profile, self.client]
        for node in self.nodes:
            self.executor.add_node(node)
        self.statuses, self.states, self.references, self.commands = [], {}, {}, {}
        reliable = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.client.create_subscription(
            String, 'episode/status', lambda m: self.statuses.append(json.loads(m.data)),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        for topic, table, field in (('actuator/state', self.states, 'position'),
                                    ('scenario/reference', self.references, 'position'),
                                    ('actuator/valve_command', self.commands, 'effort')):
            self.client.create_subscription(
                JointState, topic, lambda m, t=table, f=field: t.__setitem__(
                    m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                    getattr(m, f)[0]), reliable)

    def spin_until(self, predicate, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, 'timed out'
            self.executor.spin_once(timeout_sec=0.01)

    def trigger(self, service):
        client = self.client.create_client(Trigger, service)
        self.spin_until(lambda: client.service_is_ready())
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done)
        self.client.destroy_client(client)
        return future.result()

    def run_episode(self):
        for service in ('fuzzy_controller/reset', 'load_profile/reset', 'plant/reset'):
            assert self.trigger(service).success
        episode = self.statuses[-1]['episode']
        assert self.trigger('plant/start_episode').success
        self.spin_until(lambda: self.statuses[-1]['episode'] == episode
                        and self.statuses[-1]['status'] in ('completed', 'aborted'))
        end = time.monotonic() + 0.2
        while time.monotonic() < end:   # let the recorder drain
            self.executor.spin_once(timeout_sec=0.01)
        return self.statuses[-1]

    def remove(self, node):
        self.nodes.remove(node)
        self.executor.remove_node(node)
        node.destroy_node()

    def close(self):
        for node in list(self.nodes):
            self.remove(node)
        self.executor.shutdown()


@pytest.fixture
def graph(context):
    graph = Graph(context)
    yield graph
    graph.close()


def graph_itae(graph, status):
    start, itae = status['start_time_ns'], 0.0
    steps = status['steps_total']
    for k in range(steps):
        stamp = start + k * PERIOD_NS
        itae += (k * 1e-3) * abs(graph.references[stamp] - graph.states[stamp]) * 1e-3
    return itae


def test_graph_episode_equals_the_ros_free_episode_and_repeats(graph):
    expected = run_episode(PlantParameters(), FuzzyPIGains(**GAINS), ExcavatorScenario(),
                           duration=DURATION)
    first = graph.run_episode()
    assert first['status'] == 'completed' and first['steps'] == round(DURATION / 1e-3)
    positions = [graph.states[first['start_time_ns'] + k * PERIOD_NS] for k in range(300)]
    commands = [graph.commands[first['start_time_ns'] + k * PERIOD_NS] for k in range(300)]
    np.testing.assert_array_equal(positions, expected.position)
    np.testing.assert_array_equal(commands, expected.command)
    assert graph_itae(graph, first) == expected.itae
    assert len(graph.commands) == 300   # exactly one command per control period

    second = graph.run_episode()
    assert second['episode'] == first['episode'] + 1
    assert second['start_time_ns'] == first['start_time_ns'] + 300 * PERIOD_NS
    assert graph_itae(graph, second) == expected.itae


def test_lockstep_episode_with_a_loop_delay_equals_the_batch_with_that_delay(context):
    # 1.25 ms: one whole period and one substep of the next, set as a user would, by parameter;
    # the reference moves from t = 0 so the delay shows in the commands.
    graph = Graph(context, plant_overrides=[Parameter('loop_delay', value=1.25e-3)],
                  load_profile_overrides=[Parameter(name, value=value)
                                          for name, value in MOVING.items()])
    try:
        status = graph.run_episode()
        assert status['status'] == 'completed'
        plant = PlantParameters(loop_delay=1.25e-3)
        scenario = ExcavatorScenario(**MOVING)
        expected = run_episode(plant, FuzzyPIGains(**GAINS), scenario, duration=DURATION)
        ideal = run_episode(PlantParameters(), FuzzyPIGains(**GAINS), scenario,
                            duration=DURATION)
        start = status['start_time_ns']
        positions = [graph.states[start + k * PERIOD_NS] for k in range(300)]
        np.testing.assert_array_equal(positions, expected.position)
        assert graph_itae(graph, status) == expected.itae != ideal.itae
        batch = BatchEvaluator(plant, expected.reference, expected.load,
                               FitnessSettings(leakage_openings=(plant.leakage_opening,)))
        assert batch.evaluate([[GAINS['error_gain'], GAINS['error_rate_gain'],
                                GAINS['output_gain']]])[0] == expected.itae
    finally:
        graph.close()


def test_identification_scenario_runs_in_the_graph_as_the_ros_free_episode(context):
    # 1.5 s: the hold at the start position and the first step with its load step.
    duration = 1.5
    graph = Graph(context, plant_overrides=[Parameter('episode_duration', value=duration)],
                  load_profile_overrides=[Parameter('scenario', value='identification')])
    try:
        assert graph.load_profile.scenario == IdentificationScenario()
        status = graph.run_episode()
        assert status['status'] == 'completed'
        expected = run_episode(PlantParameters(), FuzzyPIGains(**GAINS), IdentificationScenario(),
                               duration=duration)
        start = status['start_time_ns']
        positions = [graph.states[start + k * PERIOD_NS] for k in range(expected.steps)]
        np.testing.assert_array_equal(positions, expected.position)
        assert np.ptp(expected.position) > 0.01
        # Switched back and forth at run time like any scenario; the shared fields follow.
        load_profile = graph.load_profile
        assert load_profile.set_parameters([Parameter('scenario', value='excavator')])[
            0].successful and load_profile.scenario == ExcavatorScenario()
        assert load_profile.set_parameters([Parameter('scenario', value='identification'),
                                            Parameter('duration', value=12.0)])[0].successful
        assert load_profile.scenario == IdentificationScenario(duration=12.0)
        refused = load_profile.set_parameters([Parameter('duration', value=5.0)])[0]
        assert not refused.successful and 'leaves' in refused.reason
    finally:
        graph.close()


#: A rule table unlike Table 1: the full-rate PI table dU = E + dE (clipped), where Table 1 is
#: the half-rate one; near the origin it doubles the increments of the (PS, PS) cells.
FULL_RATE_RULES = np.clip(np.add.outer(np.arange(7), np.arange(7)) - 3, 0, 6)
#: The reference moves from t = 0 on, so the 0.3 s episode leaves the origin of the table.
MOVING = dict(extend_start_time=0.0, extend_end_time=1.0)


@pytest.mark.parametrize('table', ['exported literal', 'full rate'])
def test_controller_with_a_rules_file_runs_the_ros_free_episode_of_that_table(context, tmp_path,
                                                                              table):
    path = tmp_path / 'rules.fis'
    if table == 'full rate':
        rules = fis.validate_rules(FULL_RATE_RULES)
        fis_io.write_fis(path, rules)
    else:
        # Round trip: the file `scripts/fis export` writes gives the default controller.
        assert fis_cli.main(['export', str(path)]) == 0
        rules = fis.LITERAL_RULES
    graph = Graph(context, controller_overrides=[Parameter('rules_file', value=str(path))],
                  load_profile_overrides=[Parameter(n, value=v) for n, v in MOVING.items()])
    try:
        np.testing.assert_array_equal(graph.controller.law.settings.rules, rules)
        assert graph.controller.settings.rule_base == (f'rules_file {str(path)!r} '
                                                       f'({fis.describe_rules(rules)})')
        status = graph.run_episode()
    finally:
        graph.close()
    scenario = ExcavatorScenario(**MOVING)
    expected = run_episode(PlantParameters(), FuzzyPIGains(**GAINS), scenario,
                           duration=DURATION, rules=rules)
    literal = run_episode(PlantParameters(), FuzzyPIGains(**GAINS), scenario, duration=DURATION)
    assert status['status'] == 'completed', status
    stamps = [status['start_time_ns'] + k * PERIOD_NS for k in range(300)]
    commands = [graph.commands[s] for s in stamps]
    np.testing.assert_array_equal([graph.states[s] for s in stamps], expected.position)
    np.testing.assert_array_equal(commands, expected.command)
    assert graph_itae(graph, status) == expected.itae
    # The file's table is what ran: the full-rate table commands differ from Table 1's.
    assert (commands == list(literal.command)) == (table == 'exported literal')


def test_graph_evaluator_equals_the_batch_of_the_controllers_rules_file(context, tmp_path):
    path = tmp_path / 'full_rate.fis'
    fis_io.write_fis(path, FULL_RATE_RULES)
    # A reference that moves from t = 0, so a short episode leaves the origin of the table.
    scenario = tmp_path / 'ramp.csv'
    scenario.write_text('time,reference,load\n0,0.05,0\n0.3,0.08,0\n')
    settings = TuningSettings(duration=DURATION, scenario=str(scenario), rules_file=str(path))
    graph = Graph(context, controller_overrides=[Parameter('rules_file', value=str(path))])
    client = GraphClient(graph.client, timeout=20.0)
    try:
        np.testing.assert_array_equal(client.settings().controller.rules, FULL_RATE_RULES)
        with pytest.raises(TunerError, match=f"runs rules_file {str(path)!r} .*the batch "
                                             "evaluation rule_table 'literal' .*cannot be "
                                             'compared'):
            GraphEvaluator([client], settings.replace(rules_file=''))
        gains = np.array([[2000.0, 10.0, 0.5]])
        fitness = GraphEvaluator([client], settings).evaluate(gains)
    finally:
        client.close()
        graph.close()
    batch = make_batch_evaluator(settings).evaluate(gains)
    assert np.isfinite(batch[0]) and abs(fitness[0] - batch[0]) <= 1e-12 * batch[0]
    assert batch[0] != make_batch_evaluator(settings.replace(rules_file='')).evaluate(gains)[0]


def test_client_and_evaluator_take_the_table_from_the_controller_not_its_path(
        context, tmp_path, monkeypatch):
    # A relative rules_file, read by the controller in its own working directory and edited
    # after its start: reading the path again here would give no table or another one.
    controller_dir, client_dir = tmp_path / 'controller', tmp_path / 'client'
    controller_dir.mkdir()
    client_dir.mkdir()
    fis_io.write_fis(controller_dir / 'rules.fis', FULL_RATE_RULES)
    monkeypatch.chdir(controller_dir)
    graph = Graph(context, controller_overrides=[Parameter('rules_file', value='rules.fis')])
    monkeypatch.chdir(client_dir)
    (controller_dir / 'rules.fis').write_text('edited after the start\n')
    # The tuner's own copy of the table, under another path.
    fis_io.write_fis(client_dir / 'copy.fis', FULL_RATE_RULES)
    settings = TuningSettings(duration=DURATION, rules_file=str(client_dir / 'copy.fis'))
    client = GraphClient(graph.client, timeout=20.0)
    try:
        answer = graph.trigger('fuzzy_controller/rules')
        assert answer.success
        table, sha256, rule_base = fis_io.rules_from_json(answer.message)
        np.testing.assert_array_equal(table, FULL_RATE_RULES)
        assert sha256 == fis.rules_sha256(FULL_RATE_RULES)
        assert rule_base == graph.controller.settings.rule_base
        running = client.running_rules()
        assert running.sha256 == sha256 and running.rule_base.startswith("rules_file 'rules.fis'")
        np.testing.assert_array_equal(client.settings().controller.rules, FULL_RATE_RULES)
        GraphEvaluator([client], settings)
        with pytest.raises(TunerError, match="runs rules_file 'rules.fis' .*the batch "
                                             "evaluation rule_table 'literal'"):
            GraphEvaluator([client], settings.replace(rules_file=''))
    finally:
        client.close()
        graph.close()


def test_realtime_nodes_keep_their_time_base_and_exact_ranges(context):
    from ehas_plant.reference_driver import ReferenceDriver
    # Normal scheduling: at the default priority pytest's own thread would go on SCHED_FIFO.
    normal = [Parameter('realtime_priority', value=0)]
    realtime = [Parameter('time_mode', value='realtime')]
    nodes = [PlantNode(context=context, parameter_overrides=realtime + normal),
             FuzzyControllerNode(context=context, parameter_overrides=realtime + normal),
             LoadProfileNode(context=context, parameter_overrides=realtime),
             ReferenceDriver(context=context, parameter_overrides=normal)]
    try:
        for node in nodes:
            result, = node.set_parameters([Parameter('use_sim_time', value=True)])
            assert not result.successful, node.get_name()
            assert 'read-only in realtime mode after start' in result.reason
            assert node.get_parameter('use_sim_time').value is False
        plant, controller = nodes[:2]
        # Within rclpy's 1e-6 relative tolerance beyond the ends: refused all the same.
        for node, name, value in ((controller, 'error_gain', 1000001.0),
                                  (controller, 'max_position', 10.000001),
                                  (controller, 'feedback_timeout', 60.00001),
                                  (plant, 'lockstep_timeout', 3600.001)):
            result, = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and 'the ends of the range are exact' in result.reason
    finally:
        for node in nodes:
            node.destroy_node()


def test_controller_refuses_a_rules_file_it_cannot_run(context, tmp_path):
    fis_io.write_fis(tmp_path / 'good.fis', fis.LITERAL_RULES)
    good = (tmp_path / 'good.fis').read_text().splitlines()
    five_terms = [line.replace('NumMFs=7', 'NumMFs=5') for line in good]
    broken = [line.replace('4 4, 4 (1) : 1', '4 4 4 (1) : 1') for line in good]
    cases = {
        'missing.fis': (None, 'cannot be read as a .fis text file'),
        'five_terms.fis': (five_terms, f':{five_terms.index("NumMFs=5") + 1}: '),
        'broken.fis': (broken, f':{broken.index("4 4 4 (1) : 1") + 1}: '),
    }
    for name, (lines, fragment) in cases.items():
        path = tmp_path / name
        if lines is not None:
            path.write_text('\n'.join(lines) + '\n')
        with pytest.raises(FuzzyControllerError) as refused:
            FuzzyControllerNode(context=context, parameter_overrides=[
                Parameter('rules_file', value=str(path))])
        message = str(refused.value)
        assert '\n' not in message
        assert message.startswith(f'rules_file = {str(path)!r} is not allowed: {path}')
        assert fragment in message and "use a readable .fis file of this controller's FIS" \
            in message, message
    with pytest.raises(FuzzyControllerError, match="rule_table = 'odd_symmetric' is not allowed "
                                                   "with rules_file"):
        FuzzyControllerNode(context=context, parameter_overrides=[
            Parameter('rules_file', value=str(tmp_path / 'good.fis')),
            Parameter('rule_table', value='odd_symmetric')])


def test_rules_file_is_read_only_and_named_in_the_log_and_diagnostics(context, tmp_path):
    path = tmp_path / 'rules.fis'
    fis_io.write_fis(path, FULL_RATE_RULES)
    node = FuzzyControllerNode(context=context, parameter_overrides=[
        Parameter('rules_file', value=str(path)), Parameter('time_mode', value='realtime'),
        Parameter('realtime_priority', value=0), Parameter('lock_memory', value=False)])
    try:
        described = node.describe_parameter('rules_file')
        assert described.read_only and 'read once at start-up' in described.description
        result = node.set_parameters([Parameter('rules_file', value='')])[0]
        assert not result.successful and 'read-only' in result.reason
        refused = node.set_parameters([Parameter('rule_table', value='odd_symmetric')])[0]
        assert not refused.successful and 'rules_file' in refused.reason
        # A gain change keeps the table read at start-up (the file is not read again).
        path.write_text('edited')
        assert node.set_parameters([Parameter('output_gain', value=3.0)])[0].successful
        np.testing.assert_array_equal(node.law.settings.rules, FULL_RATE_RULES)
        phrase = f'rules_file {str(path)!r} (49 rules, not a built-in table, sha256 '
        assert node.settings.rule_base.startswith(phrase)
        assert node.mode.diagnostics()[2]['rules'] == node.settings.rule_base
    finally:
        node.destroy_node()


def test_disarmed_sim_controller_answers_zero_volts_until_reset(graph):
    expected = run_episode(PlantParameters(), FuzzyPIGains(**GAINS), ExcavatorScenario(),
                           duration=DURATION)
    client = graph.client.create_client(SetBool, 'fuzzy_controller/arm')
    graph.spin_until(client.service_is_ready)
    future = client.call_async(SetBool.Request(data=False))
    graph.spin_until(future.done)
    graph.client.destroy_client(client)
    for service in ('load_profile/reset', 'plant/reset'):   # no fuzzy_controller/reset
        assert graph.trigger(service).success
    episode = graph.statuses[-1]['episode']
    assert graph.trigger('plant/start_episode').success
    graph.spin_until(lambda: graph.statuses[-1]['episode'] == episode
                     and graph.statuses[-1]['status'] == 'completed')
    start = graph.statuses[-1]['start_time_ns']
    graph.spin_until(lambda: all(start + k * PERIOD_NS in graph.commands for k in range(300)))
    assert [graph.commands[start + k * PERIOD_NS] for k in range(300)] == [0.0] * 300
    # The reset arms again, and the next episode is the ROS-free one bit for bit.
    assert graph_itae(graph, graph.run_episode()) == expected.itae


def _lose_once(method, step):
    """``method`` (a lockstep callback taking CDR bytes) that loses the first message of
    ``step`` (counted from the first stamp it sees), as a best-effort reader may."""
    seen = {}

    def lossy(self, data):
        sec, nanosec = struct.unpack_from('<iI', data, 4)   # header.stamp after the CDR header
        stamp = sec * 1_000_000_000 + nanosec
        first = seen.setdefault('first', stamp)
        if (stamp - first) // PERIOD_NS == step and not seen.get('lost'):
            seen['lost'] = True
            return
        method(self, data)
    return lossy


def test_lost_state_and_lost_command_are_recovered_exactly(context, monkeypatch):
    monkeypatch.setattr(LockstepControl, 'on_state', _lose_once(LockstepControl.on_state, 5))
    monkeypatch.setattr(LockstepSimulation, 'on_command',
                        _lose_once(LockstepSimulation.on_command, 9))
    graph = Graph(context, plant_overrides=[Parameter('state_retransmit_interval', value=0.05)])
    try:
        status = graph.run_episode()
    finally:
        graph.close()
    expected = run_episode(PlantParameters(), FuzzyPIGains(**GAINS), ExcavatorScenario(),
                           duration=DURATION)
    assert status['status'] == 'completed', status
    # Step 5: the state is sent again and answered; step 9: the answer to the state sent again
    # is the command already computed, not a second step of the law.
    assert status['retransmissions'] >= 2
    stamps = [status['start_time_ns'] + k * PERIOD_NS for k in range(300)]
    np.testing.assert_array_equal([graph.states[s] for s in stamps], expected.position)
    np.testing.assert_array_equal([graph.commands[s] for s in stamps], expected.command)
    assert graph_itae(graph, status) == expected.itae


def test_parameter_change_takes_effect_and_refusals_change_nothing(graph):
    controller, plant = graph.controller, graph.plant
    result = controller.set_parameters([Parameter('output_gain', value=3.0)])[0]
    assert result.successful and controller.law.settings.output_gain == 3.0
    refused = {
        ('error_gain', 0.0): 'error_gain',                   # dataclass: must be > 0
        ('error_gain', math.nan): 'out of range',            # descriptor range
        ('error_gain', 5): 'Wrong parameter type',           # integer for a double
        ('max_position', -0.5): 'max_position = -0.5 m',     # below min_position
        ('rule_table', 'table1'): "rule_table = 'table1'",
        ('control_rate', 500.0): 'read-only',
    }
    for (name, value), words in refused.items():
        result = controller.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and words in result.reason, (name, result.reason)
    assert controller.settings.error_gain == GAINS['error_gain']
    assert controller.settings.output_gain == 3.0

    old_pvec = plant.pvec
    assert plant.set_parameters([Parameter('leakage_opening', value=235e-5)])[0].successful
    assert plant.parameters.leakage_opening == 235e-5 and plant.pvec is not old_pvec
    for (name, value), words in {('return_pressure', 8e6): 'return_pressure',
                                 ('piston_area', 1e-3): 'read-only',
                                 ('leakage_opening', -1e-5): 'out of range',
                                 ('initial_position', 0.5): 'initial_position = 0.5 m',
                                 ('valve_dynamics', 'third_order'): 'read-only'}.items():
        result = plant.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and words in result.reason, (name, result.reason)
    assert plant.parameters.return_pressure == 0.0


def test_set_parameters_service_returns_the_reason(graph):
    client = graph.client.create_client(SetParameters, 'fuzzy_controller/set_parameters')
    graph.spin_until(client.service_is_ready)
    request = SetParameters.Request(parameters=[ParameterMsg(
        name='output_limit', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                  double_value=0.0))])
    future = client.call_async(request)
    graph.spin_until(future.done)
    result = future.result().results[0]
    assert not result.successful and 'output_limit' in result.reason


def test_missing_controller_aborts_with_a_reason_and_reset_rearms(context):
    graph = Graph(context, plant_overrides=[Parameter('lockstep_timeout', value=0.2)])
    try:
        graph.remove(graph.controller)   # nobody answers the plant's states
        assert graph.trigger('load_profile/reset').success
        assert graph.trigger('plant/reset').success
        assert graph.trigger('plant/start_episode').success
        graph.spin_until(lambda: graph.statuses[-1]['status'] == 'aborted', timeout=10.0)
        assert 'within lockstep_timeout = 0.2 s' in graph.statuses[-1]['reason']
        assert not graph.trigger('plant/start_episode').success
        assert graph.trigger('plant/reset').success
        graph.spin_until(lambda: graph.statuses[-1]['status'] == 'ready')
        # Sim time jumped past every stamp the aborted episode could have used.
        assert graph.statuses[-1]['start_time_ns'] == 300 * PERIOD_NS
    finally:
        graph.close()


def _state(position, stamp_ns=0):
    # The controller's subscriptions are raw: its callbacks take CDR bytes.
    from rclpy.serialization import serialize_message
    msg = JointState(name=['piston'], position=[position], velocity=[0.0], effort=[0.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return serialize_message(msg)


@pytest.mark.serial  # realtime timing: run alone (scripts/test.sh)
def test_realtime_controller_arming_fresh_samples_watchdog_and_faults(context):
    node = FuzzyControllerNode(context=context, parameter_overrides=[
        Parameter('time_mode', value='realtime'), Parameter('feedback_timeout', value=0.5),
        # In this test process: no SCHED_FIFO for pytest and everything it runs after this.
        Parameter('realtime_priority', value=0), Parameter('lock_memory', value=False),
        *[Parameter(name, value=value) for name, value in GAINS.items()]])
    published = []
    node.publish_command = lambda stamp, command: published.append((stamp, command))
    mode = node.mode
    # What the controller publishes on /diagnostics at once (arming, disarming, reset).
    reports = []
    mode._diagnostics.publish = lambda: reports.append(mode.diagnostics()[2])
    now = node.get_clock().now().nanoseconds
    try:
        mode.tick()                       # no feedback yet: disarmed, 0 V stamped now
        assert published[-1][1] == 0.0 and published[-1][0] >= now
        assert mode.arm() == (False, 'not armed: no feedback on actuator/state yet')
        mode.on_reference(_state(0.2))
        mode.on_state(_state(0.05, 7))
        mode.tick()                       # disarmed: 0 V answering the usable sample
        assert published[-1] == (7, 0.0) and not mode.loop.armed
        armed, message = mode.arm()
        assert armed and 'armed at position 0.05 m' in message
        mode.tick()
        mode.on_state(_state(0.05, 8))
        mode.tick()
        first = published[-1]
        assert first[0] == 8 and first[1] > 0.0
        assert reports[-1]['armed'] and reports[-1]['episode_sample_to_command_samples'] == 0
        # One latency per law step (samples 7 and 8), sample stamp to publish on the ROS clock.
        values = mode.diagnostics()[2]
        assert values['sample_to_command_samples'] == values['law_steps'] == 2
        assert values['episode_sample_to_command_samples'] == 2
        assert values['sample_to_command_max_s'] >= (now - 8) * 1e-9
        assert values['scheduling'].startswith('SCHED_')
        mode.tick()                       # no fresh sample: the command is held, no law step
        assert published[-1] == first and mode.loop.counts.late_samples == 1
        mode.on_state(_state(0.05, 8))    # the same stamp again: ignored
        mode.tick()
        assert published[-1] == first and mode.loop.counts.stale_samples == 1
        time.sleep(0.55)                  # feedback silent for longer than the timeout
        mode.tick()
        assert published[-1][1] == 0.0 and published[-1][0] > 8 and not mode.loop.armed
        assert 'feedback_timeout 0.5 s' in mode.loop.disarm_reason
        assert reports[-1]['armed'] is False and reports[-1]['disarm_cause'] == 'watchdog'
        assert reports[-1]['feedback_timeout'] == 0.5
        mode.on_state(_state(0.05, 9))    # feedback returns: still disarmed until armed
        mode.tick()
        assert published[-1] == (9, 0.0)
        assert 'still disarmed' in mode.reset()
        assert mode.arm()[0]
        mode.on_state(_state(math.nan, 10))
        mode.tick()
        assert published[-1][1] == 0.0 and published[-1][0] != 10
        assert 'not finite' in mode.loop.disarm_reason and mode.loop.faulted
        level, text, values = mode.diagnostics()
        assert level == 'ERROR' and 'not finite' in text and values['faults'] == 2
        assert values['disarm_cause'] == 'feedback' and reports[-1]['disarm_cause'] == 'feedback'
        mode.on_state(_state(0.4, 11))    # beyond max_position + tolerance
        assert mode.arm() == (False, 'not armed: feedback position 0.4 m is outside the stroke '
                                     'limits [0.0, 0.3] m (tolerance 0.005 m)')
    finally:
        node.destroy_node()


@pytest.mark.serial  # realtime timing: run alone (scripts/test.sh)
def test_realtime_plant_measures_each_command_until_the_tick_that_applies_it(context):
    from ehas_graph.contract import VALVE_JOINT, decode_status
    from ehas_graph.messages import JointStateLayout
    node = PlantNode(context=context, parameter_overrides=[
        Parameter('time_mode', value='realtime'),
        # In this test process: no SCHED_FIFO for pytest and everything it runs after this.
        Parameter('realtime_priority', value=0), Parameter('lock_memory', value=False)])
    statuses = []
    node._status_publisher.publish = lambda msg: statuses.append(decode_status(msg.data))
    mode = node.mode
    command = JointStateLayout([VALVE_JOINT], (0, 0, 1))
    try:
        mode.tick()
        assert mode.start() is None and statuses[-1]['latency']['sample_to_apply']['samples'] == 0
        sample_ns = node.get_clock().now().nanoseconds - 3_000_000   # a sample 3 ms old
        mode.on_command(command.encode(sample_ns, 0.5))
        mode.on_command(command.encode(sample_ns + 1, 0.6))   # replaced before any tick
        time.sleep(0.002)
        mode.tick()                                  # applies the newest command
        mode.tick()                                  # no new command: nothing to count
        node.abort('reset')
        latency = statuses[-1]['latency']
        assert statuses[-1]['status'] == 'aborted'
        assert latency['sample_to_apply']['samples'] == latency['arrival_to_apply']['samples'] == 1
        # The sample was 3 ms old on arrival and the tick came at least 2 ms later.
        applied = latency['sample_to_apply']['max_s']
        assert 5.0 > applied > latency['arrival_to_apply']['max_s'] >= 2e-3 and applied >= 5e-3
        values = mode.diagnostics()[2]
        assert values['sample_to_apply_samples'] == 1 and values['scheduling'].startswith('SCHED_')
    finally:
        node.destroy_node()
