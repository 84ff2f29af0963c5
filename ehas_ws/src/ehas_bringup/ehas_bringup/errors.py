"""Exception type of the bringup package."""
from ehas_pso_tuner.errors import GraphError


class BringupError(GraphError):
    """A graph that cannot be started or stopped as asked; the message names the setting or
    process and what is allowed.

    A :class:`~ehas_pso_tuner.errors.GraphError`, so callers that drive a graph through the
    tuner's client and start it with the launcher handle both failures in one place.
    """
