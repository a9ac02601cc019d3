"""Byte-deterministic ``.npz`` files, and a reader that checks every member before allocating.

``numpy.savez`` stamps every zip member with the current time, so two identical builds would
differ in bytes.  :func:`write_npz` writes the same layout as ``numpy.savez`` (an uncompressed
zip of ``<name>.npy`` members, written by ``numpy.lib.format``) with a fixed timestamp, members in
the given order; ``numpy.load`` reads it as usual.

:func:`read_npz` reads any ``numpy.savez`` / ``savez_compressed`` file without trusting it: every
member's ``.npy`` header is read first (:func:`inspect_npz`) and must be a plain numpy header
(at most :data:`MAX_HEADER_BYTES`), declare a non-object dtype and a shape whose data size is
exactly what the member stores, fit the size bound, and (when asked) match the expected
dtype and trailing shape; only then is any array allocated.  Problems raise :class:`NpzError`
(a ``ValueError``) with one line naming the member and what was expected.
"""

from __future__ import annotations

import io
import math
import struct
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from t2fpv_bench.atomic import atomic_path

_EPOCH = (1980, 1, 1, 0, 0, 0)
#: Largest ``.npy`` header accepted (numpy's own safe default; ours are < 200 bytes).
MAX_HEADER_BYTES = 10_000
#: Default bound on the unpacked size of an ``.npz`` (sum of its members): 4 GiB.
MAX_BYTES = 4 * 1024**3
#: An expected layout: array name -> (dtype, trailing shape).  The dtype is a numpy dtype name,
#: ``"str"`` for any unicode string (``<U``), or a tuple of accepted dtype names; the array has
#: ``1 + len(trailing shape)`` dimensions.
Layout = Mapping[str, tuple[str | tuple[str, ...], tuple[int, ...]]]


class NpzError(ValueError):
    """An ``.npz`` member that is not a plain, well-formed, bounded numpy array."""


@dataclass(frozen=True)
class Member:
    """What one ``.npz`` member declares, read from its header only."""

    name: str  # array name (member name without ".npy")
    shape: tuple[int, ...]
    dtype: np.dtype
    fortran: bool
    nbytes: int  # declared data size: prod(shape) * itemsize
    data_offset: int | None  # offset of the data in the file (uncompressed members), else None
    header_bytes: int  # length of the member's .npy magic + header


def write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` atomically (temp file + os.replace); no object arrays."""
    with (
        atomic_path(path) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf,
    ):
        for name, value in arrays.items():
            arr = np.ascontiguousarray(value)
            if arr.dtype.hasobject:
                raise TypeError(f"array {name!r} has an object dtype; not allowed in npz")
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)


def inspect_npz(path: str | Path, max_bytes: int = MAX_BYTES,
                layout: Layout | None = None) -> dict[str, Member]:
    """Return ``{name: Member}`` of every member of an ``.npz``, reading headers only.

    Raises :class:`NpzError` when a member is not ``<name>.npy``, is encrypted, has an
    oversized or malformed header, declares an object dtype, declares a data size other than
    what it stores, or the members unpack to more than ``max_bytes``; with ``layout``, when a
    listed member has another dtype or trailing shape (members absent from ``layout``, and
    layout names absent from the file, are left to the caller).  ``zipfile.BadZipFile`` and
    ``OSError`` pass through.
    """
    path = Path(path)
    members: dict[str, Member] = {}
    file_size = path.stat().st_size
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
        unpacked = sum(i.file_size for i in infos)
        if unpacked > max_bytes:
            raise NpzError(f"members unpack to {unpacked} bytes, larger than the "
                           f"{max_bytes}-byte bound")
        with open(path, "rb") as raw:
            for info in infos:
                member = _inspect_member(zf, raw, info, file_size)
                if member.name in members:
                    raise NpzError(f"member {info.filename!r} appears twice")
                if layout is not None and member.name in layout:
                    _check_layout(member, *layout[member.name])
                members[member.name] = member
    return members


def read_npz(path: str | Path, max_bytes: int = MAX_BYTES,
             layout: Layout | None = None, names: list[str] | None = None
             ) -> dict[str, np.ndarray]:
    """Read the arrays of an ``.npz`` (every one, or ``names``), after :func:`inspect_npz`
    has checked every member's header against the bound and ``layout``.

    Uncompressed members are read straight from the file (one ``np.fromfile`` each); a member
    whose data ends early raises :class:`NpzError`.
    """
    path = Path(path)
    members = inspect_npz(path, max_bytes, layout)
    wanted = list(members) if names is None else names
    out: dict[str, np.ndarray] = {}
    with zipfile.ZipFile(path) as zf, open(path, "rb") as raw:
        for name in wanted:
            m = members[name]
            count = m.nbytes // m.dtype.itemsize if m.dtype.itemsize else math.prod(m.shape)
            if m.data_offset is not None:
                raw.seek(m.data_offset)
                arr = np.fromfile(raw, dtype=m.dtype, count=count)
            else:
                with zf.open(f"{name}.npy") as fh:
                    fh.read(m.header_bytes)
                    data = fh.read(m.nbytes)
                n = len(data) // m.dtype.itemsize if m.dtype.itemsize else count
                arr = np.frombuffer(data, dtype=m.dtype, count=n).copy()
            if arr.size != count:
                raise NpzError(f"member '{name}.npy' is truncated: {arr.size} of {count} "
                               "values present")
            out[name] = arr.reshape(m.shape, order="F" if m.fortran else "C")
    return out


def _inspect_member(zf: zipfile.ZipFile, raw: io.BufferedReader, info: zipfile.ZipInfo,
                    file_size: int) -> Member:
    fname = info.filename
    if not fname.endswith(".npy") or "/" in fname:
        raise NpzError(f"member {fname!r} is not a '<name>.npy' array")
    if info.flag_bits & 0x1:
        raise NpzError(f"member {fname!r} is encrypted")
    with zf.open(info) as fh:
        prefix = fh.read(12)
        if len(prefix) < 10 or prefix[:6] != b"\x93NUMPY":
            raise NpzError(f"member {fname!r} is not a .npy array (no numpy magic string)")
        major = prefix[6]
        if major == 1:
            hlen, start = struct.unpack("<H", prefix[8:10])[0], 10
        elif major in (2, 3) and len(prefix) == 12:
            hlen, start = struct.unpack("<I", prefix[8:12])[0], 12
        else:
            raise NpzError(f"member {fname!r} has unsupported .npy version {major}.{prefix[7]}")
        if hlen > MAX_HEADER_BYTES:
            raise NpzError(
                f"member {fname!r} has a {hlen}-byte .npy header, more than the "
                f"{MAX_HEADER_BYTES} bytes a numpy header takes: forged or corrupted"
            )
        header = prefix + fh.read(start + hlen - len(prefix))
    if len(header) != start + hlen:
        raise NpzError(f"member {fname!r} ends inside its .npy header")
    try:
        buf = io.BytesIO(header)
        np.lib.format.read_magic(buf)
        read = (np.lib.format.read_array_header_1_0 if major == 1
                else np.lib.format.read_array_header_2_0)
        shape, fortran, dtype = read(buf, max_header_size=MAX_HEADER_BYTES + 1)
    except (ValueError, SyntaxError, TypeError) as exc:
        raise NpzError(f"member {fname!r} has a malformed .npy header "
                       f"({str(exc).splitlines()[0]})") from None
    if any(d < 0 for d in shape):
        raise NpzError(f"member {fname!r} has a malformed .npy header (shape {tuple(shape)} "
                       "has a negative dimension)")
    if dtype.hasobject:
        raise NpzError(f"member {fname!r} holds object (pickled) arrays; expected plain "
                       "numeric, bool and <U arrays")
    nbytes = math.prod(shape) * dtype.itemsize
    stored = info.file_size - len(header)
    if nbytes != stored:
        raise NpzError(
            f"member {fname!r} declares shape {tuple(shape)} of {dtype.str} ({nbytes} bytes) "
            f"but holds {stored} bytes of data"
        )
    offset = None
    if info.compress_type == zipfile.ZIP_STORED:
        offset = _data_offset(raw, info) + len(header)
        if offset + nbytes > file_size:
            raise NpzError(f"member {fname!r} is truncated: its data runs past the end of "
                           "the file")
    return Member(fname[:-4], tuple(shape), dtype, bool(fortran), nbytes, offset, len(header))


def _data_offset(raw: io.BufferedReader, info: zipfile.ZipInfo) -> int:
    """Offset in the file of an uncompressed member's first byte (past its local header)."""
    raw.seek(info.header_offset)
    local = raw.read(30)
    if len(local) != 30 or local[:4] != b"PK\x03\x04":
        raise NpzError(f"member {info.filename!r} has a bad zip local header")
    name_len, extra_len = struct.unpack("<HH", local[26:30])
    return info.header_offset + 30 + name_len + extra_len


def _check_layout(m: Member, dtype: str | tuple[str, ...], tail: tuple[int, ...]) -> None:
    accepted = (dtype,) if isinstance(dtype, str) else dtype
    ok = any(m.dtype.kind == "U" if d == "str" else m.dtype == np.dtype(d) for d in accepted)
    if not ok or len(m.shape) != 1 + len(tail) or tuple(m.shape[1:]) != tuple(tail):
        want = " or ".join("<U" if d == "str" else d for d in accepted)
        dims = "".join(f", {d}" for d in tail)
        raise NpzError(
            f"member '{m.name}.npy' declares {m.dtype.str} {list(m.shape)}, expected {want} "
            f"[N{dims}]"
        )
