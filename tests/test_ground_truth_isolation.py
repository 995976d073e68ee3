"""Ground truth belongs to the simulator and the evaluators: nothing that perceives, tracks,
estimates, refines or executes may import them. This test fails if any such module does."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Modules that hold simulator state or ground truth.
PRIVILEGED = ("artisg.sim", "artisg.eval")
# Subpackages/modules allowed to import them: the simulator itself, the evaluators,
# and the CLI that wires a simulated world to the pipeline.
PRIVILEGED_USERS = {"artisg.sim", "artisg.eval", "artisg.cli", "artisg.__main__"}
# Everything else in these packages perceives or acts, and is checked.
PACKAGES = ("artisg", "executor", "robots")


def _modules():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


def _is_privileged_user(module: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in PRIVILEGED_USERS)


def _imports(path: Path, module: str) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")
                parent = parent[: len(parent) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def _reads_ground_truth(names: set[str]) -> list[str]:
    return sorted(n for n in names if any(n == p or n.startswith(p + ".") for p in PRIVILEGED))


CHECKED = [(m, p) for m, p in _modules() if not _is_privileged_user(m)]


def test_there_are_modules_to_check():
    assert len(CHECKED) >= 5


@pytest.mark.parametrize("module,path", CHECKED, ids=[m for m, _ in CHECKED])
def test_module_does_not_import_ground_truth(module, path):
    bad = _reads_ground_truth(_imports(path, module))
    assert not bad, f"{module} imports simulator/ground-truth module(s) {bad}"


def test_the_checker_catches_a_violation(tmp_path):
    # An independent check that the import scan is not vacuous.
    offender = tmp_path / "offender.py"
    offender.write_text("from artisg.sim.ground_truth import SceneTruth\nimport artisg.sim.scene as s\n")
    assert _reads_ground_truth(_imports(offender, "artisg.tracking.offender")) == [
        "artisg.sim.ground_truth", "artisg.sim.ground_truth.SceneTruth", "artisg.sim.scene",
    ]
    relative = tmp_path / "rel.py"
    relative.write_text("from ..sim import scene\n")
    assert _reads_ground_truth(_imports(relative, "artisg.tracking.rel")) == ["artisg.sim", "artisg.sim.scene"]


def test_importing_the_pipeline_loads_no_simulator_module():
    checked = [m for m, _ in CHECKED if not m.endswith("__main__")]
    code = (
        "import sys, importlib\n"
        f"for m in {checked!r}: importlib.import_module(m)\n"
        f"bad = sorted(m for m in sys.modules if m.startswith({PRIVILEGED!r}))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "", f"importing the pipeline loaded {out.stdout.strip()}"
