"""The result row of an evaluation: one per (sample, run), a frozen dataclass whose
:meth:`ResultRow.from_json` is the one validator of ``results.jsonl`` lines.

``run_eval`` writes rows, reports and the viewer read them; nothing reads a result line as a
dict. A line that does not validate (torn by a crash, edited, written by something else) is
skipped by :func:`read_results` like a missing one: its job runs again and reports never see it.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from think3d._checks import is_number
from think3d._json import parse_json
from think3d.agent.tools import RenderArgs
from think3d.errors import InvalidInputError
from think3d.limits import MAX_RECORD_NUMBER
from think3d.models.base import Usage

__all__ = ["RESULTS", "RETRIED", "ResultRow", "failures", "read_results"]

RESULTS = "results.jsonl"
"""The results file of a run folder."""

RETRIED = ("model_error", "error")
"""Statuses of results that a rerun of the same evaluation tries again."""


@dataclass(frozen=True)
class ResultRow:
    """One evaluated (sample, run).

    Args:
        id, run: the sample and which repetition.
        benchmark, category: where the sample comes from (report columns).
        answer: the ground-truth letter; options: letter → text.
        policy, model: what answered.
        status: the episode's status (``answered``, ``unparsed``, ``turn_limit``,
            ``model_error``) or ``error`` (data or reconstruction failed before an episode).
        output: the final reply; prediction, method: the answer read from it and how
            (:func:`think3d.answers.read_answer`, the same reading as the trajectory's).
        correct: the prediction equals the answer (never for a failure).
        views: the renders' arguments, in order; invalid_calls: calls refused as invalid.
        tools: the tool set offered (``think3d``: the paper's; ``spatial``; or a list);
            tool_calls: successful calls per tool of the spatial tools (``locate`` → 2).
        usage: tokens over the episode; seconds: wall time per stage.
        reconstruction: how the scene was obtained (backend, cache hit, key).
        trajectory: the episode's folder, relative to the run folder.
        error: what failed, for ``model_error`` and ``error``.
    """

    id: str
    run: int
    benchmark: str
    category: str
    answer: str
    status: str
    correct: bool
    options: Mapping[str, str] = field(default_factory=dict)
    policy: str = ""
    model: str = ""
    output: str = ""
    prediction: str | None = None
    method: str = "none"
    views: tuple[RenderArgs, ...] = ()
    invalid_calls: int = 0
    usage: Usage = field(default_factory=Usage)
    seconds: Mapping[str, float] = field(default_factory=dict)
    reconstruction: Mapping[str, Any] = field(default_factory=dict)
    trajectory: str | None = None
    error: str | None = None
    tools: str = "think3d"
    tool_calls: Mapping[str, int] = field(default_factory=dict)

    @property
    def key(self) -> tuple[str, int]:
        return self.id, self.run

    @property
    def renders(self) -> int:
        return len(self.views)

    @property
    def failed(self) -> bool:
        """A failure that a rerun retries (:data:`RETRIED`)."""
        return self.status in RETRIED

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "run": self.run,
            "benchmark": self.benchmark,
            "category": self.category,
            "answer": self.answer,
            "options": dict(self.options),
            "policy": self.policy,
            "model": self.model,
            "status": self.status,
            "error": self.error,
            "output": self.output,
            "prediction": self.prediction,
            "method": self.method,
            "correct": self.correct,
            "views": [view.to_json() for view in self.views],
            "renders": self.renders,
            "invalid_calls": self.invalid_calls,
            "tokens": self.usage.to_json(),
            "seconds": dict(self.seconds),
            "reconstruction": dict(self.reconstruction),
            "trajectory": self.trajectory,
            "tools": self.tools,
            "tool_calls": dict(self.tool_calls),
        }

    @classmethod
    def from_json(cls, value: object) -> ResultRow:
        """A row from a parsed JSON line; :class:`InvalidInputError` names the first field
        that is missing or of the wrong type."""
        if not isinstance(value, dict):
            raise InvalidInputError("a result line must be a JSON object")
        row = _Fields(value)
        return cls(
            id=row.text("id"),
            run=row.integer("run"),
            benchmark=row.text("benchmark"),
            category=row.text("category"),
            answer=row.text("answer", ""),
            status=row.text("status", ""),
            correct=row.flag("correct"),
            options=row.texts("options"),
            policy=row.text("policy", ""),
            model=row.text("model", ""),
            output=row.text("output", ""),
            prediction=row.optional_text("prediction"),
            method=row.text("method", "none"),
            views=row.views("views"),
            invalid_calls=row.integer("invalid_calls", 0),
            # "tokens" for the file's field name, which predates Usage; failed rows have none.
            usage=Usage.from_json(value["tokens"]) if value.get("tokens") else Usage(),
            seconds=row.numbers("seconds"),
            reconstruction=row.mapping("reconstruction"),
            trajectory=row.optional_text("trajectory"),
            error=row.optional_text("error"),
            # Rows from before tool sets had render_view alone: the paper's set.
            tools=row.text("tools", "think3d"),
            tool_calls=row.counts("tool_calls"),
        )


class _Fields:
    """Typed reads of one JSON object's fields (a missing optional field takes its default)."""

    _MISSING = object()

    def __init__(self, value: dict[str, Any]) -> None:
        # A sentinel rather than None as "required": null is a valid value of some fields.
        self._value = value

    def _get(self, name: str, default: object) -> object:
        found = self._value.get(name, default)
        if found is self._MISSING:
            raise InvalidInputError(f"{name}: missing")
        return found

    def _wrong(self, name: str, expected: str) -> InvalidInputError:
        return InvalidInputError(f"{name}: expected {expected}")

    def text(self, name: str, default: object = _MISSING) -> str:
        found = self._get(name, default)
        if not isinstance(found, str):
            raise self._wrong(name, "text")
        return found

    def optional_text(self, name: str) -> str | None:
        found = self._get(name, None)
        if found is not None and not isinstance(found, str):
            raise self._wrong(name, "text or null")
        return found

    def integer(self, name: str, default: object = _MISSING) -> int:
        found = self._get(name, default)
        if isinstance(found, bool) or not isinstance(found, int):
            raise self._wrong(name, f"an integer from 0 to {MAX_RECORD_NUMBER}")
        if not 0 <= found <= MAX_RECORD_NUMBER:
            raise self._wrong(name, f"an integer from 0 to {MAX_RECORD_NUMBER}")
        return found

    def flag(self, name: str) -> bool:
        found = self._get(name, self._MISSING)
        if not isinstance(found, bool):
            raise self._wrong(name, "true or false")
        return found

    def mapping(self, name: str) -> dict[str, Any]:
        found = self._get(name, None) or {}
        if not isinstance(found, dict):
            raise self._wrong(name, "an object")
        return found

    def texts(self, name: str) -> dict[str, str]:
        found = self.mapping(name)
        if not all(isinstance(v, str) for v in found.values()):
            raise self._wrong(name, "an object of texts")
        return found

    def counts(self, name: str) -> dict[str, int]:
        found = self.mapping(name)
        if not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_RECORD_NUMBER
            for v in found.values()
        ):
            raise self._wrong(name, "an object of counts")
        return found

    def numbers(self, name: str) -> dict[str, float]:
        found = self.mapping(name)
        if not all(is_number(v) for v in found.values()):
            raise self._wrong(name, "an object of numbers")
        return found

    def views(self, name: str) -> tuple[RenderArgs, ...]:
        found = self._get(name, None) or []
        if not isinstance(found, list):
            raise self._wrong(name, "a list")
        # Checked here, not trusted: the viewer draws these and reports bin them.
        views = [RenderArgs.from_json(entry) for entry in found]
        if any(view is None for view in views):
            raise self._wrong(name, "render_view arguments (camera, mode, azimuth, elevation)")
        return tuple(view for view in views if view is not None)


def read_results(folder: str | os.PathLike[str]) -> list[ResultRow]:
    """Every valid line of ``folder/results.jsonl``; the latest line per (id, run) wins."""
    path = Path(folder) / RESULTS
    if not path.is_file():
        return []
    latest: dict[tuple[str, int], ResultRow] = {}
    # "\n" only: splitlines() also breaks at U+0085 and U+2028, which a model's output holds
    # raw in a line (ensure_ascii=False), and would lose that result.
    for line in path.read_text(encoding="utf-8").split("\n"):
        value, problem = parse_json(line)
        if problem is not None:
            continue
        try:
            row = ResultRow.from_json(value)
        except InvalidInputError:
            continue  # like a torn line: the job runs again
        latest[row.key] = row  # a retried failure is appended again: the last line is current
    return list(latest.values())


def failures(rows: Sequence[ResultRow]) -> Counter[str]:
    """How many results failed, by status (``model_error``, ``error``)."""
    return Counter(row.status for row in rows if row.failed)
