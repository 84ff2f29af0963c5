"""Parameters declared from field specs, validated on set, applied after set."""
import pytest

from ehas_graph.parameters import FieldSpec


class SettingsError(ValueError):
    pass


def test_descriptor_has_unit_range_read_only_and_choices():
    pytest.importorskip('rclpy')
    from ehas_graph.parameters import descriptor
    ranged = descriptor(FieldSpec('period', 'control period', 's', 1e-5, 1.0, read_only=True))
    assert ranged.description == 'control period (s)' and ranged.read_only
    assert (ranged.floating_point_range[0].from_value, ranged.floating_point_range[0].to_value) \
        == (1e-5, 1.0)
    counted = descriptor(FieldSpec('n', 'substeps', '', 1, 1000), integer=True)
    assert (counted.integer_range[0].from_value, counted.integer_range[0].to_value) == (1, 1000)
    chosen = descriptor(FieldSpec('mode', 'mode', choices=('a', 'b')))
    assert chosen.additional_constraints == "one of ['a', 'b']"
    assert not chosen.floating_point_range and not chosen.integer_range


def test_binding_refuses_before_and_applies_after_the_set(ros_env):
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from ehas_graph.parameters import SettingsBinding, declare
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('binding_probe', context=context, start_parameter_services=False)
    try:
        values = declare(node, [FieldSpec('gain', 'a gain', '1/m', 0.0, 10.0)], {'gain': 1.0})
        applied = []

        def validate(changes):
            if changes['gain'] == 3.0:
                raise SettingsError('gain = 3.0 is not allowed')
            return changes['gain'] * 2

        SettingsBinding(node, ['gain'], validate, lambda value, changes: applied.append(value),
                        (SettingsError,))
        assert values == {'gain': 1.0}
        result, = node.set_parameters([Parameter('gain', value=3.0)])
        assert not result.successful and 'not allowed' in result.reason
        assert node.get_parameter('gain').value == 1.0 and applied == []
        assert node.set_parameters([Parameter('gain', value=4.0)])[0].successful
        assert applied == [8.0]
        assert not node.set_parameters([Parameter('gain', value=11.0)])[0].successful
        assert applied == [8.0]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
