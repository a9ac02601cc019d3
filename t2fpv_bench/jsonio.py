"""Strict JSON: values made JSON-ready, atomic writes, reads."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

from t2fpv_bench.atomic import write_bytes_atomic


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars/arrays as Python values, paths as strings and non-finite
    floats as None (recursively), so that strict JSON (``allow_nan=False``) can hold it."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def dumps(obj: Any, indent: int | None = 2, sort_keys: bool = False) -> str:
    """Strict JSON text of ``obj`` (see :func:`jsonable`)."""
    return json.dumps(jsonable(obj), indent=indent, sort_keys=sort_keys, allow_nan=False)


def write_json_atomic(obj: Any, path: Path) -> None:
    """Write ``obj`` as indented JSON to a temporary sibling, then rename it into place."""
    write_bytes_atomic(Path(path), (dumps(obj) + "\n").encode("utf-8"))


def read_json(path: Path) -> Any:
    """Read a strict JSON file: ``NaN``, ``Infinity`` and numbers too large for a float
    (``1e999``) are refused (``ValueError`` naming the token)."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh, parse_constant=_refuse_constant, parse_float=_finite_float)


def _refuse_constant(token: str) -> Any:
    raise ValueError(f"{token} is not a finite number (strict JSON holds none)")


def _finite_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise ValueError(f"{token} is not a finite number (too large for a float)")
    return value


def nonfinite_path(obj: Any, where: str = "") -> str | None:
    """The path (``a/0/b``) of the first non-finite float in ``obj``, or None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (where or "(top level)")
    if isinstance(obj, dict):
        items: Any = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    else:
        return None
    for k, v in items:
        found = nonfinite_path(v, f"{where}/{k}".lstrip("/"))
        if found:
            return found
    return None


def plain(value: Any) -> Any:
    """``value`` as plain JSON data (what writing and reading it back gives; unknown objects
    become their ``str``)."""
    return json.loads(json.dumps(value, default=str))


def content_sha256(value: Any) -> str:
    """sha256 (hex) of ``value``'s canonical JSON (sorted keys): a fingerprint of a
    configuration."""
    return hashlib.sha256(json.dumps(plain(value), sort_keys=True).encode()).hexdigest()


def schema_problem(obj: Any, schema: dict[str, Any]) -> str | None:
    """``field <path>: <message>`` for the first place (in path order) where ``obj`` breaks
    the JSON Schema ``schema`` (draft 2020-12, formats checked; every number must be finite),
    or None when it conforms."""
    import jsonschema

    bad = nonfinite_path(obj)
    if bad:
        return f"field {bad}: not a finite number"

    validator = jsonschema.Draft202012Validator(
        schema, format_checker=jsonschema.Draft202012Validator.FORMAT_CHECKER)
    errors = sorted(validator.iter_errors(obj), key=lambda e: [str(p) for p in e.absolute_path])
    if not errors:
        return None
    err = errors[0]
    path = "/".join(str(p) for p in err.absolute_path) or "(top level)"
    return f"field {path}: {err.message}"
