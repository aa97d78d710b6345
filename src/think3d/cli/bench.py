"""``think3d`` commands. Benchmarks: score, eval and report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import typer

from think3d.cli._app import (
    AgentFlags,
    BenchmarkOption,
    _check_finite,
    _model_name,
    _progress,
    agent_flags,
    app,
    output,
    styled,
)
from think3d.errors import Think3DError

if TYPE_CHECKING:
    from rich.progress import Progress

    from think3d.bench.results import ResultRow


@app.command()
def score(
    predictions: Annotated[
        Path,
        typer.Argument(
            help="JSONL: id, output [, answer, options, category, run]; or a harness's file "
            "(--from)."
        ),
    ],
    benchmark: BenchmarkOption,
    data_dir: Annotated[Path | None, typer.Option(help="Benchmark files (for answers).")] = None,
    output_path: Annotated[
        Path | None, typer.Option("--output", "-o", help="Scored JSONL (default: beside).")
    ] = None,
    official_only: Annotated[
        bool,
        typer.Option(help="Score with the benchmark's official extractor alone (no <answer> tag)."),
    ] = False,
    lenient: Annotated[
        bool | None,
        typer.Option(
            help="Also try our lenient fallbacks (method lenient_*; default: BLINK only)."
        ),
    ] = None,
    source: Annotated[
        Literal["think3d", "lmms-eval", "vlmevalkit"],
        typer.Option(
            "--from",
            help="Who wrote the file: think3d (JSONL), lmms-eval (its samples_<task>.jsonl) or "
            "vlmevalkit (its <model>_<dataset>.tsv/.xlsx prediction table).",
        ),
    ] = "think3d",
) -> None:
    """Re-score model outputs produced anywhere, without running a model; the table is the
    report's (each benchmark's own aggregation)."""
    from think3d._io import atomic_write_text
    from think3d.bench.evaluate import rescore

    scored = rescore(
        predictions,
        benchmark,
        data_dir=data_dir,
        official_only=official_only,
        lenient=lenient,
        source=source,
    )
    target = output_path or predictions.with_suffix(".scored.jsonl")
    atomic_write_text(target, "".join(json.dumps(r) + "\n" for r in scored.lines))
    output.print(f"{benchmark}: {len(scored.rows)} outputs\n")
    output.print(scored.table.markdown(decimals=2))
    methods = sorted(scored.methods.items())
    output.print("read by: " + ", ".join(f"{method} {count}" for method, count in methods))
    output.print(styled("green", "wrote", target))


@app.command("eval")
@agent_flags
def evaluate(
    agent: AgentFlags,
    benchmark: BenchmarkOption,
    out: Annotated[Path, typer.Option(help="Run folder (rerun the command to resume).")],
    model: Annotated[
        str, typer.Option(help="Model spec (see README); none with --policy geometry.")
    ] = "",
    subset: Annotated[
        str,
        typer.Option(
            help="mindcube: tiny (MindCube-1K) | sample-40; blink: val; vsibench: tiny | all."
        ),
    ] = "tiny",
    runs: Annotated[
        int, typer.Option(min=1, help="Runs per sample (the paper's cells: means of 3).")
    ] = 1,
    temperature: Annotated[
        float, typer.Option(help="Sampling temperature (the paper's protocol: 1.0).")
    ] = 0.0,
    concurrency: Annotated[int, typer.Option(min=1, max=1024, help="Episodes in flight.")] = 8,
    paper_row: Annotated[
        str | None,
        typer.Option(
            help="The paper's model this run stands for, when its model name is not the "
            "paper's (a trained checkpoint): qwen3-vl-4b-t3rl, qwen3-vl-4b-grpo, ... "
            "(think3d report then matches its rows).",
        ),
    ] = None,
    limit: Annotated[int | None, typer.Option(min=0, help="Only the first N samples.")] = None,
    data_dir: Annotated[Path | None, typer.Option(help="Benchmark files.")] = None,
    price_in: Annotated[
        float, typer.Option(help="USD per 1M prompt tokens, for the cost estimate.")
    ] = 0.0,
    price_out: Annotated[
        float, typer.Option(help="USD per 1M completion tokens, for the cost estimate.")
    ] = 0.0,
) -> None:
    """Evaluate a model on a benchmark: concurrent, resumable, every trajectory saved."""
    from think3d.bench.evaluate import EvalSettings
    from think3d.bench.evaluate import evaluate as run_evaluation

    _check_finite(temperature=temperature, price_in=price_in, price_out=price_out)
    settings = EvalSettings(
        benchmark=benchmark,
        subset=subset,
        runs=runs,
        concurrency=concurrency,
        limit=limit,
        data_dir=data_dir,
        paper_row=paper_row,
        agent=agent.settings(temperature=temperature),
    )
    with _progress() as progress:
        bar = _SpendingBar(progress, f"{benchmark} · {_model_name(model)}", price_in, price_out)
        outcome = run_evaluation(settings, out, on_start=bar.start, on_result=bar.advance)
    rows = outcome.rows
    output.print(
        f"{len(rows)} results in {out / 'results.jsonl'}: {outcome.correct} correct "
        f"({100 * outcome.correct / max(1, len(rows)):.1f} %); `think3d report {out}` for "
        "tables"
    )
    failed = outcome.failures
    if failed:
        counts = ", ".join(f"{status} {count}" for status, count in sorted(failed.items()))
        summary = f"{sum(failed.values())} of {len(rows)} results failed ({counts})"
        if outcome.repeated:
            # A retried failure that fails with the same error is a setting, not bad luck.
            raise Think3DError(
                f"{summary}; {len(outcome.repeated)} of them failed again with the same error "
                f"as before, e.g. {outcome.repeated[0].error}; a rerun as it is will fail the "
                "same way: change what the error names (the server's limits, --max-images, "
                "--max-tokens, the model) first"
            )
        raise Think3DError(
            f"{summary}; the errors are in {out / 'results.jsonl'}; rerun the same command to "
            "retry them"
        )


class _SpendingBar:
    """A progress bar over an evaluation's results that sums their tokens and, with prices,
    their cost (USD per million prompt and completion tokens)."""

    def __init__(self, progress: Progress, title: str, price_in: float, price_out: float):
        self.progress, self.title = progress, title
        self.prices = (price_in, price_out)
        self.task = progress.add_task(title, total=None)
        self.tokens, self.usd = 0, 0.0

    def start(self, total: int, done: int) -> None:
        self.progress.update(self.task, total=total, completed=done)

    def advance(self, row: ResultRow) -> None:
        usage = row.usage
        self.tokens += usage.total_tokens
        self.usd += (
            usage.prompt_tokens * self.prices[0] + usage.completion_tokens * self.prices[1]
        ) / 1e6
        cost = f" · ${self.usd:.2f}" if any(self.prices) else ""
        self.progress.advance(self.task)
        self.progress.update(self.task, description=f"{self.title} · {self.tokens:,} tokens{cost}")


@app.command()
def report(
    folders: Annotated[list[Path], typer.Argument(help="Run folders (think3d eval --out).")],
    baseline: Annotated[Path | None, typer.Option(help="Run to show deltas against.")] = None,
    out: Annotated[Path | None, typer.Option(help="Report folder.")] = None,
) -> None:
    """Paper-style tables (mean ± std over runs), tool use, efficiency and view heatmaps."""
    from think3d.bench.report import write_report

    target = out or folders[0] / "report"
    write_report(folders, target, baseline)
    output.print((target / "report.md").read_text())
    output.print(styled("green", "wrote", target))
