"""DESIGN "Layers": each layer imports only the layers above it (a guard against cycles and shortcuts)."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "swarmgnc"
ORDER = ["core", "vehicles", "sensors", "navigation", "control", "guidance", "onboard", "mission", "sim", "net", "mavlink",
         "io", "experiments", "cli"]
# known debts, each with its reason (a new one fails the test)
ALLOWED = {
    ("control/backstepping.py", "swarmgnc.guidance.reference_model"): "the law is chosen by its reference's class",
}
# the message types and the bus cross the guidance ↔ robot boundary: the mission layer and below use them
COMMS_USERS_FROM = ORDER.index("mission")


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "cli"


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("swarmgnc."):
            yield node.module, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("swarmgnc."):
                    yield alias.name, node.lineno


def test_every_layer_imports_only_the_layers_above_it():
    bad = []
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC)
        own = rel.parts[0] if len(rel.parts) > 1 else ("cli" if rel.name == "cli.py" else "core")
        if own == "scenarios":
            continue
        for module, line in _imports(path):
            other = _layer(module)
            if other == own or other == "__init__":
                continue
            if other == "comms":
                ok = own != "comms" and (ORDER.index(own) >= COMMS_USERS_FROM if own in ORDER else True)
            elif own == "comms":
                ok = other == "core"
            else:
                ok = ORDER.index(other) < ORDER.index(own)
            if not ok and (rel.as_posix(), module) not in ALLOWED:
                bad.append(f"{rel}:{line} ({own}) imports {module} ({other})")
    assert not bad, "\n".join(bad)
