"""Dependency direction: the core package ``sanav_replay`` never imports the ``analysis`` layer.

``analysis/`` builds on the core (metrics, replay, log reading). The only modules of
``sanav_replay`` allowed to reach ``analysis`` are the CLI front-ends of the study
(``sanav stats`` and ``sanav demo``), and only inside their ``run()`` so that importing any
core module (or building the CLI parser) never loads ``analysis``.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import sanav_replay

CORE = Path(sanav_replay.__file__).resolve().parent
FRONT_ENDS = {"commands/stats.py", "commands/demo.py"}


def _analysis_imports(tree: ast.AST) -> list[tuple[int, bool]]:
    """(line, at module level) of every import of ``analysis`` in a parsed module."""
    out: list[tuple[int, bool]] = []
    top = {id(n) for n in getattr(tree, "body", [])}

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            names: list[str] = []
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                names = [child.module]
            if any(n == "analysis" or n.startswith("analysis.") for n in names):
                out.append((child.lineno, id(child) in top))
            visit(child)

    visit(tree)
    return out


def test_no_core_module_imports_analysis() -> None:
    offenders: list[str] = []
    for path in sorted(CORE.rglob("*.py")):
        rel = path.relative_to(CORE).as_posix()
        for line, module_level in _analysis_imports(ast.parse(path.read_text(), str(path))):
            if rel in FRONT_ENDS and not module_level:
                continue  # the study's CLI front-end, imported lazily in run()
            offenders.append(f"sanav_replay/{rel}:{line}")
    assert not offenders, f"the core imports analysis/: {offenders}"


def test_scanner_finds_imports_at_any_depth() -> None:
    tree = ast.parse("import analysis.stats\ndef f():\n    from analysis import report\n"
                     "from sanav_replay import analysisx\nimport numpy\n")
    assert _analysis_imports(tree) == [(1, True), (3, False)]


def _loaded_after(code: str, wanted: str) -> list[str]:
    """Run ``code`` in a fresh interpreter; the sorted names of ``sys.modules`` for which the
    expression ``wanted`` (over ``m``) holds."""
    script = f"{code}\nimport json, sys\nprint(json.dumps(sorted(m for m in sys.modules if {wanted})))\n"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
    return list(json.loads(done.stdout.strip().splitlines()[-1]))


def test_importing_every_core_module_leaves_analysis_unloaded() -> None:
    """Import all modules of sanav_replay in a fresh interpreter (and build the CLI parser)."""
    modules = sorted(
        "sanav_replay." + ".".join(p.relative_to(CORE).with_suffix("").parts).removesuffix(".__init__")
        for p in CORE.rglob("*.py")
    )
    code = (
        "import importlib\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "from sanav_replay.cli import build_parser\n"
        "build_parser()\n"
    )
    assert _loaded_after(code, "m == 'analysis' or m.startswith('analysis.')") == []
    assert len(modules) > 30  # the walk found the package


def test_the_command_line_starts_without_numpy_opencv_or_numba() -> None:
    """Every subcommand's parser is built for ``sanav --help``: none may import the heavy
    libraries at module level (they belong inside ``run``)."""
    code = (
        "import contextlib, io\n"
        "from sanav_replay.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
    )
    assert _loaded_after(code, "m in ('numpy', 'cv2', 'numba', 'scipy', 'rerun')") == []


def test_reading_a_log_summary_leaves_the_pipeline_config_unloaded() -> None:
    """``sanav info`` reads a log's summary: the parameter dataclasses (~12 ms of its ~0.25 s
    start) are imported only where a log's ``sanav.config`` is turned into a PipelineConfig."""
    log = CORE.parent / "sample_logs" / "case1_trial1.mcap"
    code = (
        "import contextlib, io\n"
        "from sanav_replay.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    assert main(['info', {str(log)!r}]) == 0\n"
    )
    assert _loaded_after(code, "m == 'sanav_replay.config'") == []
    assert _loaded_after(code + f"from sanav_replay.log.reader import LogReader\nLogReader({str(log)!r}).config()\n",
                         "m == 'sanav_replay.config'") == ["sanav_replay.config"]
