"""The exception types the CLI (and the benches) turn into one line: UsageError exit 2,
EnvironmentFailure exit 1."""


class UsageError(ValueError):
    """Bad input: an unknown name, a value out of range, a missing or corrupt file."""


class EnvironmentFailure(Exception):
    """The machine, not the input: a full disk, a broken OpenGL backend, no memory, a closed stdout."""
