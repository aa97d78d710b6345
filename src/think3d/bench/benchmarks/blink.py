"""BLINK Multi-view Reasoning (``BLINK-Benchmark/BLINK``): its val split, 133 two-image
questions (the test answers are hidden); one report column, and the usual chance row of
always answering (B)."""

from __future__ import annotations

from pathlib import Path

from think3d._io import safe_name
from think3d.answers import OFFICIAL_READERS, lettered
from think3d.bench.benchmarks.base import Benchmark
from think3d.bench.benchmarks.files import read_parquet, save_image_bytes, text_field
from think3d.bench.samples import Sample
from think3d.errors import InvalidInputError
from think3d.limits import echo

__all__ = ["BLINK"]


def _load(root: Path, work: Path, subset: str) -> list[Sample]:
    return _blink(root, work)  # "tiny" is "val": the same 133 items


def _blink(root: Path, work: Path) -> list[Sample]:
    table = read_parquet(
        sorted((root / "Multi-view_Reasoning").glob("val*.parquet"))
        or sorted(root.rglob("val*.parquet")),
        root,
    )
    images_dir = work / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    samples = []
    for number, row in enumerate(table, start=1):
        where = f"BLINK Multi-view row {number}"
        idx, prompt, answer = (text_field(row, key, where) for key in ("idx", "prompt", "answer"))
        paths = []
        for key in ("image_1", "image_2", "image_3", "image_4"):
            image = row.get(key)
            if not image:
                continue
            # Named from idx, never by it: idx="../../x" must not choose where files go.
            path = images_dir / f"{safe_name(idx)}_{key}.png"
            if not path.is_file():
                save_image_bytes(image, path, f"{where} ({key})")
            paths.append(str(path))
        choices = row.get("choices") or []
        if not isinstance(choices, list | tuple):
            raise InvalidInputError(f"{where}: 'choices' must be a list, got {echo(choices)}")
        options = lettered([str(c) for c in choices])
        samples.append(
            Sample(
                id=idx,
                images=tuple(paths),
                question=prompt,
                options=options,
                answer=answer.strip("() ").upper(),
                category="Multi-view",
                source={"benchmark": "blink"},
                options_in_question=True,  # BLINK's prompt lists "(A) left" "(B) right"
            )
        )
    return samples


BLINK = Benchmark(
    name="blink",
    hub_repo="BLINK-Benchmark/BLINK",
    hub_files=("Multi-view_Reasoning/*",),
    subsets=("val", "tiny"),
    scoring_subset="val",
    load=_load,
    reader=OFFICIAL_READERS["blink"],
    columns=("Multi-view",),
    one_category="Multi-view",
    always_b_chance=True,
    table_order=2,
)
