"""The category downloader against a local HTTP server serving the real files (no internet)."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from torchrl_sketch.data import load_category
from torchrl_sketch.data.download import DownloadError, category_url, download_category, main


class QuickDrawFiles(BaseHTTPRequestHandler):
    """Serves ``<files>/<name>.ndjson``; answers ``Range: bytes=N-`` with 206 unless ``honour_range`` is off."""

    files: Path
    honour_range = True
    cut_after: int | None = None
    ranges: list[str | None]

    def do_GET(self) -> None:
        self.ranges.append(self.headers.get("Range"))
        path = self.files / unquote(urlparse(self.path).path).rsplit("/", 1)[-1]
        if not path.is_file():
            self.send_error(404)
            return
        body = path.read_bytes()
        match = re.fullmatch(r"bytes=(\d+)-", self.headers.get("Range") or "")
        if match and self.honour_range:
            start = int(match.group(1))
            if start >= len(body):
                self.send_error(416)
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
            body = body[start:]
        else:
            self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body[: self.cut_after])

    def log_message(self, *args) -> None:
        pass


def serve(files: Path, honour_range: bool, cut_after: int | None = None) -> tuple[ThreadingHTTPServer, list[str | None]]:
    ranges: list[str | None] = []
    attributes = {"files": files, "honour_range": honour_range, "cut_after": cut_after, "ranges": ranges}
    handler = type("Handler", (QuickDrawFiles,), attributes)
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, ranges


@pytest.fixture
def server(quickdraw_root) -> Iterator[tuple[str, list[str | None]]]:
    httpd, ranges = serve(quickdraw_root / "simplified", honour_range=True)
    yield f"http://127.0.0.1:{httpd.server_port}/full/simplified", ranges
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture
def range_ignoring_server(quickdraw_root) -> Iterator[tuple[str, list[str | None]]]:
    httpd, ranges = serve(quickdraw_root / "simplified", honour_range=False)
    yield f"http://127.0.0.1:{httpd.server_port}/full/simplified", ranges
    httpd.shutdown()
    httpd.server_close()


def test_category_names_are_url_quoted():
    assert category_url("wine bottle") == (
        "https://storage.googleapis.com/quickdraw_dataset/full/simplified/wine%20bottle.ndjson"
    )


def test_full_download_is_byte_identical_and_loadable(server, quickdraw_root, tmp_path):
    base_url, ranges = server
    path = download_category("wine bottle", tmp_path, base_url, progress=False)
    assert path == tmp_path / "wine bottle.ndjson"
    assert path.read_bytes() == (quickdraw_root / "simplified" / "wine bottle.ndjson").read_bytes()
    assert not (tmp_path / "wine bottle.ndjson.part").exists()
    assert ranges == [None]
    assert len(load_category(tmp_path, "wine bottle")) == 400


def test_truncated_part_file_is_resumed_with_a_range_request(server, quickdraw_root, tmp_path):
    base_url, ranges = server
    original = (quickdraw_root / "simplified" / "book.ndjson").read_bytes()
    (tmp_path / "book.ndjson.part").write_bytes(original[:10_000])
    path = download_category("book", tmp_path, base_url, progress=False)
    assert ranges == ["bytes=10000-"]
    assert path.read_bytes() == original


def test_server_ignoring_range_restarts_from_scratch(range_ignoring_server, quickdraw_root, tmp_path):
    base_url, ranges = range_ignoring_server
    original = (quickdraw_root / "simplified" / "sun.ndjson").read_bytes()
    (tmp_path / "sun.ndjson.part").write_bytes(b"x" * 5000)
    path = download_category("sun", tmp_path, base_url, progress=False)
    assert ranges == ["bytes=5000-"]
    assert path.read_bytes() == original


def test_complete_part_file_answered_416_is_fetched_again(server, quickdraw_root, tmp_path):
    base_url, ranges = server
    original = (quickdraw_root / "simplified" / "fan.ndjson").read_bytes()
    (tmp_path / "fan.ndjson.part").write_bytes(original)
    path = download_category("fan", tmp_path, base_url, progress=False)
    assert ranges == [f"bytes={len(original)}-", None]
    assert path.read_bytes() == original


def test_connection_cut_off_leaves_a_part_file_that_the_next_run_resumes(server, quickdraw_root, tmp_path):
    original = (quickdraw_root / "simplified" / "whale.ndjson").read_bytes()
    cutting, _ = serve(quickdraw_root / "simplified", honour_range=True, cut_after=70_000)
    try:
        with pytest.raises(DownloadError, match=r"stopped at 70000 of \d+ bytes; run again to resume"):
            download_category("whale", tmp_path, f"http://127.0.0.1:{cutting.server_port}", progress=False)
    finally:
        cutting.shutdown()
        cutting.server_close()
    assert not (tmp_path / "whale.ndjson").exists()
    assert (tmp_path / "whale.ndjson.part").read_bytes() == original[:70_000]
    base_url, ranges = server
    assert download_category("whale", tmp_path, base_url, progress=False).read_bytes() == original
    assert ranges == ["bytes=70000-"]


def test_missing_category_is_a_clear_error(server, tmp_path):
    base_url, _ = server
    with pytest.raises(DownloadError, match=r"category 'wine botle' not found at .*wine%20botle\.ndjson \(HTTP 404\)"):
        download_category("wine botle", tmp_path, base_url, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_command_line_downloads_several_categories(server, quickdraw_root, tmp_path, capsys):
    base_url, _ = server
    root = str(tmp_path / "qd")
    main(["--categories", "book", "The Mona Lisa", "--root", root, "--base-url", base_url, "--no-progress"])
    for category in ("book", "The Mona Lisa"):
        downloaded = (tmp_path / "qd" / f"{category}.ndjson").read_bytes()
        assert downloaded == (quickdraw_root / "simplified" / f"{category}.ndjson").read_bytes()
    assert "The Mona Lisa: " in capsys.readouterr().out
    with pytest.raises(SystemExit, match="'Mona Lisa' not found"):
        main(["--categories", "Mona Lisa", "--root", root, "--base-url", base_url, "--no-progress"])
