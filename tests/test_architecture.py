"""The shape of the package: the product never imports the lab, and the declared dependencies are the imported ones.

Imports are read with ``ast`` from the source files (module-level and function-local alike), so a lazy import
inside a function counts as much as one at the top.
"""

import ast
import re
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "eos_pomdp"

#: The product: what a robot script runs. The lab (benchmarks, command line, pictures) builds on it, never the reverse.
PRODUCT = ("perception", "belief", "models", "planner", "tracking", "posterior", "loop", "sim", "eval", "camera",
           "push", "frames", "errors", "jax_cache", "validate", "io", "mujoco_log")
LAB = ("eos_pomdp.bench", "eos_pomdp.cli", "eos_pomdp.viz")

#: Import names whose distribution is named otherwise (the longest matching dotted prefix wins).
DISTRIBUTIONS = {"cv2": "opencv-python-headless", "skimage": "scikit-image", "PIL": "pillow",
                 "mujoco.mjx": "mujoco-mjx", "segment_anything": "segment-anything"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every module ``path`` imports, dotted and absolute (relative imports resolved; ``from a import b`` gives both
    ``a`` and ``a.b``, since ``b`` may be a submodule)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names if alias.name != "*"}
    return found


def _sources(*names: str) -> list[Path]:
    out = []
    for name in names:
        folder, module = PACKAGE / name, PACKAGE / f"{name}.py"
        out += sorted(folder.rglob("*.py")) if folder.is_dir() else [module] if module.is_file() else []
    return out


def _is_under(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def test_the_product_never_imports_the_lab():
    sources = _sources(*PRODUCT)
    assert len(sources) > 40  # the product's modules were found
    offending = {f"{p.relative_to(ROOT)} imports {m}" for p in sources for m in imports(p)
                 if any(_is_under(m, lab) for lab in LAB)}
    assert not offending, "\n".join(sorted(offending))


def test_the_update_reaches_the_world_models_through_their_api_not_through_the_planner():
    offending = {f"{p.relative_to(ROOT)} imports {m}" for p in _sources("posterior") for m in imports(p)
                 if _is_under(m, "eos_pomdp.planner")}
    assert not offending, "\n".join(sorted(offending))


def test_import_reader_sees_function_local_and_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "eos_pomdp" / "belief"
    pkg.mkdir(parents=True)
    source = pkg / "thing.py"
    source.write_text("import numpy as np\n\ndef f():\n    from eos_pomdp.viz import panel\n    from ..bench import x\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    found = imports(source)
    assert {"numpy", "eos_pomdp.viz", "eos_pomdp.viz.panel", "eos_pomdp.bench", "eos_pomdp.bench.x"} <= found


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(requirement: str) -> str:
    return _normalize(re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement).group(0))


def distribution(module: str) -> str | None:
    """The distribution that provides ``module`` (None: the standard library or this package)."""
    top = module.split(".")[0]
    if not top or top == "eos_pomdp" or top in sys.stdlib_module_names or top == "__future__":
        return None
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in DISTRIBUTIONS:
            return _normalize(DISTRIBUTIONS[".".join(parts[:n])])
    return _normalize(top)


def _declared() -> tuple[set[str], set[str]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {_requirement_name(r) for r in project["dependencies"]}
    extras = {_requirement_name(r) for name, reqs in project.get("optional-dependencies", {}).items()
              if name != "test" for r in reqs}
    return core, extras


def _imported() -> set[str]:
    return {d for p in PACKAGE.rglob("*.py") for m in imports(p) if (d := distribution(m)) is not None}


def test_core_dependencies_are_exactly_the_imported_packages_outside_the_optional_extras():
    """The learned extra's packages (torch, SAM, ...) are imported by name when a backend is built, not by an import
    statement; anything imported must be declared, and every core dependency imported somewhere in the package."""
    core, extras = _declared()
    imported = _imported()
    assert not imported - core - extras, f"imported but not declared: {sorted(imported - core - extras)}"
    assert not core - imported, f"declared but never imported: {sorted(core - imported)}"


@pytest.mark.parametrize("module, dist", [("cv2", "opencv-python-headless"), ("mujoco.mjx", "mujoco-mjx"),
                                          ("mujoco", "mujoco"), ("PIL.Image", "pillow"), ("json", None),
                                          ("eos_pomdp.sim", None), ("skimage.measure", "scikit-image")])
def test_import_names_map_to_distributions(module, dist):
    assert distribution(module) == dist
