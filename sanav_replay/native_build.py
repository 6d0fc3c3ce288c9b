"""Where the native builds made at install time live, and how one is put in place.

Two builds exist: the planner kernels (:mod:`sanav_replay.planning.kernels`, numba.pycc) and
the JPEG region decoder (:mod:`sanav_replay.vision.jpeg`, a C file against libjpeg). Each is
looked for in a folder of the package, then in the user cache; a build's file name carries a
hash of what it was built from, so a stale one is never loaded.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from sanav_replay.errors import UsageError


def build_dirs(package_dir: Path, kind: str) -> tuple[Path, Path]:
    """(the package's folder, the user cache's ``sanav-replay/<kind>``), in look-up order."""
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sanav-replay" / kind
    return package_dir, cache


def writable_build_dir(dirs: tuple[Path, ...]) -> Path:
    """The first of ``dirs`` this process can write a file in (created if need be)."""
    for folder in dirs:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=folder):
                return folder
        except OSError:
            continue
    raise OSError(f"none of {', '.join(map(str, dirs))} is writable")


def install_build(built: Path, target: Path, stale_glob: str) -> Path:
    """Put ``built`` into the folder ``target`` under its own name and remove the other files
    matching ``stale_glob`` there (older builds); returns the installed path.

    Copied beside the target, then renamed: atomic (a loading process sees all or nothing) even
    when ``built`` is on another file system, where a rename across would fail."""
    target.mkdir(parents=True, exist_ok=True)
    final = target / built.name
    partial = target / f".{built.name}.part"
    shutil.copyfile(built, partial)
    os.replace(partial, final)
    for old in target.glob(stale_glob):
        if old != final:
            old.unlink(missing_ok=True)
    return final


def env_mode(variable: str, modes: tuple[str, ...], *, what: str, hint: str) -> str:
    """The value of the switch ``variable`` (one of ``modes``; unset or empty: the first),
    or a UsageError "``variable``='value' is not ``what``"."""
    value = os.environ.get(variable, modes[0]).strip().lower() or modes[0]
    if value not in modes:
        raise UsageError(f"{variable}={value!r} is not {what}", hint=hint)
    return value
