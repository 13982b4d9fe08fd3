"""The engine's modules import one way: building a model needs neither the simulation nor its kernels."""

import ast
from pathlib import Path

import engine

ENGINE = Path(engine.__file__).parent
# what each of these may never import, even inside a function (engine.stability is the script that
# measures timestep's constants over Simulation: timestep -> simulation -> builder -> timestep before)
FORBIDDEN = {"engine.simulation", "engine.batch", "engine.stability", "engine.drivers", "engine.kernels"}


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
    return found


def test_building_a_model_imports_no_simulation_and_no_step_kernels():
    for name in ("builder.py", "timestep.py", "model.py", "layout.py", "materials.py", "scene.py"):
        assert not _imports(ENGINE / name) & FORBIDDEN, name
