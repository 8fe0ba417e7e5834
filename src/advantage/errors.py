"""The two kinds of error a user sees as one line instead of a traceback."""


class UsageError(Exception):
    """Bad input from the user: the message names the problem and the fix (exit status 2)."""


class TrainingError(Exception):
    """Training cannot go on (e.g. a NaN loss); the last good checkpoint is kept (exit status 1)."""


class ResumeWarning(UserWarning):
    """A run resumes, but will not continue exactly as it would have uninterrupted."""
