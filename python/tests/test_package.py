"""The package as a user installs it: its version, its files, its types and its docstrings.

``.ci/run`` runs these against the release wheel installed in a fresh virtual environment
(``AURORA_WHEEL_TEST=1``), from outside the source folder.
"""

from __future__ import annotations

import importlib.resources
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import aurora_qd

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[2]
PYTHON = REPO / "python"


def test_version_is_the_workspace_version():
    with open(REPO / "Cargo.toml", "rb") as f:
        manifest = tomllib.load(f)
    assert aurora_qd.__version__ == manifest["workspace"]["package"]["version"]
    assert aurora_qd._core.__version__ == aurora_qd.__version__
    from importlib.metadata import version

    assert version("aurora-qd") == aurora_qd.__version__


@pytest.mark.skipif(os.environ.get("AURORA_WHEEL_TEST") != "1",
                    reason="only where the wheel is installed (AURORA_WHEEL_TEST=1, .ci/run)")
def test_the_installed_wheel_is_what_is_tested():
    installed = Path(aurora_qd.__file__).resolve()
    assert REPO not in installed.parents, f"{installed} is the source tree, not the wheel"


def test_the_package_ships_its_types():
    files = importlib.resources.files("aurora_qd")
    assert files.joinpath("py.typed").is_file()
    stub = files.joinpath("_core.pyi").read_text()
    assert "class Search" in stub and "class Encoder" in stub


def _public_callables():
    """(name, object) of every public function, class and method of the package."""
    for name in aurora_qd.__all__:
        obj = getattr(aurora_qd, name)
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj):
            yield name, obj
            for attr, member in vars(obj).items():
                if attr.startswith("_") and attr != "__len__":
                    continue
                if isinstance(member, (classmethod, staticmethod)):
                    member = member.__func__
                if isinstance(member, property):
                    member = member.fget
                if callable(member):
                    yield f"{name}.{attr}", member


def _parameters(obj):
    target = obj.__init__ if inspect.isclass(obj) else obj
    names = [p for p in inspect.signature(target).parameters if p not in ("self", "cls")]
    return [n for n in names if not n.startswith("_")]


def _documented(doc):
    """The names of a numpy-style docstring's parameter entries: ``out : str``, or a group
    ``quiet, threads, figures`` (with ``**keywords``)."""
    names = set()
    for line in doc.splitlines():
        entry = re.fullmatch(r"((?:\*\*)?\w+(?:, (?:\*\*)?\w+)*)(?: : .*)?", line.strip())
        if entry:
            names.update(n.lstrip("*") for n in entry.group(1).split(", "))
    return names


def test_every_public_callable_documents_its_parameters():
    missing = []
    for name, obj in _public_callables():
        doc = inspect.getdoc(obj) or ""
        if not doc:
            missing.append(f"{name}: no docstring")
            continue
        documented = _documented(doc)
        missing += [f"{name}: parameter {p!r} undocumented"
                    for p in _parameters(obj) if p not in documented]
    assert not missing, "\n".join(missing)


def test_help_of_tell_says_shapes_dtypes_and_errors():
    doc = inspect.getdoc(aurora_qd.Search.tell)
    for words in ("(n, steps, channels)", "(n, 2)", "bool", "Raises", "ValueError"):
        assert words in doc


def _run(args, cwd):
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def test_stubs_match_the_compiled_module(tmp_path):
    done = _run(["mypy.stubtest", "aurora_qd"], tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr


def notebook_code(notebook: Path) -> str:
    """A notebook's code cells as one module (IPython's ``%`` and ``!`` lines left out)."""
    import nbformat

    nb = nbformat.read(notebook, as_version=4)
    cells = ["\n".join(line for line in cell.source.splitlines()
                       if not line.lstrip().startswith(("%", "!")))
             for cell in nb.cells if cell.cell_type == "code"]
    return "\n\n".join(cells) + "\n"


def test_mypy_strict_passes_on_the_examples_and_the_notebooks(tmp_path):
    sources = sorted((PYTHON / "examples").glob("*.py"))
    for notebook in sorted((PYTHON / "notebooks").glob("*.ipynb")):
        module = tmp_path / f"notebook_{notebook.stem}.py"
        module.write_text(notebook_code(notebook))
        sources.append(module)
    assert len(sources) >= 6
    done = _run(["mypy", "--config-file", str(PYTHON / "pyproject.toml"), "--no-incremental",
                 *map(str, sources)], tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
