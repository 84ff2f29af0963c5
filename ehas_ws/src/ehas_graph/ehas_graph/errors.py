"""Exception type of the graph contract and runtime."""


class GraphSetupError(ValueError):
    """A graph setting (domain id, discovery range, parameter file) that cannot be used; the
    message names the setting, the offending value and what is allowed."""
