"""Command-line tools for machines without the ros2 CLI: ``param`` and ``topic_echo``."""


class ToolError(RuntimeError):
    """A request a tool could not complete; ``exit_code`` is the process exit status to use.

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
