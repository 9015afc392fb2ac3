"""The repository's layout keeps its promises (docs/architecture.md): it cites no document it does
not contain, no package imports another's private names, the effects sit below the simulator and
system identification, and the README's map names files that exist."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "corl_warp"
#: the team's working notes live outside the repository; nothing in it may point there. The needle
#: is built so that this file does not contain it.
NOTES_NEEDLE = ("share" + "d/").encode()
SEARCHED = ("corl_warp", "docs", "examples", "tests", "benchmarks", "scripts", ".ci", "README.md", "pyproject.toml")
#: the packages above the effects (docs/architecture.md): an effect module imports none of them
ABOVE_EFFECTS = {"model", "simulator", "rollout", "missions", "train", "cfd", "sysid", "viewer", "diagnose", "cli"}


def _files(*names: str):
    for name in names:
        p = ROOT / name
        if p.is_file():
            yield p
        elif p.is_dir():
            yield from (f for f in sorted(p.rglob("*"))
                        if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc")


def _modules():
    """(path, dotted package of the module, its syntax tree) of every module of corl_warp."""
    for path in sorted(PACKAGE.rglob("*.py")):
        package = path.relative_to(ROOT).parts[:-1]  # a module's package is its folder, an __init__'s too
        yield path, package, ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _imports(tree: ast.Module, package: tuple[str, ...], skip_type_checking: bool = False):
    """(absolute module, imported names) of every import in ``tree``, relative ones resolved against
    ``package``; with ``skip_type_checking`` not those under ``if TYPE_CHECKING:``."""
    skipped = set()
    if skip_type_checking:
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                skipped.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)]
                module = ".".join(base + ((node.module,) if node.module else ()))
            else:
                module = node.module or ""
            yield module, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


def test_the_modules_are_found():
    mods = list(_modules())
    assert len(mods) > 50 and any(p.name == "fitting.py" for p, _, _ in mods)


def test_nothing_cites_the_teams_notes():
    hits = []
    n = 0
    for f in _files(*SEARCHED):
        n += 1
        data = f.read_bytes()
        if NOTES_NEEDLE in data:
            line = data[:data.index(NOTES_NEEDLE)].count(b"\n") + 1
            hits.append(f"{f.relative_to(ROOT)}:{line}")
    assert n > 100, "the searched folders were not found"
    assert not hits, "these files cite documents the repository does not contain: " + ", ".join(hits)


def test_no_package_imports_another_packages_private_names():
    bad = []
    for path, package, tree in _modules():
        top = package[1] if len(package) > 1 else None  # corl_warp.<top>; None for corl_warp's own modules
        for module, names in _imports(tree, package):
            parts = module.split(".")
            if parts[0] != "corl_warp":
                continue
            other = parts[1] if len(parts) > 1 else None
            if other == top and top is not None:
                continue  # inside one package its modules share what they like
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                bad.append(f"{path.relative_to(ROOT)}: from {module} import {', '.join(private)}")
    assert not bad, "private names imported across packages:\n" + "\n".join(bad)


def test_no_module_reaches_a_private_attribute_of_another_object():
    """``x._name`` only on ``self`` or ``cls``: an object's private state is its class's."""
    bad = []
    for path, _, tree in _modules():
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    assert not bad, "private attributes reached from outside their class:\n" + "\n".join(bad)


def test_the_check_sees_a_private_import_across_packages():
    """The rule above, on a module written for it: a cross-package private import is found, one
    inside the package is not."""
    tree = ast.parse("from ..sysid.fit import _private\nfrom .base import _ours\nfrom ..errors import InputError\n")
    found = [(m, n) for m, n in _imports(tree, ("corl_warp", "diagnose"))]
    assert ("corl_warp.sysid.fit", ["_private"]) in found and ("corl_warp.diagnose.base", ["_ours"]) in found


def test_effects_import_nothing_above_them():
    bad = []
    for path, package, tree in _modules():
        if package[:2] != ("corl_warp", "effects"):
            continue
        for module, names in _imports(tree, package, skip_type_checking=True):
            parts = module.split(".")
            if parts[0] != "corl_warp":
                continue
            targets = {parts[1]} if len(parts) > 1 else set(names)  # "from .. import simulator" names it
            if targets & ABOVE_EFFECTS:
                bad.append(f"{path.relative_to(ROOT)}: {module} {names}")
    assert not bad, "the effects import packages above them:\n" + "\n".join(bad)


def _readme_map() -> list[list[str]]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## What is in it", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|") and "---" not in line]
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows[1:]]


def _cell_paths(cell: str) -> list[str]:
    """Repository paths named in a cell: ``a/b/`` folders, ``a/b.py`` files (globs allowed), and
    bare ``x.py`` names, which belong to the folder named before them in the cell."""
    out, folder = [], None
    for token in re.findall(r"`([^`]+)`", cell):
        if token.startswith("corl-warp") or " " in token:
            continue
        if "/" in token:
            out.append(token)
            folder = token if token.endswith("/") else folder
        elif token.endswith(".py"):
            assert folder is not None, f"'{token}' in the README's map names no folder: {cell}"
            out.append(folder + token)
    return out


def test_readme_map_names_files_that_exist():
    rows = _readme_map()
    assert len(rows) > 15
    paths = [p for row in rows if len(row) > 1 for p in _cell_paths(row[1])]
    assert len(paths) > 30
    missing = [p for p in paths if not list(ROOT.glob(p.rstrip("/")))]
    assert not missing, "the README's 'What is in it' names paths that do not exist: " + ", ".join(missing)
    # each package of corl_warp appears in the map
    named = {p.split("/")[1].removesuffix(".py") for p in paths if p.startswith("corl_warp/")}
    packages = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert packages <= named, f"packages missing from the README's map: {sorted(packages - named)}"


def test_architecture_names_modules_that_exist():
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    checked = 0
    for row in text.splitlines():
        m = re.match(r"\| \d+ \| `(\w+)/` \|(.*)", row)
        if not m:
            continue
        for name in re.findall(r"`(\w+\.py)`", m.group(2)):
            assert (PACKAGE / m.group(1) / name).is_file(), f"docs/architecture.md: {m.group(1)}/{name} does not exist"
            checked += 1
    assert checked > 25


def test_the_command_lines_max_gap_is_the_logs():
    """The command line restates the logs' --max-gap default (so that building the parser loads no
    pandas); the two agree."""
    from corl_warp.cli import build_parser
    from corl_warp.io.logs import DEFAULT_MAX_GAP

    parser = build_parser()
    for argv in (["fit", "L.csv", "--model", "M.toml", "--free", "linear_drag", "--out", "F.toml"],
                 ["compare", "L.csv", "--model", "M.toml", "--out", "D"],
                 ["diagnose", "L.csv", "--model", "M.toml", "--out", "D"],
                 ["sysid", "coastdown", "L.csv", "--out", "F.toml"]):
        assert parser.parse_args(argv).max_gap == DEFAULT_MAX_GAP, argv[0]
