"""Graph evaluator on live node graphs: equality with the batch evaluator, two copies, +inf."""
import math
import os

import numpy as np
import pytest
import yaml

from ehas_fuzzy_controller import fis, fis_io
from ehas_bringup import launcher
from ehas_graph.testing import transports_of
from ehas_log import analysis
from ehas_log.bag import BagReader
from ehas_pso_tuner.errors import TunerError
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.graph.evaluator import GraphEvaluator, verify_gains
from ehas_pso_tuner.tuning import TuningSettings, make_batch_evaluator

# Short episodes keep the test fast; the lockstep makes them as exact as 20 s ones.
DURATION = 2.0
# Tight enough that a nearly open-loop particle (KU = 1e-4 V) breaks it within 2 s, loose
# enough (250x) for the tracking particles.
ERROR_LIMIT = 1e-3
SETTINGS = TuningSettings(duration=DURATION, error_limit=ERROR_LIMIT)
NAMESPACES = ('copy1', 'copy2')
GOOD = [(3000.0, 15.0, 0.4), (2000.0, 10.0, 0.5)]
ABORTS = (2000.0, 10.0, 1e-4)
# Above the controller's declared range of error_gain (1e6 1/m): SetParameters refuses it.
REFUSED = (2e6, 10.0, 0.5)


@pytest.fixture(scope='module')
def clients(ros_env, ros_node, tmp_path_factory):
    logs = tmp_path_factory.mktemp('graph_logs')
    processes = []
    try:
        for namespace in NAMESPACES:
            processes += launcher.start_graph(logs / namespace, namespace, ros_env,
                                             plant={'leakage_opening': 235e-5,
                                                    'episode_duration': DURATION})
        graph_clients = [GraphClient(ros_node, namespace) for namespace in NAMESPACES]
        for client in graph_clients:
            client.wait_for_graph(120.0)
        yield graph_clients
        for client in graph_clients:
            client.close()
    finally:
        for proc in reversed(processes):
            proc.stop(timeout=5.0)
        assert not any(proc.is_running() for proc in processes)


@pytest.fixture(scope='module')
def batch():
    return make_batch_evaluator(SETTINGS)


def test_one_particle_equals_the_batch_evaluator_and_is_recorded(clients, batch, tmp_path,
                                                                 decode_independently):
    evaluator = GraphEvaluator(clients[:1], SETTINGS, record_dir=tmp_path, record='all')
    particle = np.array([GOOD[0]])
    fitness = evaluator.evaluate(particle)
    expected = batch.evaluate(particle)
    assert math.isfinite(expected[0])
    assert abs(fitness[0] - expected[0]) <= 1e-6 * expected[0]
    assert clients[0].get_gains() == GOOD[0]
    log = tmp_path / 'iter0001_particle000_x0-0.mcap'
    series = analysis.load_log(log)
    assert series.settings['iteration'] == 1 and series.settings['particle'] == 0
    assert series.settings['gains'] == dict(zip(('error_gain', 'error_rate_gain',
                                                 'output_gain'), GOOD[0]))
    assert series.settings['itae'] == fitness[0]
    assert series.position.size == round(DURATION / SETTINGS.control_period)
    assert decode_independently(log) == BagReader(log).message_counts
    assert yaml.safe_load(BagReader(log).rosbag2_metadata)['relative_file_paths'] == [log.name]
    assert evaluator.iteration == 2 and evaluator.best.gains == GOOD[0]

    check = verify_gains(evaluator, batch, GOOD[1], tmp_path / 'verify.mcap')
    assert check.relative_difference <= 1e-6
    assert check.batch_fitness == batch.evaluate(np.array([GOOD[1]]))[0]
    assert (tmp_path / 'verify.mcap').is_file()


def test_an_episode_log_holds_what_the_graph_published(clients, tmp_path,
                                                         decode_independently):
    # The log of a graph episode is its messages as received, not arrays re-serialised after
    # the episode: /clock at the plant's rate, the publishers' offered QoS, the same arrays.
    evaluator = GraphEvaluator(clients[:1], SETTINGS)
    log = tmp_path / 'live.mcap'
    run = evaluator.run_gains(GOOD[1], log, {'label': 'live'})
    episode = run.episodes[0]
    assert episode.ok
    reader = BagReader(log)
    counts = reader.message_counts
    assert decode_independently(log) == counts
    steps = round(DURATION / SETTINGS.control_period)
    # The plant publishes its clock (a copy's own /copy1/clock) every clock_decimation = 50
    # steps (20 Hz of sim time) and at the episode's start and end; a reconstruction had /clock
    # at every step.
    # (A client that lags under load loses some samples of the depth-10 clock.)
    assert 0 < counts.get('/copy1/clock', 0) <= DURATION * 50, counts
    assert '/clock' not in counts
    assert counts['/copy1/actuator/state'] >= steps
    assert counts['/copy1/actuator/diagnostics'] >= steps // 10
    topics = reader.topics
    for topic in ('/copy1/scenario/reference', '/copy1/scenario/load', '/copy1/episode/status'):
        assert 'durability: transient_local' in topics[topic].offered_qos_profiles, topic
    for topic in ('/copy1/actuator/state', '/copy1/actuator/valve_command', '/copy1/clock'):
        assert 'durability: volatile' in topics[topic].offered_qos_profiles, topic
    # Log time = reception, publish time = the DDS source timestamp, one clock on one host.
    messages = list(reader.messages('/copy1/actuator/state', decoder=None))
    assert all(m.publish_time_ns <= m.log_time_ns for m in messages)
    assert any(m.publish_time_ns < m.log_time_ns for m in messages)
    assert np.all(np.diff([m.log_time_ns for m in reader.messages(decoder=None)]) >= 0)
    series = analysis.load_log(log)
    np.testing.assert_array_equal(series.stamp_ns - series.stamp_ns[0],
                                  np.arange(steps) * 1_000_000)
    for name in ('position', 'velocity', 'command', 'reference', 'load'):
        np.testing.assert_array_equal(getattr(series, name), getattr(episode, name), name)
    assert series.settings['itae'] == episode.itae == run.fitness
    assert series.settings['label'] == 'live' and series.settings['status'] == 'completed'
    assert series.metrics()['itae'] == pytest.approx(episode.itae, rel=1e-12)
    # Written, the log's messages are dropped (the verification keeps only the arrays).
    assert episode.log.discarded


def test_two_copies_share_the_swarm_and_failed_particles_score_inf(clients, batch):
    evaluator = GraphEvaluator(clients, SETTINGS)
    particles = np.array([GOOD[0], GOOD[1], REFUSED, ABORTS])
    fitness = evaluator.evaluate(particles)
    expected = batch.evaluate(particles)
    assert np.all(np.isfinite(fitness[:2]))
    np.testing.assert_allclose(fitness[:2], expected[:2], rtol=1e-6, atol=0.0)
    # Refused gains never run; the aborted episode is cut off at the error limit like the
    # batch one. Neither stops the evaluation of the swarm.
    assert fitness[2] == math.inf and fitness[3] == math.inf and expected[3] == math.inf
    # Waves of two: copy1 ran particle 0 (then refused particle 2), copy2 particles 1 and 3.
    assert clients[0].get_gains() == GOOD[0]
    assert clients[1].get_gains() == ABORTS
    assert evaluator.episodes_run == 4
    # The run goes on after +inf particles: the next swarm is scored normally.
    again = evaluator.evaluate(np.array([GOOD[1]]))
    assert abs(again[0] - expected[1]) <= 1e-6 * expected[1]


def test_bad_configuration_is_refused_naming_the_setting(clients, tmp_path):
    with pytest.raises(TunerError, match='n_substeps=7'):
        GraphEvaluator(clients[:1], SETTINGS.replace(n_substeps=7))
    with pytest.raises(TunerError, match='clients'):
        GraphEvaluator([clients[0], clients[0]], SETTINGS)
    # The controllers run without rules_file (read-only): a batch table that is no built-in
    # table cannot be put on them, so graph and batch fitness would not be comparable.
    fis_io.write_fis(tmp_path / 'full_rate.fis',
                     np.clip(np.add.outer(np.arange(7), np.arange(7)) - 3, 0, 6))
    with pytest.raises(TunerError, match="namespace 'copy1' runs rule_table .* the batch "
                                         "evaluation rules_file .*not a built-in table.*cannot "
                                         'be compared'):
        GraphEvaluator(clients[:1], SETTINGS.replace(rules_file=str(tmp_path / 'full_rate.fis')))
    # A file of a built-in table selects that table on the controller.
    fis_io.write_fis(tmp_path / 'odd.fis', fis.ODD_SYMMETRIC_RULES)
    try:
        GraphEvaluator(clients[:1], SETTINGS.replace(rules_file=str(tmp_path / 'odd.fis')))
        assert clients[0].settings().controller.rules is fis.ODD_SYMMETRIC_RULES
    finally:
        GraphEvaluator(clients[:1], SETTINGS)
    assert clients[0].settings().controller.rules is fis.LITERAL_RULES


# 2 cm of error limit, and 4 s so the open-loop particle breaks it (37 mm of reference travel
# by then). A realtime plant that stalls integrates at most 10 periods per tick, so on a loaded
# machine it falls behind the wall-clock reference: 1.004 cm once against a 1 cm limit.
REALTIME_SETTINGS = TuningSettings(duration=4.0, error_limit=2e-2)
# The simulated actuator is a process on a loaded machine: one 54 ms stall of the plant tripped
# the 50 ms feedback watchdog at load 5, and the disarmed actuator then broke the error limit.
# The watchdog has its own tests (test_realtime_loop, test_driver); this one is about the
# evaluator.
STALL_TOLERANT = {'feedback_timeout': 0.5}


@pytest.mark.serial  # realtime timing: run alone (scripts/test.sh)
def test_realtime_aborts_a_bad_particle_and_rolls_the_gains_back(ros_env, ros_node, tmp_path,
                                                                decode_independently):
    processes = launcher.start_graph(tmp_path, 'rig', ros_env, time_mode='realtime',
                                    plant={'leakage_opening': 235e-5},
                                    controller=STALL_TOLERANT)
    try:
        client = GraphClient(ros_node, 'rig')
        client.wait_for_graph(120.0)
        # The realtime nodes on the loopback-UDP profile, answering a client with shared memory.
        for process in processes:
            assert transports_of(process.pid) == ([], ['127.0.0.1']), process
        evaluator = GraphEvaluator([client], REALTIME_SETTINGS, record_dir=tmp_path / 'logs',
                                   record='all')
        assert evaluator.mode == 'realtime'
        initial = client.get_gains()
        fitness = evaluator.evaluate(np.array([GOOD[0], ABORTS]))
        assert fitness[1] == math.inf
        # Wall-clock episodes are not bit-exact, but a tracking particle completes, unless the
        # machine is so overloaded that the 1 kHz loop starves (load 10 on 2 cores: the command
        # restarted from 0 V after each watchdog trip, so the actuator barely moved).
        overloaded = os.getloadavg()[0] > 3 * os.cpu_count()
        assert math.isfinite(fitness[0]) or overloaded, (
            f'the tracking particle did not complete (load average {os.getloadavg()[0]:.1f})')
        # The aborted particle's gains were replaced by the last good set at once.
        assert client.get_gains() == (GOOD[0] if math.isfinite(fitness[0]) else initial)
        # A realtime episode's log is what the loops published: no clock, the states the
        # episode counted in its window.
        log = tmp_path / 'logs' / 'iter0001_particle000_x0-0.mcap'
        counts = BagReader(log).message_counts
        assert decode_independently(log) == counts and '/rig/clock' not in counts
        series = analysis.load_log(log)
        assert series.settings['mode'] == 'realtime'
        assert series.time.size == evaluator.best.episodes[0].steps or not math.isfinite(
            fitness[0])
        if math.isfinite(fitness[0]):
            # The realtime plant and controller measured the loop in the episode.
            episode = evaluator.best.episodes[0]
            assert episode.ending == 'completed'
            for name in ('sample_to_command', 'sample_to_apply', 'arrival_to_apply'):
                summary = episode.latency[name]
                assert summary is not None and summary['samples'] > 0, name
                assert 0.0 < summary['median_s'] <= summary['p99_s'] < 5.0, (name, summary)
            assert series.settings['ending'] == 'completed'
        client.close()
    finally:
        for proc in reversed(processes):
            proc.stop(timeout=5.0)
