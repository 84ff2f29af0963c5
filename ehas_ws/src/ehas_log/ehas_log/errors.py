"""Exception types of the log package: every failure of its readers, writers and tools."""


class LogError(ValueError):
    """Base of every error the log tools raise; the message names the file or setting, the
    offending value and what is allowed, so one ``except LogError`` reports any of them."""


class ToolError(LogError):
    """A request a command-line tool could not complete; ``exit_code`` is the exit status to use.

    Parameters
    ----------
    message : str
        What went wrong and what to do about it.
    exit_code : int
        Exit status (each tool documents its codes).
    """

    def __init__(self, message, exit_code):
        super().__init__(message)
        self.exit_code = exit_code
