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


#: Deepest nesting of arrays and objects a JSON text may have: t2fpv-bench's own files nest
#: fewer than 10 levels; a deeper text is refused before parsing (the parser recurses).
MAX_JSON_DEPTH = 100
#: Largest JSON text read (bytes): t2fpv-bench's own files are well under a megabyte.
MAX_JSON_BYTES = 64 * 1024 * 1024


class JSONBoundError(ValueError):
    """A JSON text is larger or nested deeper than the bound of a t2fpv-bench JSON file."""


def read_json(path: Path, max_bytes: int | None = None) -> Any:
    """Read a strict JSON file; one larger than ``max_bytes`` (default :data:`MAX_JSON_BYTES`)
    or nested deeper than :data:`MAX_JSON_DEPTH` raises :class:`JSONBoundError` (a
    ``ValueError``) before it is parsed, as malformed JSON raises ``ValueError``; ``NaN``,
    ``Infinity`` and numbers too large for a float (``1e999``) are refused (``ValueError``
    naming the token)."""
    path = Path(path)
    limit = MAX_JSON_BYTES if max_bytes is None else int(max_bytes)
    size = path.stat().st_size
    if size > limit:
        raise JSONBoundError(f"{size} bytes, larger than the {limit}-byte bound of a "
                             "t2fpv-bench JSON file")
    return loads_bounded(path.read_bytes().decode("utf-8"), limit)


def json_depth(text: str | bytes) -> int:
    """The deepest nesting of arrays and objects in JSON ``text`` (brackets inside strings
    do not count), without parsing it."""
    import re

    import numpy as np

    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    bare = np.frombuffer(re.sub(rb'"(?:[^"\\]|\\.)*"', b'""', data), dtype=np.uint8)
    step = (np.isin(bare, (ord("["), ord("{"))).astype(np.int64)
            - np.isin(bare, (ord("]"), ord("}"))))
    return int(np.cumsum(step).max(initial=0))


def loads_bounded(text: str | bytes, max_bytes: int | None = None) -> Any:
    """Strict ``json.loads(text)`` (no non-finite numbers, see :func:`read_json`) after
    checking it against :data:`MAX_JSON_BYTES` (or ``max_bytes``) and :data:`MAX_JSON_DEPTH`;
    :class:`JSONBoundError` when it is over either bound, the parser's ``ValueError`` when it
    is not JSON."""
    limit = MAX_JSON_BYTES if max_bytes is None else int(max_bytes)
    size = len(text.encode("utf-8")) if isinstance(text, str) else len(text)
    if size > limit:
        raise JSONBoundError(f"{size} bytes, larger than the {limit}-byte bound of a "
                             "t2fpv-bench JSON file")
    opening = text.count("[") + text.count("{") if isinstance(text, str) else \
        text.count(b"[") + text.count(b"{")
    depth = json_depth(text) if opening > MAX_JSON_DEPTH else opening  # no scan when few
    if depth > MAX_JSON_DEPTH:
        raise JSONBoundError(f"nested {depth} levels deep, deeper than the {MAX_JSON_DEPTH} "
                             "levels a t2fpv-bench JSON file may have")
    return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)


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
