"""CI runs what the README says, and installs what the code needs: .ci/run's test command
is the README's (character for character), and every package that the tests, the
experiments, the examples or the library import is a declared dependency (the runtime
dependencies or the ``test`` extra of pyproject.toml, with what those pull in), so a
fresh virtual environment (what .ci/run makes) has it. Before: tests/test_exponential_
integrator.py imported mpmath, which no extra installed."""

import ast
import importlib.metadata as md
import os
import re
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SOURCES = ("jaxvcs", "tuning", "experiments", "examples", "tests")


def _readme_test_command():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    section = text.split("\n## Tests\n", 1)[1].split("\n## ", 1)[0]
    commands = [line.split("#")[0].strip() for line in section.splitlines()
                if line.startswith("    ") and line.strip()]
    assert len(commands) == 1, commands
    return commands[0]


def test_ci_runs_the_readme_test_command_in_a_fresh_venv():
    with open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8") as f:
        script = f.read()
    found = re.findall(r"^TEST_COMMAND='(.*)'$", script, flags=re.M)
    assert found == [_readme_test_command()]
    assert re.search(r'^"\$\{PYTHON:-python3\}" -m venv "\$venv"$', script, flags=re.M)
    assert re.search(r'^source "\$venv/bin/activate"$', script, flags=re.M)
    assert 'bash -c "set -euo pipefail; $TEST_COMMAND"' in script
    assert os.access(os.path.join(ROOT, ".ci", "run"), os.X_OK)


def _name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[(]", requirement.strip(), maxsplit=1)[0]


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirements() -> list[str]:
    """pyproject.toml's runtime dependencies and test extra, as written there."""
    tomllib = pytest.importorskip("tomllib")    # Python >= 3.11 (the CI's)
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        project = tomllib.load(f)["project"]
    return project["dependencies"] + project["optional-dependencies"]["test"]


def _declared():
    """The distributions pyproject.toml's dependencies and test extra name, and every
    distribution they require in turn (what pip installs for ``.[test]``)."""
    todo = [_name(r) for r in _requirements()]
    seen = set()
    while todo:
        dist = _norm(todo.pop())
        if dist in seen:
            continue
        seen.add(dist)
        try:
            requires = md.requires(dist) or []
        except md.PackageNotFoundError:
            continue
        todo += [_name(r) for r in requires if "extra ==" not in r]
    return seen


def _imports():
    """{top-level module: a file importing it} of the absolute imports in the sources."""
    out = {}
    for top in SOURCES:
        for folder, _, files in os.walk(os.path.join(ROOT, top)):
            for name in files:
                if not name.endswith(".py"):
                    continue
                path = os.path.join(folder, name)
                with open(path, encoding="utf-8") as f:
                    tree = ast.parse(f.read(), path)
                for node in ast.walk(tree):
                    if isinstance(node, ast.Import):
                        mods = [a.name for a in node.names]
                    elif isinstance(node, ast.ImportFrom) and node.level == 0:
                        mods = [node.module]
                    else:
                        continue
                    for mod in mods:
                        out.setdefault(mod.split(".")[0], os.path.relpath(path, ROOT))
    return out


def _owners(mod, names):
    """The distributions among names whose files hold package mod (for those that install
    it under a prefix packages_distributions does not read, e.g. pin's pinocchio)."""
    out = set()
    for name in names:
        try:
            files = md.distribution(name).files or []
        except md.PackageNotFoundError:
            continue
        if any(str(f).endswith((f"site-packages/{mod}/__init__.py",
                                f"site-packages/{mod}.py")) for f in files):
            out.add(name)
    return out


def test_every_imported_package_is_a_declared_dependency():
    local = set(SOURCES) | {n[:-3] for n in os.listdir(os.path.join(ROOT, "tests"))
                            if n.endswith(".py")}
    provided = md.packages_distributions()
    declared = _declared()
    missing = []
    for mod, where in sorted(_imports().items()):
        if mod in sys.stdlib_module_names or mod in local or mod == "__future__":
            continue
        dists = {_norm(d) for d in provided.get(mod, [])} or _owners(mod, declared)
        # a package only another Python needs (a marker such as python_version < '3.11',
        # not installed here) is declared under its own name
        dists = dists or ({_norm(mod)} & declared)
        if not dists & declared:
            missing.append(f"{mod} (imported by {where}; distributions {sorted(dists)})")
    assert not missing, ("not installed by pyproject.toml's dependencies or test extra: "
                         + "; ".join(missing))


def test_installed_versions_meet_pyproject_constraints():
    """Each runtime dependency and test extra installed here meets pyproject.toml's version
    bounds: the fresh venv .ci/run builds honours them, and a machine that drifted is
    named. The case that made this test: ml_dtypes 0.7.0, left out because it adds ~0.7 s
    to every process that imports JAX (pyproject.toml says why)."""
    from packaging.requirements import Requirement   # matplotlib's dependency
    wrong = []
    for text in _requirements():
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate():
            continue
        have = md.version(req.name)
        if not req.specifier.contains(have, prereleases=True):
            wrong.append(f"{req.name} {have} (pyproject.toml: {req})")
    assert not wrong, ("installed versions outside pyproject.toml's bounds (run pip install "
                       "-e \".[test]\" again): " + "; ".join(wrong))
