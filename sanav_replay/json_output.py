"""Machine-readable output of the ``sanav`` commands: one JSON writer, one error object, the schemas.

Every command that reports takes ``--json`` and prints one JSON document on stdout with typed
values (numbers are numbers, NaN/inf are ``null``, paths are strings). Its shape is documented
by ``sanav_replay/schemas/<command>.json`` (JSON Schema 2020-12), and a failing command in
``--json`` mode prints the error object ``{"error", "hint", "exit_code"}`` (schema ``error.json``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from collections.abc import Mapping
from importlib import resources
from typing import Any, TextIO

from sanav_replay.errors import SanavError


def jsonable(obj: Any) -> Any:
    """Plain JSON data from dataclasses, mappings, sequences, numpy values and paths; NaN/inf -> None."""
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [jsonable(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    item = getattr(obj, "item", None)  # numpy scalars
    if callable(item) and getattr(obj, "ndim", 1) == 0:
        return jsonable(item())
    tolist = getattr(obj, "tolist", None)  # numpy arrays
    if callable(tolist):
        return jsonable(tolist())
    return str(obj)


def print_json(data: Any, *, file: TextIO | None = None) -> None:
    """Write ``data`` as one indented JSON document and a newline (stdout by default)."""
    out = sys.stdout if file is None else file
    json.dump(jsonable(data), out, indent=2, allow_nan=False)
    out.write("\n")
    out.flush()


def error_object(err: SanavError) -> dict[str, Any]:
    """The JSON form of an error: what is wrong, what to do, the exit code."""
    return {"error": err.what, "hint": err.hint, "exit_code": err.exit_code}


def schema(command: str) -> dict[str, Any]:
    """The JSON Schema of ``sanav <command> --json`` (``error`` for the error object)."""
    name = command.replace(" ", "_").replace("-", "_")
    text = (resources.files("sanav_replay") / "schemas" / f"{name}.json").read_text()
    return json.loads(text)  # type: ignore[no-any-return]


def schema_names() -> list[str]:
    """The commands that have a schema (file stems under sanav_replay/schemas/)."""
    folder = resources.files("sanav_replay") / "schemas"
    return sorted(p.name.removesuffix(".json") for p in folder.iterdir() if p.name.endswith(".json"))
