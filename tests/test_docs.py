"""The Python examples in the README run as written and do what their comments say."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks(text):
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_python_examples_run_and_track_the_circle():
    blocks = _python_blocks(README.read_text())
    assert blocks, "the README has no Python example"
    for code in blocks:
        out = io.StringIO()
        namespace = {}
        with contextlib.redirect_stdout(out):
            exec(compile(code, str(README), "exec"), namespace)
        # the library example flies a 1.5 m circle on mocap: its printed worst position error is centimetres,
        # starting from rest on the path
        if "QuadSim" in code:
            worst = float(out.getvalue().split()[-1])
            assert 0.0 < worst < 0.3


def _run_doc_example(name: str) -> list[str]:
    """The words a doc's one Python example prints."""
    path = README.parent / "docs" / name
    blocks = _python_blocks(path.read_text())
    assert len(blocks) == 1, f"docs/{name} should have one Python example"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[0], str(path), "exec"), {})
    return out.getvalue().split()


def test_onboard_ground_example_runs_and_follows_the_line():
    # the robot starts 0.3 m off the line, at rest: after 4 s it is on it within centimetres
    words = _run_doc_example("onboard_ground.md")
    cross, along = float(words[-5]), float(words[-2])
    assert cross < 0.02 and abs(along) < 0.05


def test_onboard_example_flies_the_circle():
    """docs/onboard.md: a robot's main loop on the onboard API, the plant standing in for the hardware."""
    worst = float(_run_doc_example("onboard.md")[-1])
    assert 0.0 < worst < 0.1  # centimetres off the 1.5 m circle, as the simulator flies it
