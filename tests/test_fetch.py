"""`data fetch` against a loopback HTTP server serving the shared raw copy."""

from __future__ import annotations

import http.server
import json
import threading
from pathlib import Path

import pytest

from t2fpv_bench.cli import main
from t2fpv_bench.errors import RawDataError
from t2fpv_bench.fetch import MANIFEST, fetch
from t2fpv_bench.raw import sha256_file

SMALL = ["eth/val/uni_examples_val.txt", "eth/val/crowds_zara01_val.txt"]


class _Server:
    """Serve ``root`` on 127.0.0.1; ``corrupt`` paths get a flipped byte, ``drop`` paths are cut
    mid-body ``drop[path]`` times before being served whole."""

    def __init__(self, root: Path):
        self.root = root
        self.corrupt: set[str] = set()
        self.drop: dict[str, int] = {}
        self.requests: list[str] = []
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802
                rel = self.path.lstrip("/")
                server.requests.append(rel)
                path = server.root / rel
                if not path.is_file():
                    self.send_error(404)
                    return
                data = path.read_bytes()
                if rel in server.corrupt:
                    data = bytes([data[0] ^ 1]) + data[1:]
                self.send_response(200)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                if server.drop.get(rel, 0) > 0:
                    server.drop[rel] -= 1
                    self.wfile.write(data[: len(data) // 2])
                    self.wfile.flush()
                    self.close_connection = True
                    self.connection.shutdown(2)
                    return
                self.wfile.write(data)

            def log_message(self, *args):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture()
def server(raw_dir):
    s = _Server(raw_dir)
    yield s
    s.close()


def test_manifest_matches_shared_copy(raw_dir):
    assert len(MANIFEST) == 74
    lines = [ln.split() for ln in (raw_dir / "MANIFEST.txt").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    assert {(p, s, int(b)) for s, b, _, p in lines} == set(MANIFEST)


def test_fetch_all_then_resume(server, tmp_path, capsys, raw_dir):
    dest = tmp_path / "raw"
    rc = main(["data", "fetch", "--dest", str(dest), "--base-url", server.url, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["downloaded"] == 74 and out["skipped"] == 0
    for path, sha, size in MANIFEST:
        assert (dest / path).stat().st_size == size
        assert sha256_file(dest / path) == sha
    assert not list(dest.rglob(".*part*"))
    # resume: one file removed, one damaged -> only those two are downloaded again
    (dest / SMALL[0]).unlink()
    (dest / SMALL[1]).write_text("garbage")
    server.requests.clear()
    res = fetch(dest, url=server.url, progress=False)
    assert sorted(res.downloaded) == sorted(SMALL)
    assert len(res.skipped) == 72
    assert sorted(server.requests) == sorted(SMALL)


def test_corrupted_file_is_not_kept(server, tmp_path):
    server.corrupt.add(SMALL[0])
    dest = tmp_path / "raw"
    with pytest.raises(RawDataError) as exc:
        fetch(dest, url=server.url, files=SMALL, progress=False, backoff=0)
    msg = str(exc.value)
    assert SMALL[0] in msg and "sha256 mismatch" in msg and "\n" not in msg
    assert not (dest / SMALL[0]).exists()
    assert not [p for p in dest.rglob("*") if p.is_file() and SMALL[0].split("/")[-1] in p.name]


def test_dropped_connection_is_retried(server, tmp_path):
    server.drop[SMALL[0]] = 1
    dest = tmp_path / "raw"
    res = fetch(dest, url=server.url, files=SMALL, progress=False, backoff=0)
    assert sorted(res.downloaded) == sorted(SMALL)
    assert server.requests.count(SMALL[0]) == 2
    assert sha256_file(dest / SMALL[0]) == dict((p, s) for p, s, _ in MANIFEST)[SMALL[0]]


def test_connection_dropped_every_time_gives_clear_error(server, tmp_path, capsys):
    server.drop[SMALL[0]] = 10
    dest = tmp_path / "raw"
    with pytest.raises(RawDataError) as exc:
        fetch(dest, url=server.url, files=SMALL[:1], progress=False, retries=3, backoff=0)
    assert SMALL[0] in str(exc.value) and "after 3 attempts" in str(exc.value)
    assert server.requests.count(SMALL[0]) == 3
    assert not (dest / SMALL[0]).exists()
    assert not list(dest.rglob(".*part*"))


def test_cli_error_is_one_line(server, tmp_path, capsys, monkeypatch):
    server.corrupt.add(MANIFEST[0][0])
    monkeypatch.setenv("T2FPV_BENCH_FETCH_URL", server.url)
    rc = main(["data", "fetch", "--dest", str(tmp_path / "raw")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err[-1].startswith("t2fpv-bench: error: ") and MANIFEST[0][0] in err[-1]


def _tree(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")) if root.exists() \
        else []


def test_failed_fetch_leaves_no_empty_folder_and_later_commands_say_fetch(
        server, tmp_path, capsys, monkeypatch):
    from t2fpv_bench.raw import cache_root, resolve_raw_dir

    monkeypatch.delenv("T2FPV_BENCH_RAW", raising=False)
    server.drop[MANIFEST[0][0]] = 10  # the very first file never arrives
    with pytest.raises(RawDataError, match="failed after 2 attempts"):
        fetch(url=server.url, progress=False, retries=2, backoff=0)
    assert _tree(cache_root()) == []  # no empty eth/test folder (nor its parents) left behind
    with pytest.raises(RawDataError, match="t2fpv-bench data fetch") as exc:
        resolve_raw_dir()
    assert "missing raw folder" not in str(exc.value)
    out = tmp_path / "ds"
    rc = main(["build", "--out", str(out), "--source", "bev"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "'t2fpv-bench data fetch'" in err
    assert not out.exists()


def test_interrupted_fetch_is_reported_as_incomplete(server, tmp_path, capsys, monkeypatch):
    from t2fpv_bench.raw import fetched_raw_dir, resolve_raw_dir

    monkeypatch.delenv("T2FPV_BENCH_RAW", raising=False)
    server.drop[MANIFEST[3][0]] = 10  # three files arrive, the fourth never does
    with pytest.raises(RawDataError):
        fetch(url=server.url, progress=False, retries=1, backoff=0)
    kept = [p for p in _tree(fetched_raw_dir()) if p.endswith(".txt")]
    assert kept == sorted(p for p, _, _ in MANIFEST[:3])  # completed files are kept (resume)
    with pytest.raises(RawDataError) as exc:
        resolve_raw_dir()
    msg = str(exc.value)
    assert "\n" not in msg and "missing raw folder" not in msg
    assert f"is incomplete (71 split files missing, e.g. {MANIFEST[3][0]}" in msg
    assert "run 't2fpv-bench data fetch' again" in msg
    rc = main(["build", "--out", str(tmp_path / "ds"), "--source", "bev"])
    err = capsys.readouterr().err
    assert rc == 2 and "is incomplete" in err and not (tmp_path / "ds").exists()
    # the next fetch completes the cache and the raw directory resolves
    server.drop.clear()
    res = fetch(url=server.url, progress=False, backoff=0)
    assert len(res.downloaded) == 71 and len(res.skipped) == 3
    assert resolve_raw_dir() == fetched_raw_dir()
