"""The one exception type the CLI turns into a one-line message and exit code 2."""


class UsageError(ValueError):
    """Bad input: an unknown name, a value out of range, a missing or corrupt file."""


def exit_code_of(main, prog: str, argv=None) -> int:
    """Runs ``main(argv)`` for a script (the benches): bad input (a UsageError, or a config value
    pydantic refuses) is one line on stderr and exit code 2, as in the ``hopftrack`` CLI."""
    import sys

    from pydantic import ValidationError

    try:
        return main(argv)
    except UsageError as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
    except ValidationError as exc:
        from hopftrack.config import format_error

        sys.stderr.write(f"{prog}: error: {format_error(exc)}\n")
    return 2
