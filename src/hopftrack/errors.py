"""The one exception type the CLI (and the benches) turn into a one-line message and exit code 2."""


class UsageError(ValueError):
    """Bad input: an unknown name, a value out of range, a missing or corrupt file."""
