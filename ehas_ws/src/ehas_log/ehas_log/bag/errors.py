"""Exception types of the MCAP tools (writer, reader, recorder, player, plots)."""
from ehas_log.errors import LogError


class BagError(LogError):
    """Any problem with an MCAP log: bad settings, a damaged file, a missing topic or type.

    The message always names the file or setting, the offending value and what is allowed.
    """


class BagFormatError(BagError):
    """The file is not MCAP, or not the ros2 profile with cdr messages the tools expect."""


class BagDamagedError(BagError):
    """The file is truncated or corrupted; ``recoverable_messages`` can still be read.

    Parameters
    ----------
    message : str
        Description naming the file, the damaged point and how to recover.
    recoverable_messages : int
        Messages that ``BagReader(path, recover=True)`` yields.
    """

    def __init__(self, message, recoverable_messages):
        super().__init__(message)
        self.recoverable_messages = recoverable_messages


class BagTopicError(BagError):
    """A requested topic is not in the file (or not on the graph)."""


class BagSchemaError(BagError):
    """A message type cannot be resolved: no installed definition, or an undecodable schema."""
