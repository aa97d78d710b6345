"""What ``think3d eval`` and ``think3d score`` do, as functions: evaluate an agent on a
benchmark subset (resumable, concurrent), or score model outputs produced anywhere. Both end in
:class:`~think3d.bench.results.ResultRow` objects, so that one report code builds every table.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from think3d.agent.build import AgentSettings, build_agent
from think3d.bench.benchmarks import benchmark_record
from think3d.bench.datasets import load_benchmark
from think3d.bench.harness_files import PredictionSource, read_predictions
from think3d.bench.paper import PAPER_MODELS
from think3d.bench.report import ReportTable, build_table
from think3d.bench.results import ResultRow, failures, read_results
from think3d.bench.runner import run_eval
from think3d.bench.samples import Sample
from think3d.bench.scoring import normalize_options, score_answer
from think3d.errors import InvalidInputError

__all__ = ["EvalOutcome", "EvalSettings", "Rescored", "evaluate", "rescore"]


@dataclass(frozen=True)
class EvalSettings:
    """One evaluation.

    Args:
        benchmark: ``mindcube``, ``blink`` or ``vsibench``.
        agent: the agent to evaluate (model, policy, tool, budget, backend).
        subset: which items (``tiny``, ``sample-40``, ``val``, ``all``; see
            :func:`~think3d.bench.datasets.load_benchmark`).
        runs: repetitions per sample.
        concurrency: episodes in flight at once.
        limit: only the first N samples.
        data_dir: the benchmark's files (else ``THINK3D_DATA_DIR`` or the hub).
        paper_row: the paper's model this run stands for (a :data:`~think3d.bench.paper.
            PAPER_MODELS` key), for a model whose name is not the paper's: a trained
            checkpoint (``qwen3-vl-4b-t3rl``); ``None``: matched by model name.
    """

    benchmark: str
    agent: AgentSettings
    subset: str = "tiny"
    runs: int = 1
    concurrency: int = 8
    limit: int | None = None
    data_dir: Path | None = None
    paper_row: str | None = None

    def __post_init__(self) -> None:
        benchmark_record(self.benchmark)  # an unknown name fails here, before any model
        for name in ("runs", "concurrency"):
            if getattr(self, name) < 1:
                raise InvalidInputError(f"{name}: must be ≥ 1, got {getattr(self, name)}")
        if self.limit is not None and self.limit < 0:
            raise InvalidInputError(f"limit: must be ≥ 0, got {self.limit}")
        if self.paper_row is not None and self.paper_row not in PAPER_MODELS:
            raise InvalidInputError(
                f"paper_row: {self.paper_row!r}; use one of {', '.join(PAPER_MODELS)}"
            )


@dataclass(frozen=True)
class EvalOutcome:
    """The results of every (sample, run) of an evaluation, from this call and earlier ones;
    ``repeated``: the failures this call retried that failed again with the same error (a
    setting to change, not bad luck)."""

    rows: list[ResultRow]
    folder: Path
    repeated: list[ResultRow] = field(default_factory=list)

    @property
    def correct(self) -> int:
        return sum(row.correct for row in self.rows)

    @property
    def failures(self) -> Counter[str]:
        return failures(self.rows)


def evaluate(
    settings: EvalSettings,
    out: str | os.PathLike[str],
    *,
    on_start: Callable[[int, int], None] | None = None,
    on_result: Callable[[ResultRow], None] | None = None,
) -> EvalOutcome:
    """Run (or resume) ``settings`` into the run folder ``out``.

    Args:
        on_start: called once with the number of (sample, run) jobs and how many are done
            already (progress bars).
        on_result: called with each new result.
    """
    agent = build_agent(settings.agent)  # a missing key fails here, before the data loads
    samples = load_benchmark(settings.benchmark, settings.subset, settings.data_dir)
    samples = samples[: settings.limit]
    folder = Path(out)
    # The jobs of *this* evaluation: a run folder may also hold results of a larger --limit or
    # more --runs from an earlier call, which must not count here.
    wanted = {(s.id, run) for s in samples for run in range(settings.runs)}
    # config.json: what a report needs to match the run with the paper's rows (bench.paper);
    # the key names are the file format, kept as they were.
    config = {
        "benchmark": settings.benchmark,
        "subset": settings.subset,
        "model": agent.model.model_id,
        "policy": agent.policy.name,
        "runs": settings.runs,
        "temperature": settings.agent.temperature,
        "ablation": settings.agent.ablation,
        "views": settings.agent.view_preset,
        "max_renders": agent.max_renders,
        "tools": agent.toolset.label,
        "max_tool_calls": agent.max_tool_calls,
        "max_tokens": settings.agent.max_tokens,
        "max_images": settings.agent.max_images,
        "backend": settings.agent.backend.name if settings.agent.backend else None,
        "paper_row": settings.paper_row,
        "protocol": agent.protocol,
        # Which sandbox ran the model's code, where code can run (no key otherwise: the
        # configs of every other run stay as they were).
        **(
            {"code_sandbox": agent.code_sandbox, "cell_timeout": agent.cell_timeout}
            if "run_python" in agent.tools
            else {}
        ),
        "samples": [s.id for s in samples],
    }
    # The results before this call, read once: they give the failures an earlier call left
    # (retried now, reported if they fail the same way) and,
    # with the lines this call writes, the results after it (the latest line per key wins,
    # as in read_results), without reading the file again.
    latest = {row.key: row for row in read_results(folder)}
    earlier = {key: row.error for key, row in latest.items() if row.failed}
    written = run_eval(
        samples,
        agent,
        folder,
        runs=settings.runs,
        concurrency=settings.concurrency,
        settings=config,
        on_start=on_start,
        on_result=on_result,
    )
    latest.update((row.key, row) for row in written)
    rows = [r for r in latest.values() if r.key in wanted]
    repeated = [r for r in rows if r.failed and r.key in earlier and earlier[r.key] == r.error]
    return EvalOutcome(rows, folder, repeated)


@dataclass(frozen=True)
class Rescored:
    """Outputs scored by :func:`rescore`: the input lines with what was read added (to write
    back), the same as result rows, and their table (the report's)."""

    lines: list[dict[str, Any]]
    rows: list[ResultRow]
    table: ReportTable

    @property
    def methods(self) -> Counter[str]:
        return Counter(row.method for row in self.rows)


def rescore(
    predictions: str | os.PathLike[str],
    benchmark: str,
    *,
    data_dir: str | os.PathLike[str] | None = None,
    official_only: bool = False,
    lenient: bool | None = None,
    source: PredictionSource = "think3d",
) -> Rescored:
    """Score a JSONL of model outputs (``id``, ``output`` and optionally ``answer``,
    ``options``, ``category``, ``run``), read exactly as evaluation reads answers; answers,
    options and categories missing from a line come from the benchmark's own files.

    Args:
        source: who wrote the file: ``think3d`` (that JSONL), ``lmms-eval`` (its
            ``samples_<task>.jsonl``) or ``vlmevalkit`` (its prediction table); see
            :mod:`think3d.bench.harness_files`.
        official_only: the benchmark's official extractor alone (no ``<answer>`` tag first).
        lenient: also our fallbacks after it (default: BLINK only).
    """
    benchmark_record(benchmark)  # an unknown name fails before the file is read
    path = Path(predictions)
    lines = read_predictions(path, source)
    # The data set is read only when a line lacks its answer: rescoring a self-contained file
    # needs neither the benchmark's files nor the hub.
    known = _known_samples(benchmark, data_dir) if any("answer" not in r for r in lines) else {}
    scored_lines, rows = [], []
    for number, line in enumerate(lines, start=1):
        try:
            row = _rescored_row(line, benchmark, known, official_only, lenient)
        except InvalidInputError as exc:
            raise InvalidInputError(f"{path}:{number}: {exc}") from None
        rows.append(row)
        scored_lines.append(
            {
                **line,
                "answer": row.answer,
                "category": row.category,
                "prediction": row.prediction,
                "method": row.method,
                "correct": row.correct,
            }
        )
    table = build_table({path.stem: rows}, benchmark)
    return Rescored(scored_lines, rows, table)


def _known_samples(benchmark: str, data_dir: str | os.PathLike[str] | None) -> dict[str, Sample]:
    """Every sample of the benchmark's evaluation split, by id (answers for lines without)."""
    subset = benchmark_record(benchmark).scoring_subset
    return {s.id: s for s in load_benchmark(benchmark, subset, data_dir)}


def _rescored_row(
    line: Mapping[str, Any],
    benchmark: str,
    known: Mapping[str, Sample],
    official_only: bool,
    lenient: bool | None,
) -> ResultRow:
    sample_id = line.get("id")
    sample = known.get(sample_id) if isinstance(sample_id, str) else None
    answer = line.get("answer") or (sample.answer if sample else None)
    if answer is None:
        raise InvalidInputError("no answer in the file or the data set")
    output = line.get("output")
    record = benchmark_record(benchmark)
    default_category = sample.category if sample else record.one_category or "all"
    if record.category_of_id is not None and sample is None and isinstance(sample_id, str):
        default_category = record.category_of_id(sample_id) or default_category  # MindCube's
    # A benchmark with one report column has one category, whatever a harness calls it.
    category = record.one_category or line.get("category") or default_category
    for name, value in (("answer", answer), ("output", output), ("category", category)):
        if value is not None and not isinstance(value, str | int | float):
            raise InvalidInputError(f"{name} must be text, got {type(value).__name__}")
    run = line.get("run", 0)
    if isinstance(run, bool) or not isinstance(run, int):
        raise InvalidInputError("run must be an integer")
    options = normalize_options(line.get("options")) or (sample.options if sample else {})
    truth = str(answer).strip("() ").upper()  # files write "B", "(B)" or "b"
    scored = score_answer(
        str(output or ""), truth, benchmark, options, tag_first=not official_only, lenient=lenient
    )
    return ResultRow(
        id=str(sample_id),
        run=run,
        benchmark=benchmark,
        category=str(category),
        answer=truth,
        status="answered" if scored.prediction is not None else "unparsed",
        correct=scored.correct,
        options=options,
        output=str(output or ""),
        prediction=scored.prediction,
        method=scored.method,
    )
