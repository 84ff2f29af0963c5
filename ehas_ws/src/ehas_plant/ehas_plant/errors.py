"""Exception type of the ehas_plant package and its one number check."""
import math
import numbers


class PlantError(ValueError):
    """Invalid plant setting or input.

    The message names the setting, its value and what is allowed.
    """


def check_number(name, value, unit, integer=False):
    """``value`` as float (int if ``integer``) if it is a finite number, else raise PlantError.

    ``bool`` is refused (it is an int to Python, never a number to a user); numpy scalars are
    numbers.
    """
    kinds = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value):
        kind = 'an integer' if integer else 'a finite number'
        raise PlantError(f'{name} = {value!r} is not allowed; use {kind}'
                         + (f' ({unit})' if unit else ''))
    return int(value) if integer else float(value)
