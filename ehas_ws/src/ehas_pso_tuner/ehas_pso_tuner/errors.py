"""Exception types of the ehas_pso_tuner package and the checks that raise them.

The checks produce one message format everywhere: ``name=value is not allowed: use ...``.
"""
import math
import numbers


class TunerError(ValueError):
    """A tuner setting, input or file is invalid.

    The message names the setting (or file), the offending value and what is allowed, so a user
    can fix a configuration without reading the code. Subclasses ``ValueError`` so generic
    callers that guard against bad values also catch it.
    """


class GraphError(TunerError):
    """The live ROS graph refused a request, timed out or a node process failed.

    A subclass of :class:`TunerError`, so one ``except TunerError`` covers every failure this
    package reports.
    """


def os_error_reason(error):
    """What an ``OSError`` from creating a file or directory means, in words for a message.

    Parameters
    ----------
    error : OSError

    Returns
    -------
    str
        E.g. ``'it exists and is not a directory'`` or the system's ``strerror``.
    """
    if isinstance(error, FileExistsError):
        return 'it exists and is not a directory'
    if isinstance(error, NotADirectoryError):
        return 'a part of the path is a file, not a directory'
    return error.strerror or str(error)


def check_choice(name, value, allowed):
    """Return ``value`` if it is one of ``allowed``, else raise :class:`TunerError`.

    Parameters
    ----------
    name : str
        Setting name used in the message.
    value : object
        Value to check.
    allowed : sequence of str
        Allowed values.

    Returns
    -------
    str
        ``value`` unchanged.
    """
    if not isinstance(value, str) or value not in allowed:
        raise TunerError(f'{name}={value!r} is not allowed: use one of {list(allowed)}')
    return value


def check_integer(name, value, minimum, maximum=None):
    """Return ``value`` as int if it is an integer in ``[minimum, maximum]``, else raise.

    Parameters
    ----------
    name : str
        Setting name used in the message.
    value : object
        Value to check; ``bool`` is refused (``True`` is not a count).
    minimum : int
        Smallest allowed value.
    maximum : int, optional
        Largest allowed value (None: unbounded).

    Returns
    -------
    int
        The checked value.
    """
    upper = 'inf' if maximum is None else maximum
    if (isinstance(value, bool) or not isinstance(value, numbers.Integral)
            or value < minimum or (maximum is not None and value > maximum)):
        raise TunerError(f'{name}={value!r} is not allowed: use an integer in [{minimum}, {upper}]')
    return int(value)


def check_real(name, value, minimum=None, maximum=None, *, min_inclusive=True,
               max_inclusive=True, unit=''):
    """Return ``value`` as float if it is a finite real number in the range, else raise.

    Parameters
    ----------
    name : str
        Setting name used in the message.
    value : object
        Value to check; ``bool`` and strings are refused.
    minimum, maximum : float, optional
        Range limits (None: unbounded on that side).
    min_inclusive, max_inclusive : bool
        Whether each limit itself is allowed.
    unit : str
        Unit shown in the message (e.g. ``'s'``).

    Returns
    -------
    float
        The checked value.
    """
    low = '(-inf' if minimum is None else ('[' if min_inclusive else '(') + repr(float(minimum))
    high = 'inf)' if maximum is None else repr(float(maximum)) + (']' if max_inclusive else ')')
    message = (f'{name}={value!r} is not allowed: use a finite number in {low}, {high}'
               + (f' {unit}' if unit else ''))
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TunerError(message)
    number = float(value)
    below = minimum is not None and (number < minimum or (not min_inclusive and number == minimum))
    above = maximum is not None and (number > maximum or (not max_inclusive and number == maximum))
    if not math.isfinite(number) or below or above:
        raise TunerError(message)
    return number
