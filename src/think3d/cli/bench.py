"""``think3d`` commands. Benchmarks: score, eval and report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from think3d.cli._app import (
    DEFAULT_BACKEND,
    BackendOption,
    DeviceOption,
    PresetOption,
    WeightsOption,
    _check_finite,
    _progress,
    _reconstructor,
    _tool,
    app,
    output,
)
from think3d.errors import Think3DError


@app.command()
def score(
    predictions: Annotated[
        Path, typer.Argument(help="JSONL: id, output [, answer, options, category].")
    ],
    benchmark: Annotated[str, typer.Option(help="blink, mindcube or vsibench.")],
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
) -> None:
    """Re-score model outputs produced anywhere, without running a model."""
    from collections import Counter

    from think3d._json import read_jsonl
    from think3d.bench.datasets import BENCHMARKS
    from think3d.bench.scoring import accuracy, normalize_options, score_answer

    if benchmark not in BENCHMARKS:
        raise Think3DError(f"--benchmark: {benchmark!r}; use one of {', '.join(BENCHMARKS)}")
    rows = read_jsonl(predictions)
    known: dict = {}
    if any("answer" not in row for row in rows):
        from think3d.bench.datasets import load_benchmark

        known = {
            s.id: s
            for s in load_benchmark(
                benchmark,
                "all" if benchmark == "vsibench" else "tiny" if benchmark == "mindcube" else "val",
                data_dir,
            )
        }
    scored_rows = []
    for number, row in enumerate(rows, start=1):
        where = f"{predictions}:{number}"
        sample_id = row.get("id")
        sample = known.get(sample_id) if isinstance(sample_id, str | int) else None
        answer = row.get("answer") or (sample.answer if sample else None)
        if answer is None:
            raise Think3DError(f"{where}: no answer in the file or the data set")
        output_text = row.get("output")
        category = row.get("category") or (sample.category if sample else "all")
        for name, value in (("answer", answer), ("output", output_text), ("category", category)):
            if value is not None and not isinstance(value, str | int | float):
                raise Think3DError(f"{where}: {name} must be text, got {type(value).__name__}")
        try:
            options = normalize_options(row.get("options")) or (sample.options if sample else {})
        except Think3DError as exc:
            raise Think3DError(f"{where}: {exc}") from None
        result = score_answer(
            str(output_text or ""),
            str(answer).strip("() "),
            benchmark,
            options,
            tag_first=not official_only,
            lenient=lenient,
        )
        scored_rows.append(
            {
                **row,
                "answer": str(answer).strip("() ").upper(),
                "category": str(category),
                "prediction": result.prediction,
                "method": result.method,
                "correct": result.correct,
            }
        )
    target = output_path or predictions.with_suffix(".scored.jsonl")
    from think3d._io import atomic_write_bytes

    atomic_write_bytes(target, "".join(json.dumps(r) + "\n" for r in scored_rows).encode())
    table = Table(title=f"{benchmark}: {len(scored_rows)} outputs")
    for column in ("category", "n", "accuracy %", "unparsed"):
        table.add_column(column)
    categories = sorted({r["category"] for r in scored_rows})
    for category in [*categories, "overall"]:
        group = [r for r in scored_rows if category in ("overall", r["category"])]
        table.add_row(
            category,
            str(len(group)),
            f"{accuracy(r['correct'] for r in group):.2f}",
            str(sum(r["method"] == "none" for r in group)),
        )
    output.print(table)
    methods = Counter(r["method"] for r in scored_rows)
    output.print(
        "read by: " + ", ".join(f"{method} {count}" for method, count in sorted(methods.items()))
    )
    if benchmark == "blink":
        from think3d.bench.scoring import BLINK_CHANCE_ALWAYS_B

        output.print(
            f"chance: always (B) scores {100 * BLINK_CHANCE_ALWAYS_B:.2f} % on BLINK Multi-view val"
        )
    output.print(f"[green]wrote[/] {target}")


@app.command("eval")
def evaluate(
    benchmark: Annotated[str, typer.Option(help="mindcube, blink or vsibench.")],
    model: Annotated[str, typer.Option(help="Model spec (see README).")],
    out: Annotated[Path, typer.Option(help="Run folder (rerun the command to resume).")],
    subset: Annotated[
        str,
        typer.Option(help="mindcube: tiny (MindCube-1K) | sample-40; blink: val; vsibench: tiny."),
    ] = "tiny",
    policy: Annotated[
        str, typer.Option(help="think3d, no-tools, self-refine, fixed, random.")
    ] = "think3d",
    runs: Annotated[int, typer.Option(min=1, help="Runs per sample.")] = 1,
    temperature: Annotated[float, typer.Option(help="Sampling temperature.")] = 0.0,
    concurrency: Annotated[int, typer.Option(min=1, max=1024, help="Episodes in flight.")] = 8,
    ablation: Annotated[
        str | None,
        typer.Option(help="A Table 3 row: table3-row1 (3D rec. only) ... table3-row4 (all)."),
    ] = None,
    views: Annotated[
        str, typer.Option(help="'ours' or 'paper' (Eq. 3 about the mean, no back-off; Eq. 4).")
    ] = "ours",
    max_renders: Annotated[
        int,
        typer.Option(
            min=0, max=64, help="Render budget K (paper: 3; 2 for GPT-4.1/Gemini on VSI/BLINK)."
        ),
    ] = 3,
    protocol: Annotated[str | None, typer.Option(help="native or text.")] = None,
    limit: Annotated[int | None, typer.Option(min=0, help="Only the first N samples.")] = None,
    data_dir: Annotated[Path | None, typer.Option(help="Benchmark files.")] = None,
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
    api_key: Annotated[str | None, typer.Option(help="API key.")] = None,
    timeout: Annotated[float, typer.Option(help="Seconds per model request.")] = 120.0,
    price_in: Annotated[
        float, typer.Option(help="USD per 1M prompt tokens, for the cost estimate.")
    ] = 0.0,
    price_out: Annotated[
        float, typer.Option(help="USD per 1M completion tokens, for the cost estimate.")
    ] = 0.0,
) -> None:
    """Evaluate a model on a benchmark: concurrent, resumable, every trajectory saved."""
    from think3d.agent import Policy, SceneSource, Think3DAgent
    from think3d.bench.datasets import load_benchmark
    from think3d.bench.runner import RETRIED, failures, read_results, run_eval
    from think3d.models.spec import create_model, parse_model_spec

    _check_finite(temperature=temperature, price_in=price_in, price_out=price_out)
    _check_finite(positive=True, timeout=timeout)
    spec = parse_model_spec(model)
    chat = create_model(spec, api_key=api_key, timeout=timeout, temperature=temperature)
    tool = _tool(ablation, views)
    agent = Think3DAgent(
        chat,
        protocol=protocol or spec.default_protocol,  # type: ignore[arg-type]
        max_renders=max_renders,
        policy=Policy(policy),
        tool=tool,
    )  # type: ignore[arg-type]
    samples = load_benchmark(benchmark, subset, data_dir)[:limit]
    reconstructor = (
        None
        if policy in ("no-tools", "self-refine")
        else _reconstructor(backend, weights, device, preset)
    )

    def scene_for(sample, images):
        return SceneSource.lazy(images, reconstructor or backend)

    settings = {
        "benchmark": benchmark,
        "subset": subset,
        "model": chat.model_id,
        "policy": policy,
        "runs": runs,
        "temperature": temperature,
        "ablation": ablation,
        "views": views,
        "max_renders": max_renders,
        "protocol": agent.protocol,
        "samples": [s.id for s in samples],
    }
    with _progress() as progress:
        task = progress.add_task(f"{benchmark} · {spec.model}", total=len(samples) * runs)
        tokens = {"n": 0}

        cost = {"usd": 0.0}

        def on_result(row):
            used = row.get("tokens") or {}
            tokens["n"] += sum(used.values())
            cost["usd"] += (
                used.get("prompt", 0) * price_in + used.get("completion", 0) * price_out
            ) / 1e6
            spent = f" · ${cost['usd']:.2f}" if price_in or price_out else ""
            progress.advance(task)
            progress.update(
                task, description=f"{benchmark} · {spec.model} · {tokens['n']:,} tokens{spent}"
            )

        progress.update(
            task, completed=len([r for r in read_results(out) if r.get("status") not in RETRIED])
        )
        run_eval(
            samples,
            agent,
            out,
            runs=runs,
            concurrency=concurrency,
            scene_for=scene_for,
            settings=settings,
            on_result=on_result,
        )
    wanted = {(s.id, r) for s in samples for r in range(runs)}
    rows = [r for r in read_results(out) if (r["id"], int(r["run"])) in wanted]
    correct = sum(bool(r.get("correct")) for r in rows)
    output.print(
        f"{len(rows)} results in {out / 'results.jsonl'}: {correct} correct "
        f"({100 * correct / max(1, len(rows)):.1f} %); `think3d report {out}` for "
        "tables"
    )
    failed = failures(rows)
    if failed:
        counts = ", ".join(f"{status} {count}" for status, count in sorted(failed.items()))
        raise Think3DError(
            f"{sum(failed.values())} of {len(rows)} results failed ({counts}); the errors are in "
            f"{out / 'results.jsonl'}; rerun the same command to retry them"
        )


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
    output.print(f"[green]wrote[/] {target}")
