"""ROS domain ids: every id ROS allows, the exported one used, a free one chosen otherwise."""
import socket

import pytest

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
