"""ROS domain ids: every id ROS allows, the exported one used, a free one chosen otherwise; the
realtime nodes' transport profile."""
import json
import socket
import sys
import textwrap
import xml.etree.ElementTree as ElementTree

import pytest
import rclpy
from rclpy.context import Context

from ehas_bringup import launcher
from ehas_graph import ros_domain
from ehas_graph.errors import GraphSetupError


def test_every_id_ros_allows_is_accepted_and_others_are_refused():
    for domain_id in (0, 1, 101, 115, 215, 232, '115'):
        assert ros_domain.check_domain_id(domain_id) == int(domain_id)
    for bad in (-1, 233, 1000, 'x', '1.5', True, None):
        with pytest.raises(GraphSetupError, match=r'is not allowed: use an integer in 0\.\.232'):
            ros_domain.check_domain_id(bad)
    assert ros_domain.isolated_ros_env(115, base={})['ROS_DOMAIN_ID'] == '115'


def test_the_exported_id_is_used_and_checked():
    assert ros_domain.isolated_ros_env(base={'ROS_DOMAIN_ID': '115'})['ROS_DOMAIN_ID'] == '115'
    assert ros_domain.isolated_ros_env(7, base={'ROS_DOMAIN_ID': '115'})['ROS_DOMAIN_ID'] == '7'
    with pytest.raises(GraphSetupError, match=r"ROS_DOMAIN_ID='300' is not allowed"):
        ros_domain.isolated_ros_env(base={'ROS_DOMAIN_ID': '300'})
    chosen = int(ros_domain.isolated_ros_env(base={'ROS_DOMAIN_ID': ''})['ROS_DOMAIN_ID'])
    assert chosen in ros_domain.AUTOMATIC_DOMAIN_IDS


def test_a_domain_with_a_bound_port_is_in_use_and_skipped():
    ids = ros_domain.AUTOMATIC_DOMAIN_IDS
    # A domain nobody uses now; a socket on a port of its block marks it as in use, as a DDS
    # participant's would.
    seed = next(k for k, d in enumerate(ids) if not ros_domain.domain_in_use(d))
    domain_id = ids[seed]
    assert ros_domain.pick_domain_id(seed) == domain_id
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(('127.0.0.1', 7400 + 250 * domain_id + 11))
        assert ros_domain.domain_in_use(domain_id)
        picked = ros_domain.pick_domain_id(seed)
        assert picked != domain_id and picked in ids and not ros_domain.domain_in_use(picked)


def test_a_reserved_domain_is_in_use_and_never_given_twice():
    ids = ros_domain.AUTOMATIC_DOMAIN_IDS
    seed = next(k for k, d in enumerate(ids) if not ros_domain.domain_in_use(d))
    first, first_socket = ros_domain.reserve_domain_id(seed)
    try:
        assert first == ids[seed] and ros_domain.domain_in_use(first)
        # A second run starting at the same id (same seed) is moved on, not given it again.
        second, second_socket = ros_domain.reserve_domain_id(seed)
        second_socket.close()
        assert second != first and second in ids
    finally:
        first_socket.close()
    assert not ros_domain.domain_in_use(first)


def test_every_automatic_domain_can_be_reserved_on_a_valid_port():
    # Domain 232's block passes 65535: its reservation port must still be a port.
    for domain_id in ros_domain.AUTOMATIC_DOMAIN_IDS:
        port = ros_domain._reservation_port(domain_id)
        assert 7400 + 250 * domain_id <= port <= 65535 and port % 2 == 1, (domain_id, port)
    last = len(ros_domain.AUTOMATIC_DOMAIN_IDS) - 1
    if not ros_domain.domain_in_use(ros_domain.AUTOMATIC_DOMAIN_IDS[last]):
        domain_id, reservation = ros_domain.reserve_domain_id(last)
        reservation.close()
        assert domain_id == ros_domain.MAX_DOMAIN_ID


def test_realtime_nodes_get_the_loopback_udp_profile_unless_the_user_chose_a_transport():
    env = ros_domain.isolated_ros_env(115, base={})
    assert ros_domain.realtime_transport(env) == {
        'FASTRTPS_DEFAULT_PROFILES_FILE': str(ros_domain.REALTIME_TRANSPORT_PROFILE),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    assert ros_domain.realtime_transport(dict(env, RMW_IMPLEMENTATION='rmw_fastrtps_cpp'))
    # The user's own profile is kept; with another RMW, SUBNET would open discovery.
    for name in ros_domain.PROFILE_VARIABLES:
        assert ros_domain.realtime_transport(dict(env, **{name: '/etc/rig.xml'})) == {}
    assert ros_domain.realtime_transport(dict(env, RMW_IMPLEMENTATION='rmw_cyclonedds_cpp')) == {}
    # A graph that other hosts must reach keeps its range (and shared memory).
    for other in ('SUBNET', 'SYSTEM_DEFAULT', 'OFF', ''):
        assert ros_domain.realtime_transport(
            dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE=other)) == {}


def test_the_realtime_profile_is_udp_on_loopback_only():
    namespace = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ElementTree.parse(ros_domain.REALTIME_TRANSPORT_PROFILE).getroot()
    descriptors = root.findall('.//dds:transport_descriptor', namespace)
    assert [d.findtext('dds:type', namespaces=namespace) for d in descriptors] == ['UDPv4']
    assert [a.text for a in root.iterfind('.//dds:interfaceWhiteList/dds:address', namespace)] \
        == ['127.0.0.1']
    participant = root.find('.//dds:participant', namespace)
    assert participant.get('is_default_profile') == 'true'
    rtps = participant.find('dds:rtps', namespace)
    assert rtps.findtext('dds:useBuiltinTransports', namespaces=namespace) == 'false'
    for locators in ('metatrafficUnicastLocatorList', 'initialPeersList'):
        addresses = rtps.findall(f'dds:builtin/dds:{locators}//dds:address', namespace)
        assert [a.text for a in addresses] == ['127.0.0.1'], locators
    assert rtps.find('dds:builtin/dds:metatrafficMulticastLocatorList', namespace) is None


# Publishes (argument "pub", until stopped) or receives (argument "sub": until 20 messages came
# or 20 s passed, then prints the count and the process's transports).
PEER = textwrap.dedent('''
    import json, os, sys, time
    import rclpy
    from std_msgs.msg import Float64
    from ehas_graph.testing import transports_of
    rclpy.init()
    node = rclpy.create_node('peer_' + sys.argv[1])
    received = []
    if sys.argv[1] == 'pub':
        publisher = node.create_publisher(Float64, 'probe', 10)
        while True:
            publisher.publish(Float64(data=1.0))
            rclpy.spin_once(node, timeout_sec=0.05)
    node.create_subscription(Float64, 'probe', lambda message: received.append(1), 10)
    end = time.monotonic() + 20.0
    while len(received) < 20 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps([len(received), *transports_of(os.getpid())]), flush=True)
''')


def test_realtime_nodes_meet_when_other_participants_hold_the_low_indices(ros_env, processes,
                                                                         tmp_path):
    # Six participants take indices 0..5 first: with Fast DDS's default initial-peer range (4)
    # two realtime nodes after them never discovered each other.
    holders = []
    try:
        for index in range(6):
            context = Context()
            rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
            holders.append((context, rclpy.create_node(f'holder_{index}', context=context)))
        env = dict(ros_env, **ros_domain.realtime_transport(ros_env))
        script = tmp_path / 'peer.py'
        script.write_text(PEER)
        peers = [launcher.start_process([sys.executable, str(script), role],
                                        tmp_path / f'{role}.log', env=env, description=role)
                 for role in ('pub', 'sub')]
        processes.extend(peers)
        assert peers[1].popen.wait(60) == 0, peers[1].read_log()
        peers[0].stop()
    finally:
        for context, node in holders:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
    received, segments, addresses = json.loads(peers[1].read_log().strip().splitlines()[-1])
    assert received == 20 and segments == [] and addresses == ['127.0.0.1'], peers[1].read_log()
