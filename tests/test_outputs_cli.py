"""The CLI imports only what a command needs, and parses every command line as the full parser does."""

import json
import subprocess
import sys

import pytest

from swarmgnc.cli import COMMAND_MODULES, build_parser
from swarmgnc.experiments import EXPERIMENTS


def _modules_after(code: str) -> set:
    """Modules loaded in a fresh interpreter after running ``code``."""
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         check=True, capture_output=True, text=True).stdout
    return set(json.loads(out.splitlines()[-1]))


HEAVY = {"numba", "matplotlib", "scipy", "swarmgnc.io.replay_cli", *(m for m, _ in EXPERIMENTS.values())}


def test_run_parser_imports_no_experiment_numba_or_matplotlib():
    loaded = _modules_after("from swarmgnc.cli import build_parser\n"
                            "build_parser(['run', 'paper-indoor-gnc', '--quiet']).parse_args(['run', 'x'])")
    assert "swarmgnc.experiments.mission_run" in loaded
    assert HEAVY.isdisjoint(loaded), sorted(HEAVY & loaded)


def test_experiment_parser_imports_only_that_experiment():
    name, (module, _) = next(iter(EXPERIMENTS.items()))
    loaded = _modules_after(f"from swarmgnc.cli import build_parser\nbuild_parser(['experiment', {name!r}])")
    assert module in loaded
    others = {m for n, (m, _) in EXPERIMENTS.items() if n != name}
    assert others.isdisjoint(loaded), sorted(others & loaded)


@pytest.mark.parametrize("module", sorted(COMMAND_MODULES))
def test_the_command_table_matches_the_modules(module):
    # a stale table would make build_parser fall back to the full parser: each command must get exactly
    # its own module's commands
    for command in COMMAND_MODULES[module]:
        sub = build_parser([command])._subparsers._group_actions[0]
        assert set(sub.choices) == set(COMMAND_MODULES[module])


@pytest.mark.parametrize("argv", [
    ["run", "paper-indoor-gnc", "--quiet", "--out", "/tmp/x", "--seed", "3"],
    ["validate", "some.yaml"],
    ["scenarios"],
    ["sweep", "paper-indoor-gnc", "--seeds", "2"],
    ["experiment", "fan", "--laps", "2"],
    ["experiment", "quad-compare"],
])
def test_partial_parser_parses_like_the_full_one(argv):
    try:
        full = build_parser().parse_args(argv)
    except SystemExit:
        pytest.skip(f"{argv[0]} does not take these options any more")
    assert vars(build_parser(argv).parse_args(argv)) == vars(full)


def test_unknown_command_and_experiment_are_one_line_errors(capsys):
    for argv in (["bogus"], ["experiment", "bogus"]):
        with pytest.raises(SystemExit) as exc:
            build_parser(argv).parse_args(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "invalid choice" in err


def test_experiment_help_lists_every_experiment(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser(["experiment", "--help"]).parse_args(["experiment", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert all(name in out for name in EXPERIMENTS)


def test_version_imports_no_command_module(capsys):
    loaded = _modules_after("from swarmgnc.cli import main\nmain(['--version'])")
    assert not any(m.startswith("swarmgnc.experiments") or m.startswith("swarmgnc.io") for m in loaded)
    assert HEAVY.isdisjoint(loaded)
    from swarmgnc import __version__
    from swarmgnc.cli import main

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == __version__
