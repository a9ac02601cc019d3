"""The dataset identity: ``content_hash`` as docs/dataset-format.md defines it, and checked."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from t2fpv_bench.cli import main
from t2fpv_bench.dataset import Dataset, read_manifest
from t2fpv_bench.dataset.format import MANIFEST, canonical_hash
from t2fpv_bench.errors import DatasetError


def test_content_hash_is_the_documented_canonical_json() -> None:
    # docs/dataset-format.md: sha256 of json.dumps(files, sort_keys=True, separators=(",", ":"))
    files = {"zara2/test.npz": "b" * 64, "eth/test.npz": "a" * 64}
    text = '{"eth/test.npz":"' + "a" * 64 + '","zara2/test.npz":"' + "b" * 64 + '"}'
    assert canonical_hash(files) == hashlib.sha256(text.encode("utf-8")).hexdigest()
    assert canonical_hash(dict(reversed(list(files.items())))) == canonical_hash(files)


def test_built_manifest_hash_follows_the_doc(tiny_ds: Path) -> None:
    # docs/dataset-format.md (format 2): the canonical JSON of the manifest without
    # content_hash, raw_files, package_version and environment
    manifest = json.loads((tiny_ds / MANIFEST).read_text())
    assert manifest["format_version"] == 2
    covered = {k: v for k, v in manifest.items()
               if k not in ("content_hash", "raw_files", "package_version", "environment")}
    assert {"source", "seed", "params", "raw_values", "files", "stats"} <= set(covered)
    text = json.dumps(covered, sort_keys=True, separators=(",", ":"))
    assert manifest["content_hash"] == hashlib.sha256(text.encode()).hexdigest()
    assert Dataset.open(tiny_ds).content_hash == manifest["content_hash"]


def test_manifest_records_the_libraries_it_was_built_with_outside_the_hash(
        tiny_ds: Path, tmp_path: Path) -> None:
    # catches: the environment left out of the manifest (a hash that differs between machines
    # could not be traced to a library), or hashed (the same data built with another scipy
    # release would get another identity, and editing the record would break the dataset)
    import platform

    import numpy
    import scipy

    manifest = json.loads((tiny_ds / MANIFEST).read_text())
    env = manifest["environment"]
    assert env["python"] == platform.python_version()
    assert (env["numpy"], env["scipy"]) == (numpy.__version__, scipy.__version__)
    assert {"trimesh", "filterpy"} <= set(env)
    root = tmp_path / "ds"
    shutil.copytree(tiny_ds, root)
    manifest["environment"] = {"python": "3.0", "numpy": "0.1"}
    (root / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    assert Dataset.open(root).content_hash == Dataset.open(tiny_ds).content_hash


def test_manifest_whose_content_hash_does_not_match_is_refused(tiny_ds: Path, tmp_path: Path,
                                                               capsys) -> None:
    root = tmp_path / "ds"
    shutil.copytree(tiny_ds, root)
    manifest = json.loads((root / MANIFEST).read_text())
    real = manifest["content_hash"]
    manifest["content_hash"] = "0" * 64  # every file still matches its listed sha256
    (root / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    with pytest.raises(DatasetError) as exc:
        read_manifest(root)
    assert str(exc.value) == (f"{root / MANIFEST}: content_hash does not match the "
                              "manifest's data fields (files, source, seed, params, raw_values, "
                              "stats, ...); the manifest or the files were edited")
    with pytest.raises(DatasetError, match="content_hash does not match"):
        Dataset.open(root)
    rc = main(["stats", str(root)])
    out = capsys.readouterr()
    assert rc == 2 and out.out == "" and out.err.count("\n") == 1
    assert "content_hash does not match" in out.err
    # a listed file hash edited consistently with nothing else: also a mismatch
    manifest["content_hash"] = real
    manifest["files"]["eth/test.npz"] = "f" * 64
    (root / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    with pytest.raises(DatasetError, match="content_hash does not match"):
        read_manifest(root)
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file() and p.name != MANIFEST} \
        == {p: b for p, b in before.items() if p.name != MANIFEST}
