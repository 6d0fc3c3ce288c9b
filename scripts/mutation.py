"""Mutation testing of the functions that hold the chapter's rules and the published numbers.

``make mutation`` (not part of ``make test``): for every target in ``[tool.sanav-mutation]`` of
pyproject.toml (a module, the functions in it, the tests that cover them), every small bug a
person could write in those functions (a comparison or arithmetic operator swapped, a number
off by one, ``and``/``or``, a dropped ``not``, ``min``/``max`` swapped, a call statement
deleted, ...) is made one at a time and the target's tests are run against it; a mutant is
*killed* when a test fails (or it hangs past the timeout). Survivors are listed; the ones
that cannot change behaviour are listed with the reason in docs/mutation.md (rows
``| `id` | ...``) and leave the score. See docs/mutation.md.

Why not mutmut 3 / cosmic-ray: both mutate whole files (reader.py and stats.py alone make
thousands of mutants outside the rules named here, hours on the shared 2-core machine), and
mutmut runs the tests from a copied ``mutants/`` tree that the editable install, the
ahead-of-time compiled planner kernels and the in-tree JPEG decoder do not follow. Here a
mutant is the target function's code object, compiled from the mutated module and swapped in
(``func.__code__``) in a forked child of a process that has already imported and collected
the tests, so each mutant costs only its tests' run.
"""

from __future__ import annotations

import argparse
import ast
import copy
import hashlib
import importlib
import io
import os
import re
import select
import signal
import sys
import time
import tomllib
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]

_CMP_SWAP: dict[type[ast.cmpop], type[ast.cmpop]] = {
    ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In,
}
_BIN_SWAP: dict[type[ast.operator], type[ast.operator]] = {
    ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.FloorDiv: ast.Div,
    ast.Mod: ast.FloorDiv, ast.Pow: ast.Mult, ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd,
    ast.LShift: ast.RShift, ast.RShift: ast.LShift, ast.MatMult: ast.Mult,
}
_NAME_SWAP = {"min": "max", "max": "min", "any": "all", "all": "any", "argmin": "argmax", "argmax": "argmin",
              "minimum": "maximum", "maximum": "minimum", "nanmax": "nanmin", "nanmin": "nanmax",
              "floor": "ceil", "ceil": "floor", "True": "False", "False": "True"}


@dataclass(frozen=True)
class Mutant:
    """One mutated version of one target function."""

    ident: str
    """Stable id: a hash of the module, the function and the mutated function's source."""
    module: str
    qualname: str
    line: int
    """Line of the mutated node in the module's file."""
    what: str
    """'a <= b -> a < b'."""
    code: types.CodeType
    """The mutated function's code object."""


@dataclass(frozen=True)
class Target:
    """A module, the functions of it to mutate and the tests that cover them."""

    name: str
    module: str
    functions: tuple[str, ...]
    tests: tuple[str, ...]
    """pytest arguments: files, node ids, ``-k`` expressions."""


@dataclass
class Outcome:
    target: Target
    killed: list[Mutant] = field(default_factory=list)
    timeout: list[Mutant] = field(default_factory=list)
    survived: list[Mutant] = field(default_factory=list)
    equivalent: list[Mutant] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def total(self) -> int:
        return len(self.killed) + len(self.timeout) + len(self.survived) + len(self.equivalent)

    @property
    def score(self) -> float:
        live = len(self.killed) + len(self.timeout) + len(self.survived)
        return 100.0 * (len(self.killed) + len(self.timeout)) / live if live else 100.0


# ------------------------------------------------------------------------------ making mutants


def _is_docstring(node: ast.AST, parent: ast.AST | None) -> bool:
    return (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str))


def _variants(node: ast.AST) -> Iterator[tuple[str, Callable[[ast.AST], ast.AST | None]]]:
    """(description, how to mutate a copy of ``node``) for every mutation of this one node."""
    if isinstance(node, ast.Compare):
        for i, op in enumerate(node.ops):
            new_op = _CMP_SWAP.get(type(op))
            if new_op is not None:
                def swap_cmp(n: ast.AST, i: int = i, new_op: type[ast.cmpop] = new_op) -> ast.AST:
                    assert isinstance(n, ast.Compare)
                    n.ops[i] = new_op()
                    return n
                yield f"{type(op).__name__} -> {new_op.__name__}", swap_cmp
    elif isinstance(node, ast.BinOp | ast.AugAssign):
        new_bin = _BIN_SWAP.get(type(node.op))
        if new_bin is not None:
            def swap_bin(n: ast.AST, new_bin: type[ast.operator] = new_bin) -> ast.AST:
                assert isinstance(n, ast.BinOp | ast.AugAssign)
                n.op = new_bin()
                return n
            yield f"{type(node.op).__name__} -> {new_bin.__name__}", swap_bin
    elif isinstance(node, ast.BoolOp):
        other = ast.Or if isinstance(node.op, ast.And) else ast.And

        def swap_bool(n: ast.AST) -> ast.AST:
            assert isinstance(n, ast.BoolOp)
            n.op = other()
            return n
        yield f"{type(node.op).__name__} -> {other.__name__}", swap_bool
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not | ast.USub):
        yield f"drop {type(node.op).__name__}", lambda n: n.operand  # type: ignore[attr-defined, no-any-return]
    elif isinstance(node, ast.Constant) and type(node.value) in (int, float):
        value = node.value
        new = (1 if value == 0 else 0 if value == 1 else value + 1) if isinstance(value, int) else (
            1.0 if value == 0.0 else value * 2.0)

        def number(n: ast.AST, new: float = new) -> ast.AST:
            return ast.copy_location(ast.Constant(new), n)
        yield f"{value!r} -> {new!r}", number
    elif isinstance(node, ast.Constant) and isinstance(node.value, bool):
        yield f"{node.value} -> {not node.value}", lambda n: ast.copy_location(ast.Constant(not node.value), n)
    elif isinstance(node, ast.Name | ast.Attribute) and isinstance(node.ctx, ast.Load):
        name = node.id if isinstance(node, ast.Name) else node.attr
        swapped = _NAME_SWAP.get(name)
        if swapped is not None:
            def rename(n: ast.AST, swapped: str = swapped) -> ast.AST:
                if isinstance(n, ast.Name):
                    n.id = swapped
                else:
                    assert isinstance(n, ast.Attribute)
                    n.attr = swapped
                return n
            yield f"{name} -> {swapped}", rename
    elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
        yield "delete the call", lambda n: ast.copy_location(ast.Pass(), n)
    elif isinstance(node, ast.Break):
        yield "break -> continue", lambda n: ast.copy_location(ast.Continue(), n)
    elif isinstance(node, ast.Continue):
        yield "continue -> break", lambda n: ast.copy_location(ast.Break(), n)


def _skip_subtree(node: ast.AST) -> bool:
    """Parts never mutated: annotations, f-strings and message text (wording, not behaviour)."""
    return isinstance(node, ast.JoinedStr)


def _candidates(fn: ast.AST) -> Iterator[ast.AST]:
    """Every node of the function body that can be mutated, in a fixed order."""
    stack: list[ast.AST] = []
    body = getattr(fn, "body", [])
    for stmt in reversed(body):
        stack.append(stmt)
    while stack:
        node = stack.pop()
        if _skip_subtree(node) or _is_docstring(node, None):
            continue
        yield node
        children = []
        for name, value in ast.iter_fields(node):
            if name in ("annotation", "returns", "decorator_list", "type_comment"):
                continue
            if isinstance(value, list):
                children.extend(v for v in value if isinstance(v, ast.AST))
            elif isinstance(value, ast.AST):
                children.append(value)
        stack.extend(reversed(children))


def _find_function(tree: ast.Module, qualname: str) -> ast.FunctionDef:
    scope: list[ast.stmt] = tree.body
    parts = qualname.split(".")
    for k, part in enumerate(parts):
        for node in scope:
            if isinstance(node, ast.ClassDef | ast.FunctionDef) and node.name == part:
                if k == len(parts) - 1:
                    if not isinstance(node, ast.FunctionDef):
                        raise SystemExit(f"mutation: {qualname} is a class, name its methods")
                    return node
                scope = node.body
                break
        else:
            raise SystemExit(f"mutation: no function {qualname} in the module")
    raise AssertionError


def _code_of(module_code: types.CodeType, qualname: str) -> types.CodeType:
    """The code object of function ``qualname`` among the module code's constants."""
    todo = [module_code]
    while todo:
        code = todo.pop()
        for const in code.co_consts:
            if isinstance(const, types.CodeType):
                if const.co_qualname == qualname:
                    return const
                todo.append(const)
    raise KeyError(qualname)


def make_mutants(target: Target) -> list[Mutant]:
    module = importlib.import_module(target.module)
    path = Path(module.__file__ or "")
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    out: list[Mutant] = []
    seen: set[str] = set()
    for qualname in target.functions:
        fn = _find_function(tree, qualname)
        original = ast.unparse(fn)
        nodes = list(_candidates(fn))
        for index, node in enumerate(nodes):
            for what, mutate in _variants(node):
                tree2 = copy.deepcopy(tree)
                fn2 = _find_function(tree2, qualname)
                node2 = list(_candidates(fn2))[index]
                _replace(fn2, node2, mutate(node2))
                ast.fix_missing_locations(tree2)
                mutated = ast.unparse(fn2)
                ident = hashlib.sha1(f"{target.module}:{qualname}:{mutated}".encode()).hexdigest()[:10]
                if ident in seen or mutated == original:
                    continue
                seen.add(ident)
                try:
                    code = compile(tree2, str(path), "exec")
                except SyntaxError:
                    continue
                out.append(Mutant(ident, target.module, qualname, getattr(node, "lineno", fn.lineno),
                                  f"{_diff(original, mutated)}  [{what}]", _code_of(code, qualname)))
    return out


def _diff(before: str, after: str, context: int = 25) -> str:
    """'...a <= b...' -> '...a < b...': the changed span of two sources with some context."""
    p = 0
    while p < min(len(before), len(after)) and before[p] == after[p]:
        p += 1
    q = 0
    while q < min(len(before), len(after)) - p and before[-1 - q] == after[-1 - q]:
        q += 1
    lo = max(0, p - context)

    def span(text: str) -> str:
        return " ".join(text[lo:len(text) - q + context].split())
    return f"{span(before)} -> {span(after)}"


def _replace(root: ast.AST, old: ast.AST, new: ast.AST | None) -> None:
    for parent in ast.walk(root):
        for name, value in ast.iter_fields(parent):
            if isinstance(value, list):
                for i, v in enumerate(value):
                    if v is old:
                        value[i] = new
                        return
            elif value is old:
                setattr(parent, name, new)
                return
    if root is old:
        return
    raise AssertionError("mutated node not found")


# ------------------------------------------------------------------------------ running them


def _function_object(module_name: str, qualname: str) -> types.FunctionType:
    obj: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        raw = obj.__dict__[part] if isinstance(obj, type) else getattr(obj, part)
        obj = raw
    if isinstance(obj, property):
        obj = obj.fget
    if isinstance(obj, staticmethod | classmethod):
        obj = obj.__func__
    if not isinstance(obj, types.FunctionType):
        raise SystemExit(f"mutation: {module_name}.{qualname} is not a plain Python function ({type(obj)})")
    return obj


def _pytest_args(target: Target) -> list[str]:
    return [*target.tests, "-x", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", "-p", "no:randomly",
            "--no-header", "-o", "addopts=--import-mode=importlib", "-W", "ignore"]


def _child(target: Target, mutant: Mutant | None) -> int:
    """Run the target's tests in this (forked) process, with ``mutant`` swapped in."""
    import pytest
    from hypothesis import settings

    settings.register_profile("mutation", database=None, derandomize=True, print_blob=False)
    settings.load_profile("mutation")
    if mutant is not None:
        _function_object(mutant.module, mutant.qualname).__code__ = mutant.code
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    sys.stdout = sys.stderr = io.StringIO()
    return int(pytest.main(_pytest_args(target)))


def run_one(target: Target, mutant: Mutant | None, timeout_s: float) -> str:
    """'killed', 'survived' or 'timeout' ('survived' = the tests pass)."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            code = _child(target, mutant)
        except BaseException:  # noqa: BLE001 - a mutant may break anything; that is a kill
            code = 99
        finally:
            os._exit(code)
    deadline = time.monotonic() + timeout_s
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return "timeout"
        select.select([], [], [], 0.02)
    code = os.waitstatus_to_exitcode(status)
    return "survived" if code == 0 else "killed"


MAX_EXAMPLES = 25
"""Hypothesis examples per property test in a mutant's run (derandomized: the same every run)."""


def _preload(target: Target) -> None:
    """Import and collect the tests once here, so each forked mutant only runs them; property tests
    are capped at MAX_EXAMPLES (most mutants die on the first examples, survivors run them all)."""
    import pytest
    from hypothesis import settings

    saved = sys.stdout
    sys.stdout = io.StringIO()
    try:
        code = pytest.main([*_pytest_args(target), "--collect-only"])
    finally:
        sys.stdout = saved
    if code != 0:
        raise SystemExit(f"mutation: collecting {' '.join(target.tests)} failed (exit {code})")
    for name, module in list(sys.modules.items()):
        if not name.startswith("tests.") or module is None:
            continue
        for value in list(vars(module).values()):
            own = getattr(value, "_hypothesis_internal_use_settings", None)
            if isinstance(own, settings) and own.max_examples > MAX_EXAMPLES:
                value._hypothesis_internal_use_settings = settings(own, max_examples=MAX_EXAMPLES)


def load_config() -> tuple[list[Target], Path, float]:
    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["sanav-mutation"]
    targets = [Target(t["name"], t["module"], tuple(t["functions"]), tuple(t["tests"])) for t in data["target"]]
    return targets, REPO / data["equivalents"], float(data.get("fail_under", 0.0))


def load_equivalents(path: Path) -> dict[str, str]:
    """``| `id` | mutant | reason |`` rows of the equivalents page."""
    out = {}
    for line in path.read_text().splitlines() if path.exists() else []:
        m = re.match(r"^\|\s*`([0-9a-f]{10})`\s*\|(.*)\|(.*)\|\s*$", line)
        if m:
            out[m.group(1)] = m.group(3).strip()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("targets", nargs="*", help="target names (default: all)")
    ap.add_argument("--list", action="store_true", help="list the mutants, run nothing")
    ap.add_argument("--only", action="append", default=[], help="run only these mutant ids")
    args = ap.parse_args(argv)
    os.chdir(REPO)
    sys.path.insert(0, str(REPO))
    targets, eq_path, fail_under = load_config()
    unknown = set(args.targets) - {t.name for t in targets}
    if unknown:
        ap.error(f"unknown target(s) {', '.join(sorted(unknown))}; known: {', '.join(t.name for t in targets)}")
    chosen = [t for t in targets if not args.targets or t.name in args.targets]
    equivalents = load_equivalents(eq_path)
    from hypothesis import settings

    settings.register_profile("mutation", database=None, derandomize=True, print_blob=False)
    settings.load_profile("mutation")
    outcomes = []
    for target in chosen:
        mutants = make_mutants(target)
        if args.only:
            mutants = [m for m in mutants if m.ident in args.only]
        if args.list:
            for m in mutants:
                tag = "  (equivalent)" if m.ident in equivalents else ""
                print(f"{m.ident}  {m.module}:{m.line} {m.qualname}: {m.what}{tag}")
            continue
        _preload(target)
        start = time.monotonic()
        if run_one(target, None, 600.0) != "survived":
            raise SystemExit(f"mutation: the tests of {target.name} fail without any mutant: "
                             f"pytest {' '.join(target.tests)}")
        base_s = time.monotonic() - start
        timeout_s = 3.0 * base_s + 5.0
        out = Outcome(target)
        print(f"{target.name}: {len(mutants)} mutants of {len(target.functions)} functions in {target.module} "
              f"(tests {base_s:.1f} s; timeout {timeout_s:.0f} s)", flush=True)
        for k, m in enumerate(mutants, 1):
            if m.ident in equivalents:
                out.equivalent.append(m)
                continue
            result = run_one(target, m, timeout_s)
            getattr(out, result).append(m)
            if result == "survived":
                print(f"  SURVIVED {m.ident}  {m.module}:{m.line} {m.qualname}: {m.what}", flush=True)
            if k % 50 == 0:
                print(f"  ... {k}/{len(mutants)}", flush=True)
        out.seconds = time.monotonic() - start
        outcomes.append(out)
        print(f"{target.name}: {_line(out)}", flush=True)
    if args.list or not outcomes:
        return 0
    print("\ntarget        mutants  killed  timeout  equivalent  survived  score")
    for o in outcomes:
        print(f"{o.target.name:<13} {o.total:>7} {len(o.killed):>7} {len(o.timeout):>8} {len(o.equivalent):>11} "
              f"{len(o.survived):>9}  {o.score:5.1f} %")
    killed = sum(len(o.killed) + len(o.timeout) for o in outcomes)
    live = sum(len(o.killed) + len(o.timeout) + len(o.survived) for o in outcomes)
    total = sum(o.total for o in outcomes)
    score = 100.0 * killed / live if live else 100.0
    print(f"all           {total:>7}  killed {killed} of {live} non-equivalent mutants: {score:.1f} %")
    return 1 if score < fail_under else 0


def _line(o: Outcome) -> str:
    return (f"{len(o.killed) + len(o.timeout)} killed ({len(o.timeout)} by timeout), {len(o.survived)} survived, "
            f"{len(o.equivalent)} equivalent: {o.score:.1f} % in {o.seconds:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
