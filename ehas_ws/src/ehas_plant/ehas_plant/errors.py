"""Exception type of the ehas_plant package."""


class PlantError(ValueError):
    """Invalid plant setting or input.

    The message names the setting, its value and what is allowed.
    """
