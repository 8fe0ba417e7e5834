"""The kinds of error a user sees as one line instead of a traceback."""


class UsageError(Exception):
    """Bad input from the user: the message names the problem and the fix (exit status 2)."""


class CheckpointError(UsageError):
    """A checkpoint that cannot be trusted or read: damaged, foreign, or not what its run needs."""


class TrainingError(Exception):
    """Training cannot go on (e.g. a NaN loss); the last good checkpoint is kept (exit status 1)."""


class ResumeWarning(UserWarning):
    """A run resumes, but will not continue exactly as it would have uninterrupted."""


def one_line(exc: BaseException | str, limit: int = 300) -> str:
    """An exception's message on one line (whitespace collapsed), cut to ``limit`` characters."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."
