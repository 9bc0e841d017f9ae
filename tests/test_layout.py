"""The architecture rules of DESIGN.md, checked by scanning every module's imports."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEAVES = {"generators": "vgpi.generators", "eval": "vgpi.eval", "robot_eval": "vgpi.robot_eval"}
# the only vgpi modules allowed to import the leaf folders: the CLI and the orchestration
ORCHESTRATION = (
    "vgpi/cli.py",
    "vgpi/build.py",
    "vgpi/sim/__init__.py",
    "vgpi/lifelong/",
    "vgpi/reproduce.py",
    "vgpi/commands/",
    "vgpi/model_loading.py",
    "vgpi/models/",
)


def imports_of(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def modules(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_leaf_folders_do_not_import_each_other() -> None:
    for folder, package in LEAVES.items():
        others = [p for f, p in LEAVES.items() if f != folder]
        for path in modules(folder):
            bad = [
                n for n in imports_of(path) if any(n == o or n.startswith(o + ".") for o in others)
            ]
            assert not bad, (
                f"{path.relative_to(ROOT)} imports {bad}; {package} may use only the vgpi data model"
            )


def test_data_model_does_not_import_its_users() -> None:
    for path in modules("vgpi"):
        rel = str(path.relative_to(ROOT))
        if rel.startswith(ORCHESTRATION):
            continue
        bad = [
            n for n in imports_of(path) for p in LEAVES.values() if n == p or n.startswith(p + ".")
        ]
        assert not bad, f"{rel} imports {bad}; only the CLI and orchestration may"


def test_simulated_annotator_is_independent_of_generators() -> None:
    for path in modules("vgpi/sim") if (ROOT / "vgpi/sim").is_dir() else []:
        bad = [n for n in imports_of(path) if n.startswith("vgpi.generators")]
        assert not bad, (
            f"{path.relative_to(ROOT)} imports {bad}: test phrasing must stay independent"
        )


def test_no_top_level_eval_package_is_imported() -> None:
    for folder in ("vgpi", *LEAVES, "tests"):
        for path in modules(folder):
            assert not any(n == "eval" or n.startswith("eval.") for n in imports_of(path)), path
