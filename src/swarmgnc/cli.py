"""The ``swarmgnc`` command.

Exit status: 0 success; 2 a user error (a bad option value, a malformed file: one line on stderr; results
already written stay on disk); 3 an unsafe mission (``swarmgnc run``: a robot–robot or robot–obstacle
collision, a crash, a robot below the ground); 4 a failed mission (not completed, or a robot blocked);
130 interrupted. ``swarmgnc run --help`` lists them; ``mission.metrics.EXIT_STATUS`` is the table.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from swarmgnc.core.argtypes import (  # noqa: F401 - re-exported for command modules
    nonnegative_int, positive_float, positive_float_list, positive_int)
from swarmgnc.core.errors import UserError, is_interrupt


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (no usage dump) and exits with status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


# The modules that add top-level commands, and the commands each adds. ``swarmgnc COMMAND ...`` imports only
# COMMAND's module (and ``swarmgnc experiment NAME`` only NAME's), so a run does not pay for numba kernels,
# SciPy or data-set readers it never uses. A command missing here still works: it gets the full parser.
COMMAND_MODULES = {
    "swarmgnc.io.replay_cli": ("replay",),
    "swarmgnc.experiments.mission_run": ("run", "validate", "scenarios", "kinds", "coordinator"),
    "swarmgnc.experiments.bench_cli": ("bench",),
    "swarmgnc.experiments.sweep_cli": ("sweep",),
    "swarmgnc.mission.plan_cli": ("plan",),
    "swarmgnc.net.certs_cli": ("certs",),
    "swarmgnc.net.processes": ("sim", "robot", "launch"),
}


def _add_experiments(sub, only: str | None = None) -> None:
    """The ``experiment`` command; with ``only``, just that experiment's module is imported (the other
    names stay listed with their help, without options)."""
    from swarmgnc.experiments import EXPERIMENTS

    exp = sub.add_parser("experiment", help="run one of the paper's experiments")
    exp_sub = exp.add_subparsers(dest="experiment", metavar="NAME", required=True)
    for name, (module_name, help_text) in EXPERIMENTS.items():
        p = exp_sub.add_parser(name, help=help_text, description=help_text)
        if only is None or name == only:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(handler=module.run_cli)


def _add_commands(sub, modules) -> None:
    for extra in modules:
        try:
            module = importlib.import_module(extra)
        except ModuleNotFoundError as exc:
            if exc.name != extra:
                raise
            continue
        module.add_commands(sub)


def _command_of(argv) -> tuple[str | None, str | None]:
    """(command, its first argument) of a command line: the first two words that are not options."""
    words = [a for a in argv if not a.startswith("-")]
    return (words[0] if words else None), (words[1] if len(words) > 1 else None)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The full parser; given ``argv``, one that parses that command line the same way while importing
    only the modules its command needs."""
    command, first = _command_of(argv) if argv is not None else (None, None)
    parser = OneLineParser(prog="swarmgnc", description="swarmgnc: guidance, navigation and control for teams of "
                                                        "quadrotors and ground robots, with its own simulator.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    if command == "experiment":
        _add_experiments(sub, only=first)
        return parser
    if command is None and argv and "--version" in argv and not {"-h", "--help"} & set(argv):
        return parser  # `swarmgnc --version` needs no command
    modules = [m for m, commands in COMMAND_MODULES.items() if command in commands]
    if modules:
        _add_commands(sub, modules)
        if command in sub.choices:
            return parser
        return build_parser()  # the table is out of date: build everything
    _add_experiments(sub)
    _add_commands(sub, COMMAND_MODULES)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.version:
        from swarmgnc import __version__

        print(__version__)
        return 0
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return int(handler(args) or 0)
    except UserError as exc:
        message = " ".join(str(exc).split("\n"))  # one line, whatever a library put in the message
        sys.stderr.write(f"swarmgnc: error: {message}\n")
        return 2
    except (KeyboardInterrupt, SystemError) as exc:
        if not is_interrupt(exc):
            raise
        sys.stderr.write("swarmgnc: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
