"""Exception type of the scenario package."""


class ScenarioError(ValueError):
    """A scenario setting or a scenario file is invalid.

    The message names the setting (or the file, row and column), the offending value and what is
    allowed, so a user can fix the input without reading the code.
    """
