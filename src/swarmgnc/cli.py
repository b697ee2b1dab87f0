"""The ``swarmgnc`` command.

Every user error (a bad option value, a malformed file) ends as one line on stderr and exit status 2;
results already written stay on disk.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from swarmgnc.core.argtypes import (  # noqa: F401 - re-exported for command modules
    nonnegative_int, positive_float, positive_float_list, positive_int)
from swarmgnc.core.errors import UserError


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (no usage dump) and exits with status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _add_experiments(sub) -> None:
    from swarmgnc.experiments import EXPERIMENTS

    exp = sub.add_parser("experiment", help="run one of the paper's experiments")
    exp_sub = exp.add_subparsers(dest="experiment", metavar="NAME", required=True)
    for name, (module_name, help_text) in EXPERIMENTS.items():
        module = importlib.import_module(module_name)
        p = exp_sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(handler=module.run_cli)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="swarmgnc", description="swarmgnc: guidance, navigation and control for teams of "
                                                        "quadrotors and ground robots, with its own simulator.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_experiments(sub)
    for extra in ("swarmgnc.io.replay_cli", "swarmgnc.experiments.mission_run", "swarmgnc.experiments.bench_cli",
                  "swarmgnc.experiments.sweep_cli"):
        try:
            module = importlib.import_module(extra)
        except ModuleNotFoundError as exc:
            if exc.name != extra:
                raise
            continue
        module.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
        sys.stderr.write(f"swarmgnc: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("swarmgnc: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
