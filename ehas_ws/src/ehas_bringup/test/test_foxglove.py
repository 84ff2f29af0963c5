"""Foxglove opens every kind of log the project writes, and the shipped layout's plots resolve.

``ehas_log/foxglove/check_mcap.mjs`` reads each log with Foxglove's own reader stack (``@mcap/core``'s
indexed or stream reader, ``@mcap/support``'s decompression, ``@foxglove/rosmsg`` for the schema,
``@foxglove/rosmsg2-serialization`` for the CDR) and writes out every decoded message; each must
equal what our reader decodes with rclpy. The pinned packages are installed once with ``npm ci``
into ``ehas/foxglove-<hash of package-lock.json>`` under ``$XDG_CACHE_HOME`` or ``~/.cache``;
without node, npm or registry access the tests skip and say why (docs/logging.md, "Opening logs
in Foxglove").
"""
import hashlib
import json
import math
import numbers
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import Log, Parameter, ParameterEvent, ParameterType, ParameterValue
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ehas_log.bag import BagReader, BagWriter, msgdefs, repair
from ehas_log.bag.episode_log import write_episode_result

FOXGLOVE = Path(__file__).resolve().parents[2] / 'ehas_log' / 'foxglove'
LAYOUT = FOXGLOVE / 'ehas_layout.json'
#: Seconds npm may take to install the pinned packages (5 s here with an empty npm cache).
NPM_TIMEOUT = 300
CHECK_TIMEOUT = 120
#: Every plotted series of the layout, with the joint its array index must hold in every message
#: (sensor_msgs/JointState carries parallel name and value arrays; a Foxglove path can only
#: index them). None: not a joint array.
SERIES = {
    '/scenario/reference.position[0]': 'piston',
    '/actuator/state.position[0]': 'piston',
    '/actuator/valve_command.effort[0]': 'servo_valve',
    '/actuator/diagnostics.position[0]': 'chamber1_pressure',
    '/actuator/diagnostics.position[1]': 'chamber2_pressure',
    '/scenario/load.wrench.force.x': None,
}
_SERIES_PATH = re.compile(r'(/[^.\[]+)((?:\.[A-Za-z_]\w*|\[\d+\])+)')
_PATH_STEP = re.compile(r'\.([A-Za-z_]\w*)|\[(\d+)\]')
_NON_FINITE = {math.inf: 'Infinity', -math.inf: '-Infinity'}
_MAX_SAFE_INTEGER = 2 ** 53 - 1


def _npm_install(cache):
    """Install the pinned packages into ``cache`` (atomically); return None or why not."""
    npm = shutil.which('npm')
    if npm is None:
        return 'npm is not installed'
    cache.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f'{cache.name}.', dir=cache.parent))
    try:
        for name in ('package.json', 'package-lock.json'):
            shutil.copy(FOXGLOVE / name, staging / name)
        try:
            result = subprocess.run(
                [npm, 'ci', '--no-audit', '--no-fund', '--ignore-scripts'], cwd=staging,
                capture_output=True, text=True, timeout=NPM_TIMEOUT,
                env={**os.environ, 'npm_config_update_notifier': 'false'})
        except subprocess.TimeoutExpired:
            return f'npm ci did not finish within {NPM_TIMEOUT} s (no registry access?)'
        if result.returncode != 0:
            # The first line that says what happened, not one of the code/errno/syscall lines.
            errors = [line.removeprefix('npm error').strip()
                      for line in result.stderr.splitlines() if line.startswith('npm error')]
            reason = next((text for text in errors
                           if not re.fullmatch(r'(code|errno|syscall) \S+', text)),
                          result.stderr.strip()[-300:] or '(no output)')
            return f'npm ci failed (no registry access?): {reason}'
        try:
            staging.rename(cache)
        except OSError:
            pass  # another test run installed the same lock file meanwhile: use that one
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return None


@pytest.fixture(scope='module')
def foxglove(tmp_path_factory):
    """Callable ``check(*paths)``: ``(exit code, summary, messages)`` of check_mcap.mjs.

    ``messages`` maps ``(file, topic)`` to the decoded messages in reading order.
    """
    node = shutil.which('node')
    if node is None:
        pytest.skip('node is not installed: the Foxglove reader check needs Node.js >= 20')
    lock = (FOXGLOVE / 'package-lock.json').read_bytes()
    root = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache') / 'ehas'
    cache = root / f'foxglove-{hashlib.sha256(lock).hexdigest()[:16]}'
    if not cache.is_dir():
        problem = _npm_install(cache)
        if problem is not None:
            pytest.skip(f'Foxglove packages not installed: {problem}')
    # Node resolves the packages from the script's directory; the script is this checkout's.
    work = tmp_path_factory.mktemp('foxglove')
    shutil.copy(FOXGLOVE / 'check_mcap.mjs', work / 'check_mcap.mjs')
    (work / 'node_modules').symlink_to(cache / 'node_modules')

    def check(*paths):
        dump = work / 'messages.jsonl'
        result = subprocess.run(
            [node, str(work / 'check_mcap.mjs'), '--messages', str(dump),
             *(str(path) for path in paths)], capture_output=True, text=True,
            timeout=CHECK_TIMEOUT)
        assert result.returncode in (0, 1), result.stderr
        messages = {}
        with open(dump, encoding='utf-8') as stream:
            for line in stream:
                record = json.loads(line)
                messages.setdefault((record['file'], record['topic']), []).append(record)
        return result.returncode, json.loads(result.stdout), messages
    return check


def _plain(value, field_type=''):
    """A value decoded by rclpy as check_mcap.mjs prints Foxglove's (see its ``plain``)."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {name: _plain(getattr(value, name), kind)
                for name, kind in value.get_fields_and_field_types().items()}
    if field_type == 'octet':
        return value[0]  # rclpy gives a byte field as a bytes object of length 1
    if isinstance(value, (str, bool)):
        return value
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    # float and int first: the numbers ABCs are slow, and only numpy's scalars need them.
    if isinstance(value, float) or (isinstance(value, numbers.Real)
                                    and not isinstance(value, numbers.Integral)):
        value = float(value)
        return 'NaN' if math.isnan(value) else _NON_FINITE.get(value, value)
    if isinstance(value, (int, numbers.Integral)):
        return int(value) if abs(value) <= _MAX_SAFE_INTEGER else str(value)
    element = re.sub(r'^sequence<(.*?)(, \d+)?>$|\[\d*\]$', r'\1', field_type)
    return [_plain(item, element) for item in value]


def _as_floats(value):
    if isinstance(value, dict):
        return {name: _as_floats(item) for name, item in value.items()}
    if isinstance(value, list):
        return [_as_floats(item) for item in value]
    return float(value) if isinstance(value, int) and not isinstance(value, bool) else value


def _by_time(records):
    """The messages of ``(log time, publish time, sequence, message)`` records per times and
    sequence; messages sharing them in one order (JSON gives 0.0 as 0: by their text with
    every number a float)."""
    groups = {}
    for log, publish, sequence, message in records:
        groups.setdefault((int(log), int(publish), sequence), []).append(message)
    return {key: found if len(found) == 1 else sorted(
                found, key=lambda message: json.dumps(_as_floats(message), sort_keys=True))
            for key, found in groups.items()}


def _assert_same_messages(path, summary, messages, recover=False):
    """Every message Foxglove decoded from ``path`` equals our reader's, times and sequence too."""
    ours = {}
    for message in BagReader(path, recover=recover).messages(decoder='rclpy'):
        ours.setdefault(message.topic, []).append((
            message.log_time_ns, message.publish_time_ns, message.sequence,
            _plain(message.message)))
    assert {topic: entry['count'] for topic, entry in summary['topics'].items()
            if entry['count']} == {topic: len(found) for topic, found in ours.items()}, path
    for topic, found in ours.items():
        theirs = [(m['log_time'], m['publish_time'], m['sequence'], m['message'])
                  for m in messages[(str(path), topic)]]
        # == on the decoded values: 0 == 0.0, so the JSON text's number forms do not matter.
        assert _by_time(theirs) == _by_time(found), (path, topic)


def _leaves(tree):
    if isinstance(tree, str):
        return [tree]
    assert tree['direction'] in ('row', 'column'), tree
    return _leaves(tree['first']) + _leaves(tree['second'])


def _layout_series():
    """The layout's plotted series; checks the structure Foxglove imports on the way."""
    layout = json.loads(LAYOUT.read_text())
    panels = _leaves(layout['layout'])
    assert sorted(panels) == sorted(layout['configById'])
    series = []
    for panel in panels:
        config = layout['configById'][panel]
        assert panel.split('!')[0] == 'Plot' and config['xAxisVal'] == 'timestamp', panel
        for path in config['paths']:
            assert path['enabled'] and path['timestampMethod'] == 'receiveTime', path
            series.append(path['value'])
    assert sorted(series) == sorted(SERIES)
    return series


def _resolve(message, field_path):
    for name, index in _PATH_STEP.findall(field_path):
        message = message[name] if name else message[int(index)]
    return message


def _assert_layout_resolves(file, summary, messages, topics_needed):
    """Every series of the layout on a topic of the log resolves to a number in each message."""
    found = set()
    for series in _layout_series():
        topic, field_path = _SERIES_PATH.fullmatch(series).groups()
        if topic not in summary['topics']:
            continue
        found.add(topic)
        joint = SERIES[series]
        array_index = _PATH_STEP.findall(field_path)[-1][1]
        for record in messages[(str(file), topic)]:
            value = _resolve(record['message'], field_path)
            assert isinstance(value, (int, float)) or value in ('NaN', 'Infinity', '-Infinity'), \
                (file, series, value)
            if joint is not None:
                assert record['message']['name'][int(array_index)] == joint, (file, series)
    assert found >= set(topics_needed), (file, sorted(found))


def _stamp(k):
    return Time(sec=1_700_000_000 + k, nanosec=999_999_999 - k)


def _write_every_type(directory):
    """A bag directory (BagWriter from message objects) with every message type the graphs
    publish and the recorder picks up with -a, with the values a JSON round trip could spoil:
    non-finite floats, non-ASCII text, bytes, int64 beyond 2**53, empty arrays."""
    with BagWriter(directory, {'seed': 5, 'label': 'every type'}, compression='zstd',
                   chunk_size=1024, directory=True) as bag:
        topics = {
            '/actuator/state': 'sensor_msgs/msg/JointState',
            '/scenario/load': 'geometry_msgs/msg/WrenchStamped',
            '/clock': 'rosgraph_msgs/msg/Clock',
            '/episode/status': 'std_msgs/msg/String',
            '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
            '/rosout': 'rcl_interfaces/msg/Log',
            '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
        }
        for topic, type_name in topics.items():
            bag.add_topic(topic, type_name, QoSProfile(depth=10))
        for k in range(60):
            state = JointState(name=['piston'], position=[1e-3 * k], velocity=[float('nan')],
                               effort=[float('inf') if k % 2 else -float('inf')])
            state.header.stamp = _stamp(k)
            wrench = WrenchStamped()
            wrench.header.stamp = _stamp(k)
            wrench.header.frame_id = 'piston'
            wrench.wrench.force.x = -250.5 * k
            status = DiagnosticStatus(level=DiagnosticStatus.WARN, name='/fuzzy_controller',
                                      message='Ünterbrechung', hardware_id='valve',
                                      values=[KeyValue(key='missed_periods', value=str(k))])
            value = ParameterValue(type=ParameterType.PARAMETER_BYTE_ARRAY,
                                   byte_array_value=[bytes([k]), b'\xff'],
                                   integer_array_value=[2 ** 62 + k, -k])
            messages = {
                '/actuator/state': state,
                '/scenario/load': wrench,
                '/clock': Clock(clock=_stamp(k)),
                '/episode/status': String(data=json.dumps({'episode': k, 'reason': 'ö'},
                                                          ensure_ascii=False)),
                '/diagnostics': DiagnosticArray(status=[status] * (k % 3)),
                '/rosout': Log(stamp=_stamp(k), level=Log.INFO, name='plant', msg=f'step {k}',
                               file='plant_node.py', function='tick', line=k),
                '/parameter_events': ParameterEvent(
                    stamp=_stamp(k), node='/plant',
                    changed_parameters=[Parameter(name='leakage_opening', value=value)]),
            }
            for topic, message in messages.items():
                bag.write(topic, message, 2_000_000_000 + 1_000_000 * k,
                          publish_time_ns=1_999_000_000 + 1_000_000 * k, sequence=k)
    return Path(bag.path)


@pytest.fixture(scope='module')
def episode_result():
    from ehas_load_profile.scenario import ExcavatorScenario
    from ehas_plant.parameters import PlantParameters
    from ehas_pso_tuner import episode
    result = episode.run_episode(PlantParameters(), episode.DEFAULT_GAINS, ExcavatorScenario(),
                                 0.5)
    assert result.status == 'ok' and result.steps == 500
    return result


def test_every_ros_free_log_decodes_in_foxglove_as_in_our_reader(foxglove, episode_result,
                                                                  tmp_path):
    episodes = {}
    for compression in ('zstd', 'lz4', 'none'):
        episodes[compression] = tmp_path / f'episode_{compression}.mcap'
        write_episode_result(episodes[compression], episode_result, {'label': compression},
                             compression=compression, chunk_size=16384)
    every_type = _write_every_type(tmp_path / 'every_type')
    # What a recorder killed with SIGKILL leaves (no summary, no footer), and its repair.
    killed = tmp_path / 'killed.mcap'
    data = episodes['zstd'].read_bytes()
    killed.write_bytes(data[:len(data) * 2 // 3])
    repaired = tmp_path / 'repaired.mcap'
    repair.repair(killed, repaired)
    logs = [*episodes.values(), every_type, killed, repaired]

    code, summary, messages = foxglove(*logs)
    assert code == 0 and summary['failures'] == 0, summary
    files = {Path(entry['file']): entry for entry in summary['files']}
    for compression, path in episodes.items():
        entry = files[path]
        # MCAP names an uncompressed chunk's compression ''.
        assert entry['reader'] == 'indexed' and entry['compression'] == [
            '' if compression == 'none' else compression]
        assert entry['profile'] == 'ros2'
        _assert_same_messages(path, entry, messages)
        _assert_layout_resolves(path, entry, messages, {
            '/scenario/reference', '/actuator/state', '/actuator/valve_command',
            '/actuator/diagnostics', '/scenario/load'})
        first = entry['topics']
        assert first['/actuator/state']['first']['position'] == [episode_result.position[0]]
        assert first['/actuator/valve_command']['first']['effort'] == [
            episode_result.command[0]]
        assert first['/scenario/load']['first']['wrench']['force']['x'] == \
            episode_result.load[0]
        assert first['/actuator/diagnostics']['first']['position'][:2] == [
            episode_result.chamber1_pressure[0], episode_result.chamber2_pressure[0]]
    entry = files[every_type]
    assert entry['reader'] == 'indexed' and len(entry['topics']) == 7
    _assert_same_messages(every_type, entry, messages)
    state = entry['topics']['/actuator/state']['first']
    assert state['velocity'] == ['NaN'] and state['effort'] == ['-Infinity']
    assert state['header']['stamp'] == {'sec': 1_700_000_000, 'nanosec': 999_999_999}
    # The stream reader gets the complete chunks of the cut file, as our reader's recovery.
    entry = files[killed]
    assert entry['reader'] == 'stream' and not entry['footer'] and entry['messages'] > 0
    _assert_same_messages(killed, entry, messages, recover=True)
    entry = files[repaired]
    assert entry['reader'] == 'indexed' and entry['messages'] == files[killed]['messages']
    _assert_same_messages(repaired, entry, messages)
    # Serialised here, cut to the exact CDR length: nothing is left after any message.
    for entry in summary['files']:
        for topic, found in entry['topics'].items():
            assert found['trailing_bytes'] == {'messages': 0, 'max': 0}, (entry['file'], topic)


def test_the_check_fails_on_a_message_its_schema_does_not_describe(foxglove, tmp_path):
    wrong = tmp_path / 'wrong_schema.mcap'
    with BagWriter(wrong) as bag:
        # A std_msgs/String 'ab' under the JointState schema: the stamp's seconds take the
        # string's length, and its nanoseconds run past the end of the data.
        bag.add_recorded_topic(
            '/actuator/state', 'sensor_msgs/msg/JointState', 'ros2msg',
            msgdefs.message_definition('sensor_msgs/msg/JointState').encode(), 'cdr', {})
        bag.write('/actuator/state', b'\x00\x01\x00\x00\x03\x00\x00\x00ab\x00', 1)
    text = tmp_path / 'notes.mcap'
    text.write_text('not a log')
    code, summary, messages = foxglove(wrong, text)
    assert code == 1 and summary['failures'] == 2, summary
    failures = [entry['failures'] for entry in summary['files']]
    assert len(failures[0]) == 1 and failures[0][0].startswith(
        '/actuator/state: message 1 (log time 1) does not decode: '), failures
    assert len(failures[1]) == 1 and 'MCAP magic' in failures[1][0], failures
    assert summary['files'][0]['topics']['/actuator/state']['count'] == 1 and not messages


@pytest.mark.serial  # the recorder must match the plant's volatile writers: not beside other graphs
def test_a_live_recording_and_the_graph_clients_episode_log_decode_in_foxglove(
        foxglove, tmp_path, ros_env, ros_node, processes, warm_up_until_recorded):
    # The real producers: scripts/record -a beside a sim graph, and the GraphClient's own log of
    # the episode (GraphEpisode.write_log), both holding the bytes DDS delivered.
    from ehas_bringup import launcher
    from ehas_pso_tuner.graph.client import GraphClient

    recording = tmp_path / 'recording'
    episode_log = tmp_path / 'episode.mcap'
    recorder = launcher.start_process(
        [sys.executable, '-m', 'ehas_log.bag.record', '-a', '-o', str(recording),
         '--discovery-interval', '0.1'], tmp_path / 'record.log', env=ros_env,
        description='recorder')
    processes.append(recorder)
    processes += launcher.start_graph(tmp_path / 'graph', '', ros_env)
    client = GraphClient(ros_node, '', timeout=20.0)
    try:
        client.wait_for_graph(timeout=60.0)
        for topic in ('state', 'valve_command', 'reference', 'load', 'diagnostics'):
            launcher.wait_until(lambda: f'{topic} [' in recorder.read_log(), 30,
                                f'the recorder to subscribe to {topic}', processes=[recorder])
        # A volatile sample sent before the recorder matched is not recorded
        # (docs/logging.md); the warm-up makes sure the measured episode is.
        warm_up_until_recorded(client, recording, '/actuator/state', recorder)
        episode = client.run_episode(1.0)
        assert episode.status == 'completed'
        episode.write_log(episode_log, {'label': 'foxglove'})
    finally:
        client.close()
    recorder.send_signal(signal.SIGINT)
    assert recorder.popen.wait(30) == 0, recorder.read_log()

    recorded = BagReader(recording).path
    code, summary, messages = foxglove(recorded, episode_log)
    assert code == 0 and summary['failures'] == 0, summary
    contract = {'/scenario/reference', '/actuator/state', '/actuator/valve_command',
                '/actuator/diagnostics', '/scenario/load'}
    for entry, path in zip(summary['files'], (recorded, episode_log)):
        assert entry['reader'] == 'indexed' and entry['compression'] == ['zstd']
        _assert_same_messages(path, entry, messages)
        _assert_layout_resolves(path, entry, messages, contract)
        assert entry['topics']['/actuator/state']['count'] >= 1000
        # DDS pads some payloads (the status JSON strings) to 4 bytes; CDR readers skip that.
        assert all(found['trailing_bytes']['max'] <= 3 for found in entry['topics'].values())
    assert {'/rosout', '/parameter_events', '/episode/status', '/clock'} <= set(
        summary['files'][0]['topics'])
    first = summary['files'][1]['topics']['/actuator/state']['first']
    assert first['position'] == [episode.position[0]]
    assert first['header']['stamp'] == {'sec': 0, 'nanosec': 200_000_000}
