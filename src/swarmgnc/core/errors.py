"""User-facing errors: the CLI prints them as one line and exits with status 2."""


class UserError(Exception):
    """Bad input from the user (a file, a field, a parameter): the message names it and the reason."""


def is_interrupt(exc: BaseException | None) -> bool:
    """True for Ctrl-C, also when it arrived while compiled code was calling back into Python: numba then
    raises a ``SystemError`` whose cause chain ends in the ``KeyboardInterrupt``."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
