"""Reading a benchmark's upstream files: found inside the data folder only (never ``../`` out
of it), archives extracted once, tables read with a clear error, fields checked as text."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from think3d._io import inside
from think3d.errors import InvalidInputError, MissingDataError, MissingDependencyError
from think3d.images import decode_image, save_image
from think3d.limits import echo

if TYPE_CHECKING:
    from think3d.bench.benchmarks.base import Benchmark

__all__ = [
    "data_folder",
    "default_work_dir",
    "extract_once",
    "find_file",
    "read_parquet",
    "resolve_inside",
    "save_image_bytes",
    "text_field",
]


def data_folder(record: Benchmark, data_dir: str | os.PathLike[str] | None = None) -> Path:
    """The folder holding a benchmark's upstream files: ``data_dir``, else
    ``$THINK3D_DATA_DIR/<benchmark>``, else the hub's snapshot of its repository."""
    benchmark = record.name
    if data_dir is not None:
        root = Path(data_dir)
        if not root.is_dir():
            raise MissingDataError(f"--data-dir {root} does not exist")
        return root
    if os.environ.get("THINK3D_DATA_DIR"):
        root = Path(os.environ["THINK3D_DATA_DIR"]) / benchmark
        if root.is_dir():
            return root
    repo = record.hub_repo
    try:
        from huggingface_hub import snapshot_download

        return Path(
            snapshot_download(
                repo_id=repo, repo_type="dataset", allow_patterns=list(record.hub_files)
            )
        )
    except ImportError as exc:
        raise MissingDependencyError("pip install 'think3d[recon]' (huggingface_hub)") from exc
    except Exception as exc:  # offline, no network: one actionable message
        raise MissingDataError(
            f"{benchmark}: the data is not available ({type(exc).__name__}); download the "
            f"dataset https://huggingface.co/datasets/{repo} into a folder and pass "
            f"--data-dir FOLDER, or set THINK3D_DATA_DIR (with a {benchmark}/ subfolder)"
        ) from None


def default_work_dir(benchmark: str) -> Path:
    from think3d.recon.cache import default_cache_dir

    return default_cache_dir() / "benchmarks" / benchmark


def find_file(root: Path, name: str) -> Path:
    for candidate in [root / name, *sorted(root.rglob(name))]:
        if candidate.is_file():
            return candidate
    raise MissingDataError(f"{root}: {name} not found; is this the right --data-dir?")


def extract_once(archive: Path, work: Path) -> None:
    """Extract ``archive`` into ``work`` unless an earlier run did (a marker says so)."""
    marker = work / f".{archive.name}.extracted"
    if marker.is_file():
        return
    with zipfile.ZipFile(archive) as bundle:
        bundle.extractall(work)
    marker.write_text(str(archive.stat().st_size))


def resolve_inside(bases: list[Path], relative: str) -> Path | None:
    """The first ``base/relative`` that is a file inside its base (never ``../`` out of it)."""
    for base in bases:
        try:
            path = inside(base, relative)
        except InvalidInputError:
            continue
        if path.is_file():
            return path
    return None


def text_field(row: Any, key: str, where: str) -> str:
    """A data set's field that must be text (numbers, as some tables store ids, are read as
    text); anything else names the row and the field."""
    value = row.get(key) if isinstance(row, dict) else None
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = str(value)
        row[key] = value
    if not isinstance(value, str):
        raise InvalidInputError(f"{where}: field {key!r} must be text, got {echo(value)}")
    return value


def save_image_bytes(image: Any, path: Path, name: str) -> None:
    data = image.get("bytes") if isinstance(image, dict) else image
    if not isinstance(data, bytes):
        raise InvalidInputError(f"{name}: not image bytes")
    save_image(decode_image(data, name), path)


def read_parquet(paths: list[Path], root: Path) -> list[dict[str, Any]]:
    if not paths:
        raise MissingDataError(f"{root}: no parquet table found; is this the right --data-dir?")
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise MissingDependencyError(
            "reading benchmarks needs pyarrow: pip install 'think3d[bench]'"
        ) from exc
    rows: list[dict[str, Any]] = []
    for path in paths:
        try:
            rows += pq.read_table(path).to_pylist()
        except Exception as exc:  # pyarrow raises its own types for a damaged file
            raise InvalidInputError(f"{path}: not a readable parquet table ({exc})") from None
    return rows
