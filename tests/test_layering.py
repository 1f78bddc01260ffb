"""Imports point only downwards: eval.pdm imports nothing of ours; the CLI imports a group only when used."""

from __future__ import annotations

import ast
import subprocess
import sys

from conftest import REPO_ROOT

#: package -> top-level names it must never import
_FORBIDDEN = {
    "eval/pdm": ("dreamerad", "dreamerad_data", "dreamerad_models", "eval.leaderboard", "torch", "nuplan", "navsim"),
    "dreamerad_data": ("dreamerad_models", "eval.leaderboard", "dreamerad.", "torch", "nuplan", "navsim"),
}


def _imports(path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


def test_lower_layers_never_import_higher_ones():
    offenders = []
    for package, forbidden in _FORBIDDEN.items():
        for path in sorted((REPO_ROOT / package).rglob("*.py")):
            for name in _imports(path):
                if any(name == f.rstrip(".") or name.startswith(f.rstrip(".") + ".") for f in forbidden):
                    offenders.append(f"{path.relative_to(REPO_ROOT)} imports {name}")
    assert not offenders, offenders


def _run_python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


def test_importing_eval_pdm_loads_no_dreamerad_module():
    out = _run_python(
        "import sys, pkgutil, importlib, eval.pdm\n"
        "for m in pkgutil.walk_packages(eval.pdm.__path__, 'eval.pdm.'): importlib.import_module(m.name)\n"
        "print(sorted(m for m in sys.modules if m.startswith('dreamerad') or m == 'torch'))"
    )
    assert out == "[]"


def test_scenes_command_never_imports_torch(tmp_path):
    out = _run_python(
        "import sys\n"
        "from dreamerad.cli import main\n"
        f"args = ['scenes', 'synth', '--n', '3', '--seed', '1', '--out', {str(tmp_path / 's')!r}, '--shard-size', '2']\n"
        "try:\n    main(args)\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        f"main(['scenes', 'info', '--scenes', {str(tmp_path / 's')!r}])\n"
        "print('torch' in sys.modules, sorted(m for m in sys.modules if m.startswith('dreamerad_models')))"
    )
    assert out == "False []"
