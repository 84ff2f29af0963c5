"""Node parameters declared one way: field specs -> ParameterDescriptor, validate, then apply.

Every node parameter is described by a spec (:class:`FieldSpec`, or any object with the same
attributes, such as the plant's ``ParameterSpec``); :func:`declare` turns the specs into
descriptors with the unit in the description, a range and ``read_only``; range ends are exact,
at start and on set (:func:`outside_range`). :class:`SettingsBinding` validates a change in the
on-set-parameters callback (a refused change alters nothing) and applies the validated value in
the post-set callback, the split rclpy's parameter API makes.
rclpy is imported when these are called.
"""
import dataclasses

from ehas_graph.contract import TIME_MODES


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """What a node parameter is and which values it accepts (SI units).

    ``minimum``/``maximum`` give the descriptor's range (an IntegerRange when the default is an
    int, else a FloatingPointRange; None: no range); ``choices`` the allowed strings;
    ``exclusive_minimum`` marks a minimum that is itself not allowed.
    """

    name: str
    description: str
    unit: str = ''
    minimum: object = None
    maximum: object = None
    read_only: bool = False
    choices: tuple = ()
    exclusive_minimum: bool = False


def descriptor(spec, integer=False):
    """ParameterDescriptor of ``spec``: description with the unit, range, read_only, constraints.

    Parameters
    ----------
    spec : FieldSpec or alike
    integer : bool
        The parameter is an integer (its range is an IntegerRange).
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    text = f'{spec.description} ({spec.unit})' if spec.unit else spec.description
    if spec.choices:
        constraints = f'one of {list(spec.choices)}'
    elif spec.exclusive_minimum:
        constraints = f'> {spec.minimum:g}'
    else:
        constraints = ''
    result = ParameterDescriptor(name=spec.name, description=text, read_only=spec.read_only,
                                 additional_constraints=constraints)
    if spec.choices or spec.minimum is None:
        return result
    if integer:
        result.integer_range = [IntegerRange(from_value=int(spec.minimum),
                                             to_value=int(spec.maximum), step=1)]
    else:
        result.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
    return result


def outside_range(name, value, minimum, maximum):
    """Why ``value`` of parameter ``name`` lies outside ``[minimum, maximum]``, or None.

    The ends are exact. rclpy's own range check accepts any value within a relative 1e-6 of an
    end (``Node.PARAM_REL_TOL``), so ``error_gain 1000001.0`` passed a 1e6 maximum: for the gains,
    the output limit, the stroke limits and the timeouts a documented limit is a limit.

    Parameters
    ----------
    name : str
    value : float
    minimum, maximum : float
        The range (the descriptor's ``from_value`` and ``to_value``).

    Returns
    -------
    str or None
        One line naming the parameter, the value and the range.
    """
    if minimum <= value <= maximum:
        return None
    return (f'{name} = {value!r} is not allowed: use a value in [{minimum!r}, {maximum!r}] (the '
            f'ends of the range are exact)')


def declare(node, specs, defaults):
    """Declare one parameter per spec with its default; return ``{name: value}`` as set.

    Parameters
    ----------
    node : rclpy.node.Node
    specs : iterable of FieldSpec or alike
    defaults : mapping
        name -> default value (its type is the parameter's type; a float default makes an int
        given in a parameter file a float).

    Raises
    ------
    rclpy.exceptions.InvalidParameterValueException
        If a value given at start (parameter file, ``-p``) is beyond an end of its range, also
        within rclpy's tolerance (:func:`outside_range`).
    """
    from rclpy.exceptions import InvalidParameterValueException
    values = {}
    for spec in specs:
        default = defaults[spec.name]
        integer = isinstance(default, int) and not isinstance(default, bool)
        node.declare_parameter(spec.name, default, descriptor(spec, integer))
        value = node.get_parameter(spec.name).value
        if (spec.minimum is not None and isinstance(value, (int, float))
                and not isinstance(value, bool)):
            problem = outside_range(spec.name, value, spec.minimum, spec.maximum)
            if problem is not None:
                raise InvalidParameterValueException(spec.name, value, problem)
        values[spec.name] = value
    return values


#: Parameters that change a node's time base, fixed in realtime mode once the node has started.
TIME_BASE_PARAMETERS = ('use_sim_time',)


def declare_time_mode(node, description, error_type):
    """Declare the read-only ``time_mode`` parameter of ``node`` and return its value.

    In realtime mode every parameter of :data:`TIME_BASE_PARAMETERS` is read-only from then on
    (:func:`freeze_time_base`).

    Raises
    ------
    error_type
        If the value is not one of :data:`~ehas_graph.contract.TIME_MODES`.
    """
    spec = FieldSpec('time_mode', description, read_only=True, choices=TIME_MODES)
    time_mode = declare(node, [spec], {'time_mode': TIME_MODES[0]})['time_mode']
    if time_mode not in TIME_MODES:
        raise error_type(f'time_mode = {time_mode!r} is not allowed; use one of '
                         f'{list(TIME_MODES)}')
    if time_mode == 'realtime':
        freeze_time_base(node)
    return time_mode


def freeze_time_base(node):
    """Refuse every later set of :data:`TIME_BASE_PARAMETERS` on ``node``, with the reason.

    rclpy declares ``use_sim_time`` writable on every node. On a realtime node a change would
    switch the clock of its stamps and episode windows under a running cylinder (to a
    ``/clock`` nobody publishes in realtime mode); the value given at start stays.
    """
    from rcl_interfaces.msg import SetParametersResult

    def refuse(parameters):
        names = sorted({p.name for p in parameters} & set(TIME_BASE_PARAMETERS))
        if not names:
            return SetParametersResult(successful=True)
        return SetParametersResult(successful=False, reason=(
            f'{names[0]} is read-only in realtime mode after start: it sets the clock of the '
            f"node's stamps (states, commands, references) and of the episode windows; restart "
            f'the node to change it'))

    node.add_on_set_parameters_callback(refuse)


def use_sim_time(node, value, reason):
    """Set ``use_sim_time`` of a sim-mode ``node`` to ``value`` if it is not, logging ``reason``.

    The plant publishes ``/clock`` and must run on its own clock (False); the controller and the
    load profile stamp and wait on the plant's time (True).
    """
    from rclpy.parameter import Parameter
    if node.get_parameter('use_sim_time').value != value:
        node.get_logger().info(f"sim mode: switching use_sim_time {'on' if value else 'off'} "
                               f'({reason})')
        node.set_parameters([Parameter('use_sim_time', value=value)])


class SettingsBinding:
    """Validate parameter changes in the on-set callback, apply them in the post-set callback.

    Parameters
    ----------
    node : rclpy.node.Node
    names : collection of str
        Parameters this binding owns; changes of other parameters are accepted untouched.
    validate : callable
        ``validate(changes)`` with ``{name: value}`` of the owned parameters being set; returns
        the validated new configuration or raises one of ``errors`` (the change is refused with
        its message and nothing changes).
    apply : callable
        ``apply(configuration, changes)`` after rclpy has stored the new values.
    errors : tuple of type
        Exceptions that mean "refused".
    """

    def __init__(self, node, names, validate, apply, errors):
        self._names = frozenset(names)
        self._validate = validate
        self._apply = apply
        self._errors = tuple(errors)
        self._pending = None
        # The declared floating-point ranges, checked with exact ends (outside_range).
        self._ranges = {}
        for name, described in zip(sorted(self._names), node.describe_parameters(
                sorted(self._names))):
            for limits in described.floating_point_range:
                self._ranges[name] = (limits.from_value, limits.to_value)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def _changes(self, parameters):
        return {p.name: p.value for p in parameters if p.name in self._names}

    def _on_set(self, parameters):
        from rcl_interfaces.msg import SetParametersResult
        changes = self._changes(parameters)
        self._pending = None
        for name, value in changes.items():
            if name in self._ranges and isinstance(value, float):
                problem = outside_range(name, value, *self._ranges[name])
                if problem is not None:
                    return SetParametersResult(successful=False, reason=problem)
        if changes:
            try:
                self._pending = (self._validate(changes), changes)
            except self._errors as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, parameters):
        if self._pending is not None and self._changes(parameters):
            configuration, changes = self._pending
            self._pending = None
            self._apply(configuration, changes)
