"""The planners' compiled kernels: built ahead of time when possible, else numba's JIT.

The inner loops of the planners (the rasters and polygon distances of ``grid``, the A* of
``astar`` and ``shape_aware``, the any-angle search of ``anyangle``) are numba nopython
functions. Loading numba costs every process ~0.5 s before its first kernel runs (measured on
the 2-core CI machine: ``import numba`` 0.16 s, its first kernel from the on-disk cache 0.32 s,
mostly target-context set-up that imports ``scipy.linalg``, then ~7 ms per kernel) — more than
the whole rest of a short replay's first frame. So:

* :func:`kernel` marks a function as a kernel and gives the numba signature it is exported
  with; marking imports nothing.
* ``python -m sanav_replay.planning.kernels`` (``make`` runs it after installing) compiles every
  exported kernel ahead of time with ``numba.pycc`` into one extension module. Its file name
  carries a hash of the kernel sources and of the numba, NumPy and Python versions, so a build
  that does not match the code is never loaded.
* :func:`compiled` gives the callable to use: the ahead-of-time function when the build is
  there, else numba's JIT dispatcher (``cache=True``, made for every kernel at first use).
  ``SANAV_KERNELS=jit`` forces the JIT; ``SANAV_KERNELS=aot`` makes a missing build an error.

Both are the same LLVM compilation of the same source without fast-math, so their results are
identical bit for bit (tests/planning/test_kernels.py compares them on random inputs and on a
replay).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
import sysconfig
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

from sanav_replay.errors import UsageError
from sanav_replay.native_build import build_dirs as native_build_dirs
from sanav_replay.native_build import env_mode, install_build, writable_build_dir

F = TypeVar("F", bound=Callable[..., Any])

KERNEL_MODULES = ("grid", "astar", "shape_aware", "anyangle")
"""The modules of ``sanav_replay.planning`` that define kernels."""

MODE_ENV = "SANAV_KERNELS"
"""Environment variable: ``auto`` (default: ahead of time if built, else JIT), ``jit`` or ``aot``."""

MODES = ("auto", "jit", "aot")
PACKAGE_BUILD_DIR = Path(__file__).resolve().parent / "_aot"
BUILD_PREFIX = "planner_kernels_"
"""Start of a build's module (and file) name; the rest is :func:`build_name`'s hash."""


@dataclass(frozen=True)
class _Kernel:
    fn: Callable[..., Any]
    signature: str | None
    """numba signature the kernel is exported with (None: only called from other kernels)."""
    inline: bool


_KERNELS: dict[str, _Kernel] = {}
"""Every marked kernel by its export name (``module__function``)."""
_IMPL: dict[Callable[..., Any], Callable[..., Any]] = {}
"""What :func:`compiled` returns, by the function it was asked for."""
_AOT: list[ModuleType | None] = []
"""The loaded ahead-of-time module, once looked for (empty: not yet)."""
_JIT: dict[str, Callable[..., Any]] = {}
"""numba dispatchers of every kernel by export name, once :func:`jit_all` has made them."""
_LOAD_ERRORS: list[str] = []
"""Builds that matched the code by name but did not load (said when SANAV_KERNELS=aot)."""


class KernelBuildMissing(UsageError):
    """SANAV_KERNELS=aot and no build matching the code was found."""


def kernel(signature: str | None = None, *, inline: bool = False) -> Callable[[F], F]:
    """Mark a numba nopython kernel. ``signature`` (numba syntax, e.g.
    ``"float64(float64[:, ::1], int64)"``) exports it for calls from Python; kernels only called
    by other kernels have none. ``inline``: numba inlines it into its callers."""

    def mark(fn: F) -> F:
        _KERNELS[export_name(fn)] = _Kernel(fn, signature, inline)
        return fn

    return mark


def export_name(fn: Callable[..., Any]) -> str:
    py_func = getattr(fn, "py_func", fn)
    return f"{py_func.__module__.rsplit('.', 1)[-1]}__{py_func.__name__}"


def compiled(fn: F) -> F:
    """The compiled form of the marked kernel ``fn`` (ahead of time if built, else JIT)."""
    impl = _IMPL.get(fn)
    if impl is None:
        impl = _resolve(fn)
    return impl  # type: ignore[return-value]


def mode() -> str:
    return env_mode(MODE_ENV, MODES, what="a kernel mode", hint=f"use one of {', '.join(MODES)}")


def _resolve(fn: Callable[..., Any]) -> Callable[..., Any]:
    name = export_name(fn)
    how = mode()
    if how != "jit":
        aot = _load_aot()
        if aot is not None and hasattr(aot, name):
            _IMPL[fn] = getattr(aot, name)
            return _IMPL[fn]
        if how == "aot":
            found = f"{_LOAD_ERRORS[-1]}" if _LOAD_ERRORS else (
                f"{build_name()}{_ext_suffix()} is in neither {' nor '.join(map(str, build_dirs()))}")
            raise KernelBuildMissing(
                f"{MODE_ENV}=aot but no ahead-of-time build of the planner kernels matches this code ({found})",
                hint="run: python -m sanav_replay.planning.kernels (needs a C compiler), or unset " + MODE_ENV)
    jitted = jit_all()
    _IMPL[fn] = jitted[name]
    return _IMPL[fn]


# ------------------------------------------------------------------------------ JIT
def jit_all() -> dict[str, Callable[..., Any]]:
    """numba dispatchers for every kernel, by export name. The first call imports numba and
    rebinds the kernels' names in their modules to the dispatchers, so that kernels calling
    kernels are compiled together."""
    if _JIT:
        return _JIT
    for module in KERNEL_MODULES:
        importlib.import_module(f"{__package__}.{module}")
    from numba import njit

    raw_to_jit: dict[Callable[..., Any], Callable[..., Any]] = {}
    for name, k in _KERNELS.items():
        disp: Callable[..., Any] = njit(cache=True, inline="always" if k.inline else "never")(k.fn)
        _JIT[name] = disp
        raw_to_jit[k.fn] = disp
    for module in KERNEL_MODULES:
        mod = sys.modules[f"{__package__}.{module}"]
        for attr, value in list(vars(mod).items()):
            if callable(value) and value in raw_to_jit:
                setattr(mod, attr, raw_to_jit[value])
    for raw, jitted in raw_to_jit.items():
        _IMPL.setdefault(raw, jitted)
        _IMPL[jitted] = jitted
    return _JIT


# ------------------------------------------------------------------------------ ahead of time
def _ext_suffix() -> str:
    return str(sysconfig.get_config_var("EXT_SUFFIX") or ".so")


def build_name(source_dir: Path | None = None) -> str:
    """Module name of the build matching this code: a hash of the kernel sources (in
    ``source_dir``, default this package) and of the numba, NumPy and Python versions (read from
    files: numba itself is not imported)."""
    h = hashlib.sha256()
    here = source_dir if source_dir is not None else Path(__file__).resolve().parent
    for module in ("kernels", *KERNEL_MODULES):
        h.update((here / f"{module}.py").read_bytes())
    for package, version_file in (("numba", "_version.py"), ("numpy", "version.py")):
        spec = importlib.util.find_spec(package)
        if spec is not None and spec.origin is not None:
            path = Path(spec.origin).parent / version_file
            h.update(path.read_bytes() if path.exists() else b"?")
    h.update(sys.version.encode())
    return f"{BUILD_PREFIX}{h.hexdigest()[:16]}"


def build_dirs() -> tuple[Path, ...]:
    """Where builds are looked for: the package's ``_aot`` folder, then the user cache."""
    return native_build_dirs(PACKAGE_BUILD_DIR, "kernels")


def _load_aot() -> ModuleType | None:
    if _AOT:
        return _AOT[0]
    module: ModuleType | None = None
    name = build_name()
    for folder in build_dirs():
        path = folder / f"{name}{_ext_suffix()}"
        if path.is_file():
            try:
                spec = importlib.util.spec_from_file_location(name, path)
                if spec is None or spec.loader is None:
                    continue
                loaded = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(loaded)
            except Exception as err:  # noqa: BLE001 - a damaged or foreign build: the JIT still works
                _LOAD_ERRORS.append(f"{path}: {type(err).__name__}: {err}")
                continue
            module = loaded
            break
    _AOT.append(module)
    return module


def build(out_dir: Path | None = None, *, verbose: bool = False) -> Path:
    """Compile every exported kernel into one extension module in ``out_dir`` (default: the
    package's ``_aot`` folder if writable, else the user cache); returns its path. Older builds
    in that folder are removed. Needs a C compiler and the Python headers."""
    import warnings

    from numba.core.errors import NumbaPendingDeprecationWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        from numba.pycc import CC

    jit_all()  # kernels called by kernels must be dispatchers when pycc compiles their callers
    target = out_dir if out_dir is not None else writable_build_dir(build_dirs())
    name = build_name()
    with tempfile.TemporaryDirectory(prefix="sanav-kernels-") as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        cc.verbose = verbose
        for export, k in sorted(_KERNELS.items()):
            if k.signature is not None:
                cc.export(export, k.signature)(k.fn)
        cc.compile()
        return install_build(Path(tmp) / f"{name}{_ext_suffix()}", target, f"{BUILD_PREFIX}*{_ext_suffix()}")


def status() -> str:
    """One line: how the kernels run in this environment."""
    how = mode()
    if how == "jit":
        return f"numba JIT ({MODE_ENV}=jit)"
    if _load_aot() is not None:
        return f"compiled ahead of time ({build_name()})"
    why = f"the build does not load: {_LOAD_ERRORS[-1]}" if _LOAD_ERRORS else "no build matches this code"
    return f"numba JIT ({why}; build: python -m sanav_replay.planning.kernels)"


def jit_is_cold(cache_dir: Path | None = None) -> bool:
    """True when this process will compile the kernels with numba's JIT from nothing (~20 s): no
    usable ahead-of-time build and no numba cache index in ``cache_dir`` (default: numba's,
    ``__pycache__`` beside the kernel sources) — the first run after installing without a
    compiler, or after editing a kernel."""
    try:
        how = mode()
    except UsageError:
        return False
    if how == "aot" or (how == "auto" and _load_aot() is not None):
        return False
    if cache_dir is None:
        if os.environ.get("NUMBA_CACHE_DIR"):
            return False  # numba caches elsewhere: not worth guessing
        cache_dir = Path(__file__).resolve().parent / "__pycache__"
    return not any(cache_dir.glob("*.nbi"))


def main(argv: list[str] | None = None) -> int:
    import argparse
    import time

    parser = argparse.ArgumentParser(
        prog="python -m sanav_replay.planning.kernels",
        description="Compile the planner kernels ahead of time (numba.pycc), so a process does not load numba.")
    parser.add_argument("--out", type=Path, help="folder for the build (default: the package, else the user cache)")
    parser.add_argument("--check", action="store_true", help="only say whether a matching build is there (exit 1 if not)")
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args(argv)
    if args.check:
        print(f"planner kernels: {status()}")
        return 0 if _load_aot() is not None else 1
    t0 = time.perf_counter()
    try:
        path = build(args.out, verbose=args.verbose)
    except Exception as err:  # noqa: BLE001 - no compiler, no headers: the JIT still works
        why = " ".join(str(err).split())  # one line: compiler errors come with their own line breaks
        print(f"planner kernels not built ahead of time ({type(err).__name__}: {why[:300]}); "
              "numba compiles them at run time instead", file=sys.stderr)
        return 1
    print(f"planner kernels built ahead of time in {time.perf_counter() - t0:.1f} s: {path}")
    return 0


if __name__ == "__main__":  # run as a script: use the package's module, where kernels register
    from sanav_replay.planning.kernels import main as _main

    raise SystemExit(_main())
