"""Fetch official simplified Quick, Draw! category files.

``python -m torchrl_sketch.data.download --categories "book" "wine bottle" --root DIR``

Files land as ``DIR/<category>.ndjson`` (the official layout, which :func:`load_category` reads).
Each download goes to ``<file>.part`` and is renamed only when complete, so an interrupted run
never leaves a truncated file that looks finished; the next run continues the ``.part`` file
with an HTTP Range request, and starts over if the server ignores the range.
"""

from __future__ import annotations

import argparse
import http.client
import os
import re
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from torchrl_sketch.data.splits import PAPER_CATEGORIES

BASE_URL = "https://storage.googleapis.com/quickdraw_dataset/full/simplified"
CHUNK_BYTES = 1 << 16


class DownloadError(RuntimeError):
    """A category file could not be fetched."""


def category_url(category: str, base_url: str = BASE_URL) -> str:
    """The file URL of a category, its name URL-quoted (``wine bottle`` -> ``wine%20bottle``)."""
    return f"{base_url.rstrip('/')}/{urllib.parse.quote(category)}.ndjson"


def download_category(
    category: str,
    root: str | Path,
    base_url: str = BASE_URL,
    progress: bool = True,
    timeout: float = 60.0,
) -> Path:
    """Download one category into ``root/<category>.ndjson``; an existing complete file is kept."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    target = root / f"{category}.ndjson"
    if target.is_file():
        return target
    partial = target.with_name(target.name + ".part")
    url = category_url(category, base_url)
    offset = partial.stat().st_size if partial.is_file() else 0
    try:
        response = _open(url, offset, timeout)
    except urllib.error.HTTPError as error:
        if error.code == 416 and offset:
            partial.unlink()
            offset = 0
            response = _open_or_raise(url, 0, timeout, category)
        else:
            raise _http_error(category, url, error) from None
    except urllib.error.URLError as error:
        raise DownloadError(f"cannot reach {url} for category {category!r}: {error.reason}") from None
    with response:
        if offset and not _continues_at(response, offset):
            offset = 0
        length = response.headers.get("Content-Length")
        total = offset + int(length) if length is not None else None
        with partial.open("ab" if offset else "wb") as sink, tqdm(
            total=total, initial=offset, unit="B", unit_scale=True, desc=category, disable=not progress
        ) as bar:
            try:
                while chunk := response.read(CHUNK_BYTES):
                    sink.write(chunk)
                    bar.update(len(chunk))
            except (http.client.IncompleteRead, OSError) as error:
                raise DownloadError(
                    f"download of {category!r} from {url} was cut off after {sink.tell()} bytes "
                    f"({error!r}); run again to resume from {partial}"
                ) from None
    size = partial.stat().st_size
    if total is not None and size != total:
        raise DownloadError(
            f"download of {category!r} from {url} stopped at {size} of {total} bytes; run again to resume"
        )
    os.replace(partial, target)
    return target


def _open(url: str, offset: int, timeout: float):
    headers = {"Range": f"bytes={offset}-"} if offset else {}
    return urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout)


def _open_or_raise(url: str, offset: int, timeout: float, category: str):
    try:
        return _open(url, offset, timeout)
    except urllib.error.HTTPError as error:
        raise _http_error(category, url, error) from None


def _http_error(category: str, url: str, error: urllib.error.HTTPError) -> DownloadError:
    if error.code == 404:
        return DownloadError(
            f"Quick, Draw! category {category!r} not found at {url} (HTTP 404); category names are "
            "case-sensitive and spelled as in the official list (e.g. 'The Mona Lisa', 'wine bottle')"
        )
    return DownloadError(f"fetching category {category!r} from {url} failed: HTTP {error.code} {error.reason}")


def _continues_at(response, offset: int) -> bool:
    """Whether the server answered the Range request with the bytes from ``offset`` on."""
    if response.status != 206:
        return False
    match = re.match(r"bytes (\d+)-", response.headers.get("Content-Range", ""))
    return match is not None and int(match.group(1)) == offset


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--categories", nargs="+", default=list(PAPER_CATEGORIES),
        help="category names as in the official list (default: the 13 categories of the paper)",
    )
    parser.add_argument("--root", type=Path, required=True, help="folder to write <category>.ndjson into")
    parser.add_argument("--base-url", default=BASE_URL, help="where the <category>.ndjson files are served")
    parser.add_argument("--no-progress", action="store_true", help="do not show progress bars")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    args = parser().parse_args(argv)
    for category in args.categories:
        try:
            path = download_category(category, args.root, args.base_url, progress=not args.no_progress)
        except DownloadError as error:
            raise SystemExit(f"error: {error}") from None
        print(f"{category}: {path} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
