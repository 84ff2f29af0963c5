"""The contract: one QoS table and the episode status schema."""
import pytest

from ehas_graph import contract


def test_status_round_trips_and_refuses_a_wrong_schema():
    fields = dict.fromkeys(contract.STATUS_FIELDS, 0)
    fields.update(status='ready', mode='sim', reason='')
    assert contract.decode_status(contract.encode_status(**fields)) == fields
    with pytest.raises(ValueError, match='use exactly'):
        contract.encode_status(**{**fields, 'extra': 1})
    with pytest.raises(ValueError, match="'paused' is not allowed"):
        contract.encode_status(**{**fields, 'status': 'paused'})
    with pytest.raises(ValueError, match='not a JSON object'):
        contract.decode_status('[1, 2]')


def test_recorded_streams_are_as_deep_as_the_publisher_history():
    # A reliable keep-last writer drops samples its history cannot hold before a lagging reader
    # asked for their repair; the graph client's readers use the same entry.
    assert contract.QOS['recorded'][0] == contract.PUBLISHER_HISTORY
    assert contract.QOS['lookahead_publisher'][0] == contract.PUBLISHER_HISTORY


def test_qos_builds_every_entry_and_names_the_known_ones():
    pytest.importorskip('rclpy')
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    lockstep = contract.qos('lockstep')
    assert lockstep.reliability == ReliabilityPolicy.BEST_EFFORT and lockstep.depth == 10
    status = contract.qos('status')
    assert status.durability == DurabilityPolicy.TRANSIENT_LOCAL
    for name in contract.QOS:
        contract.qos(name)
    with pytest.raises(KeyError, match='known'):
        contract.qos('fast')
