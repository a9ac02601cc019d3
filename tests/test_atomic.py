"""Atomic writes: any legal file name works (the hidden temporary sibling never goes over the
255-byte name limit), and an error names the file asked for, never the temporary."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from t2fpv_bench.atomic import atomic_path, temp_sibling, write_bytes_atomic
from t2fpv_bench.errors import os_error_line
from t2fpv_bench.jsonio import read_json, write_json_atomic

NAME_MAX = os.pathconf("/", "PC_NAME_MAX") if hasattr(os, "pathconf") else 255


@pytest.mark.parametrize("length", [241, 250, 255])
def test_names_up_to_the_limit_are_written(tmp_path: Path, length: int) -> None:
    path = tmp_path / ("n" * (length - 5) + ".json")
    assert len(path.name) == length <= NAME_MAX
    write_json_atomic({"a": 1}, path)
    assert read_json(path) == {"a": 1} and os.listdir(tmp_path) == [path.name]
    wide = tmp_path / ("é" * 125 + ".bin")  # 255 bytes in UTF-8
    write_bytes_atomic(wide, b"x")
    assert wide.read_bytes() == b"x"
    assert len(temp_sibling(wide).name.encode()) < 100


def test_temporary_siblings_never_collide(tmp_path: Path) -> None:
    names = {temp_sibling(tmp_path / "a.json").name for _ in range(3)}
    assert len(names) == 3 and all(n.startswith(".a.json.tmp-") for n in names)


def test_an_error_names_the_target_not_the_temporary(tmp_path: Path) -> None:
    target = tmp_path / ("d" * 250)
    target.mkdir()  # the rename onto a directory fails
    with pytest.raises(OSError) as info:
        write_bytes_atomic(target, b"x")
    line = os_error_line(info.value)
    assert line.startswith(str(target)) and ".tmp-" not in line
    assert os.listdir(tmp_path) == [target.name]  # nothing left behind
    with pytest.raises(OSError) as info, atomic_path(tmp_path / "f.json") as tmp:
        open(tmp / "below-a-file", "w")  # the writer's own error about the temporary
    assert ".tmp-" not in os_error_line(info.value)
    assert os.listdir(tmp_path) == [target.name]
