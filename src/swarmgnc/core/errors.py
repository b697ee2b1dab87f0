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


def holds_ctrl_c(method):
    """Decorator: a Ctrl-C that arrives while ``method`` runs is raised when it returns, not in its middle
    (an MCAP record half written leaves the file unreadable). Only in the main thread, and only while
    Python's default SIGINT handler is installed; nested calls hold it once."""
    import functools
    import signal
    import threading

    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        if (threading.current_thread() is not threading.main_thread()
                or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
            return method(*args, **kwargs)
        held = []
        signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
        try:
            return method(*args, **kwargs)
        finally:
            signal.signal(signal.SIGINT, signal.default_int_handler)
            if held:
                raise KeyboardInterrupt
    return wrapper
