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


def _probe_node(ros_env, name, overrides=()):
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = rclpy.create_node(name, context=context, start_parameter_services=False,
                             parameter_overrides=[Parameter(k, value=v) for k, v in overrides])
    return rclpy, context, node


def test_range_ends_are_exact_at_start_and_on_set(ros_env):
    # rclpy accepts values within a relative 1e-6 of an end: 1000001.0 passed a 1e6 maximum.
    pytest.importorskip('rclpy')
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.parameter import Parameter
    from ehas_graph.parameters import SettingsBinding, declare
    spec = FieldSpec('error_gain', 'KI', '1/m', -10.0, 1e6)
    rclpy, context, node = _probe_node(ros_env, 'exact_probe')
    try:
        declare(node, [spec], {'error_gain': 2000.0})
        SettingsBinding(node, ['error_gain'], lambda changes: changes, lambda *args: None,
                        (SettingsError,))
        for value in (1000001.0, -10.00001):
            result, = node.set_parameters([Parameter('error_gain', value=value)])
            assert not result.successful and result.reason == (
                f'error_gain = {value!r} is not allowed: use a value in [-10.0, 1000000.0] (the '
                'ends of the range are exact)')
        assert node.get_parameter('error_gain').value == 2000.0
        for value in (1e6, -10.0):
            assert node.set_parameters([Parameter('error_gain', value=value)])[0].successful
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    rclpy, context, node = _probe_node(ros_env, 'exact_start_probe',
                                       [('error_gain', 1000001.0)])
    try:
        with pytest.raises(InvalidParameterValueException, match='use a value in'):
            declare(node, [spec], {'error_gain': 2000.0})
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('time_mode', ['sim', 'realtime'])
def test_use_sim_time_is_read_only_in_realtime_mode(ros_env, time_mode):
    pytest.importorskip('rclpy')
    from rclpy.parameter import Parameter
    from ehas_graph.parameters import declare_time_mode
    rclpy, context, node = _probe_node(ros_env, 'time_base_probe', [('time_mode', time_mode)])
    try:
        assert declare_time_mode(node, 'mode', SettingsError) == time_mode
        result, = node.set_parameters([Parameter('use_sim_time', value=True)])
        if time_mode == 'sim':
            # A sim node switches its own setting at start (ehas_graph.parameters.use_sim_time).
            assert result.successful
        else:
            assert not result.successful
            assert result.reason.startswith('use_sim_time is read-only in realtime mode after '
                                            "start: it sets the clock of the node's stamps")
            assert node.get_parameter('use_sim_time').value is False
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
