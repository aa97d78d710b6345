"""Other harnesses' output files as think3d's prediction lines (``id``, ``output``, ``answer``,
``options``, ``category``), so that ``think3d score --from lmms-eval|vlmevalkit FILE`` scores a
harness run with the benchmarks' official extractors, without conversion by hand.

* ``lmms-eval``: the ``samples_<task>.jsonl`` that ``--log_samples`` writes, one line per
  document: ``doc_id``, ``target``, ``filtered_resps`` (the reply, after the task's filters;
  ``resps`` before them) and the task's metric entries, which name the item (0.7.3's BLINK:
  ``blink_acc: {"id", "gt_content", ...}``; VSI-Bench's entry is the whole row, with
  ``question_type``); older versions write the row itself as ``doc``.
* ``vlmevalkit``: its prediction table ``<model>_<dataset>.tsv`` (or ``.csv``; ``.xlsx`` with
  openpyxl installed): ``index``, ``question``, the option columns ``A``, ``B``, …, ``answer``,
  ``prediction`` and, when the data set has one, ``category``.
"""

from __future__ import annotations

import csv
import io
import os
import string
from pathlib import Path
from typing import Any, Literal, get_args

from think3d._json import read_jsonl, read_text
from think3d.answers import listed_options
from think3d.errors import InvalidInputError, MissingDependencyError
from think3d.limits import MAX_REPLY_CHARS, echo

__all__ = ["PREDICTION_SOURCES", "PredictionSource", "read_predictions"]

PredictionSource = Literal["think3d", "lmms-eval", "vlmevalkit"]
PREDICTION_SOURCES: tuple[PredictionSource, ...] = get_args(PredictionSource)


def read_predictions(
    path: str | os.PathLike[str], source: PredictionSource = "think3d"
) -> list[dict[str, Any]]:
    """The prediction lines of a file written by ``source``.

    Raises:
        InvalidInputError: the file is not what ``source`` writes (naming the line or row).
    """
    file = Path(path)
    if source == "think3d":
        return read_jsonl(file)
    if source == "lmms-eval":
        lines = []
        for number, line in enumerate(read_jsonl(file), start=1):
            try:
                lines.append(_lmms_eval_line(line))
            except InvalidInputError as exc:
                raise InvalidInputError(f"{file}:{number}: {exc}") from None
        return lines
    if source == "vlmevalkit":
        return [_vlmevalkit_line(row, number, file) for number, row in _table(file)]
    raise InvalidInputError(f"source: {echo(source)}; use one of {', '.join(PREDICTION_SOURCES)}")


def _lmms_eval_line(line: dict[str, Any]) -> dict[str, Any]:
    if not isinstance(line, dict) or not ("filtered_resps" in line or "resps" in line):
        raise InvalidInputError(
            "no 'filtered_resps' or 'resps': not an lmms-eval samples file (run lmms-eval with "
            "--log_samples and give its samples_<task>.jsonl)"
        )
    doc = _document(line)
    sample_id = doc.get("idx", doc.get("id", line.get("doc_id")))
    answer = line.get("target")
    for key in ("answer", "gt_answer", "ground_truth", "gt_content"):  # the data set's own
        if doc.get(key) not in (None, ""):
            answer = doc[key]
            break
    prediction: dict[str, Any] = {
        "id": str(sample_id),
        "output": _reply(line),
        "answer": None if answer is None else str(answer),
    }
    options = doc.get("choices", doc.get("options"))
    if isinstance(options, list) and options:
        prediction["options"] = options
    elif isinstance(line.get("input"), str):  # 0.7 keeps only the prompt: its listed options
        listed = listed_options(line["input"])
        if listed:
            prediction["options"] = listed
    if isinstance(doc.get("question_type"), str):  # VSI-Bench's task
        prediction["category"] = doc["question_type"]
    return {key: value for key, value in prediction.items() if value is not None}


def _document(line: dict[str, Any]) -> dict[str, Any]:
    """What the line says of its item: ``doc`` (older lmms-eval), else the metric entry that
    names the item (0.7 writes e.g. ``blink_acc: {"id", "gt_content", ...}``; VSI-Bench's is the
    whole row), else nothing (the ``doc_id`` and ``target`` then stand in)."""
    if isinstance(line.get("doc"), dict):
        return line["doc"]
    for value in line.values():
        if isinstance(value, dict) and ("id" in value or "idx" in value):
            return value
    return {}


def _reply(line: dict[str, Any]) -> str:
    """The reply lmms-eval scored: ``filtered_resps`` (a list of texts, or of lists of texts),
    else the raw ``resps``."""
    for key in ("filtered_resps", "resps"):
        value = line.get(key)
        while isinstance(value, list) and value:
            value = value[0]
        if isinstance(value, str):
            return value
    raise InvalidInputError("no reply: neither 'filtered_resps' nor 'resps' holds a text")


def _table(file: Path) -> list[tuple[int, dict[str, str]]]:
    suffix = file.suffix.lower()
    if suffix in (".tsv", ".csv"):
        # A regular UTF-8 file of bounded size (a FIFO blocks, a Latin-1 byte is named by line).
        text = read_text(file)
        # A cell may hold a whole reply (up to MAX_REPLY_CHARS); a runaway quote is an error
        # at its line (strict), never a table swallowed into one cell.
        csv.field_size_limit(max(csv.field_size_limit(), 2 * MAX_REPLY_CHARS))
        reader = csv.DictReader(
            io.StringIO(text, newline=""),
            delimiter="\t" if suffix == ".tsv" else ",",
            strict=True,
            restval="",
        )
        rows: list[tuple[int, dict[str, str]]] = []
        try:
            for row in reader:
                rows.append((reader.line_num, {k: v for k, v in row.items() if k is not None}))
        except csv.Error as exc:
            raise InvalidInputError(
                f"{file}:{reader.line_num}: not a readable table ({exc}); a quote that never "
                "closes swallows the rest of the file"
            ) from None
        return rows
    if suffix == ".xlsx":
        try:
            import openpyxl
        except ImportError as exc:
            raise MissingDependencyError(
                f"{file}: reading .xlsx needs openpyxl (pip install openpyxl), or save the "
                "table as .tsv"
            ) from exc
        if not file.is_file():
            raise InvalidInputError(f"{file}: not a regular file")
        try:
            sheet = openpyxl.load_workbook(file, read_only=True).active
            rows = list(sheet.iter_rows(values_only=True)) if sheet is not None else []
        except Exception as exc:  # a damaged workbook raises zip, XML and key errors alike
            raise InvalidInputError(
                f"{file}: not a readable .xlsx workbook ({type(exc).__name__}); save the table "
                "as .tsv"
            ) from None
        header = ["" if cell is None else str(cell) for cell in rows[0]] if rows else []
        return [
            (n, {h: "" if v is None else str(v) for h, v in zip(header, row, strict=False)})
            for n, row in enumerate(rows[1:], start=2)
        ]
    raise InvalidInputError(f"{file}: a VLMEvalKit prediction table is .tsv, .csv or .xlsx")


def _vlmevalkit_line(row: dict[str, str], number: int, file: Path) -> dict[str, Any]:
    missing = [key for key in ("index", "prediction", "answer") if key not in row]
    if missing:
        raise InvalidInputError(
            f"{file}:{number}: no {', '.join(missing)} column: not a VLMEvalKit prediction "
            "table (give <model>_<dataset>.tsv/.xlsx from its output folder)"
        )
    options = {
        letter: row[letter]
        for letter in string.ascii_uppercase
        if row.get(letter) not in (None, "", "nan")
    }
    line: dict[str, Any] = {
        "id": row["index"],
        "output": row["prediction"],
        "answer": row["answer"],
        "options": options,
    }
    if row.get("category"):
        line["category"] = row["category"]
    return line
