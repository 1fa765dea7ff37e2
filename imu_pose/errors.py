"""The one error type a user sees when a recording cannot be read."""

from pathlib import Path


class MotionFileError(ValueError):
    """A recording is malformed, truncated or not what its format says.

    ``str(error)`` is a single line naming the file and, where known, the line: the command line
    prints it as is instead of a traceback.
    """

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")
