"""The ``swarmgnc`` command.

Every user error (a bad option value, a malformed file) ends as one line on stderr and exit status 2;
results already written stay on disk.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from swarmgnc.core.errors import UserError


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (no usage dump) and exits with status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be zero or a positive integer, got {text!r}")
    return value


def positive_float_list(text: str) -> list[float]:
    """A comma-separated list of positive numbers, e.g. ``1,3,4``."""
    parts = [p for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError("expected a comma-separated list of numbers")
    return [positive_float(p.strip()) for p in parts]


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
    parser = OneLineParser(prog="swarmgnc", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_experiments(sub)
    for extra in ("swarmgnc.io.replay_cli", "swarmgnc.mission.cli", "swarmgnc.experiments.bench_cli",
                  "swarmgnc.mission.sweep_cli"):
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
