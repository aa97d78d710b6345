"""Reports rebuilt from results JSONL alone: paper-layout tables, efficiency, tool use, heatmaps.

Accuracy is per run, then mean ± sample standard deviation over runs; failures and unparsed
answers count as wrong; ``n`` is the number of samples per cell. VSI-Bench's "Rel. Dir." is the
mean of its easy/medium/hard levels and "Avg" the mean of the four tasks.
"""

from __future__ import annotations

import csv
import io
import os
import statistics
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from think3d._io import atomic_write_bytes, atomic_write_text, safe_name
from think3d._json import read_json
from think3d.answers import offered_letters
from think3d.bench.benchmarks import BENCHMARK_RECORDS, Benchmark, benchmark_record
from think3d.bench.paper import compare
from think3d.bench.results import ResultRow, read_results
from think3d.bench.scoring import accuracy as percent
from think3d.bench.scoring import mean_std
from think3d.errors import InvalidInputError, MissingDependencyError

__all__ = [
    "COLUMNS",
    "HEATMAP_AZIMUTH_EDGES",
    "HEATMAP_ELEVATION_EDGES",
    "ReportTable",
    "build_table",
    "heatmap_counts",
    "heatmap_png",
    "tool_use",
    "write_heatmap",
    "write_report",
]


def _in_report_order() -> list[Benchmark]:
    """The registered benchmarks in the order their tables stand in a report (the paper's)."""
    return sorted(BENCHMARK_RECORDS.values(), key=lambda record: record.table_order)


COLUMNS = {record.name: list(record.columns) for record in _in_report_order()}
"""The built-in benchmarks' report columns (each record's own), in the report's order."""


@dataclass(frozen=True)
class ReportTable:
    """One benchmark's table: a row per run folder, a (mean, std, n) per column; ``paper``
    holds, per run, the paper's rows it reproduces with the paper's protocol (label → column
    → number); ``paper_notes``, per run, lines without numbers: paper rows whose protocol the
    run did not follow (what differs) and notes on the paper's numbers."""

    benchmark: str
    columns: list[str]
    rows: dict[str, dict[str, tuple[float, float, int]]]
    chance: dict[str, float]
    paper: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    paper_notes: dict[str, list[str]] = field(default_factory=dict)

    def markdown(self, baseline: str | None = None, decimals: int = 1) -> str:
        """The table in Markdown; ``baseline`` names a row to show deltas against."""
        header = "| run | " + " | ".join(self.columns) + " |"
        lines = [header, "|" + "---|" * (len(self.columns) + 1)]
        for name, cells in self.rows.items():
            values = []
            for column in self.columns:
                if column not in cells:
                    values.append("–")  # no data for this cell
                    continue
                mean, std, n = cells[column]
                text = f"{mean:.{decimals}f} ± {std:.{decimals}f} (n={n})"
                if baseline and baseline in self.rows and name != baseline:
                    base = self.rows[baseline].get(column)
                    if base is not None:
                        text += f" ({mean - base[0]:+.{decimals}f})"
                values.append(text)
            lines.append(f"| {name} | " + " | ".join(values) + " |")
            for label, numbers in self.paper.get(name, {}).items():
                lines.append(
                    f"| ↳ paper: {label} | "
                    + " | ".join(f"{numbers[c]:.2f}" if c in numbers else "–" for c in self.columns)
                    + " |"
                )
            for note in self.paper_notes.get(name, []):
                lines.append(f"| ↳ {note} |" + " |" * len(self.columns))
        if self.chance:
            lines.append(
                "| chance | "
                + " | ".join(
                    f"{self.chance[c]:.{decimals}f}" if c in self.chance else ""
                    for c in self.columns
                )
                + " |"
            )
        return "\n".join(lines)

    def csv(self) -> str:
        buffer = io.StringIO()
        writer = csv.writer(buffer)
        writer.writerow(["run", "column", "mean", "std", "n"])
        for name, cells in self.rows.items():
            for column in self.columns:
                if column in cells:
                    mean, std, n = cells[column]
                    writer.writerow([name, column, f"{mean:.4f}", f"{std:.4f}", n])
            for label, numbers in self.paper.get(name, {}).items():
                for column, number in numbers.items():
                    writer.writerow([f"paper: {label}", column, f"{number:.4f}", "", ""])
            for note in self.paper_notes.get(name, []):
                writer.writerow([note, "", "", "", ""])
        return buffer.getvalue()


def _per_run_accuracy(
    scores: Iterable[tuple[int, str, float]], benchmark: str
) -> dict[int, dict[str, float]]:
    """Per run, the columns' accuracy from (run, category, score) triples: a row's ``correct``
    (0 or 1), or an expected score in [0, 1] for the chance row; both aggregate the same way,
    with each benchmark's own rule (MindCube's pooled Overall; VSI's Rel. Dir. as the mean of
    its levels and Avg as the mean of the four tasks)."""
    # Accuracy per run first, then mean ± std over runs (the paper's "mean of three runs"); a
    # pooled mean over all runs would hide the spread between runs.
    record = benchmark_record(benchmark)
    by_run: dict[int, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for run, category, score in scores:
        by_run[run][record.column(category)].append(score)
    result: dict[int, dict[str, float]] = {}
    for run, categories in by_run.items():
        accuracy = {c: percent(v) for c, v in categories.items()}
        record.aggregate(accuracy, categories)
        result[run] = accuracy
    return result


def _counts(rows: Sequence[ResultRow], benchmark: str) -> dict[str, int]:
    record = benchmark_record(benchmark)
    first_run = min(r.run for r in rows)
    counter = Counter(record.column(r.category) for r in rows if r.run == first_run)
    counts = dict(counter)
    for column, parts in record.derived_counts.items():
        counts[column] = sum(counts.get(c, 0) for c in parts) if parts else sum(counter.values())
    return counts


def _chance(rows: Sequence[ResultRow], benchmark: str) -> dict[str, float]:
    """Guessing uniformly among each question's options, aggregated like the accuracy (so VSI's
    Rel. Dir. is the mean of its levels and Avg the mean of the four tasks); for BLINK, always
    answering (B) on the scored items."""
    record = benchmark_record(benchmark)
    first_run = min(r.run for r in rows)
    if record.always_b_chance:
        # BLINK's usual baseline, always answering (B), on the items scored here: 55.64 % on the
        # whole val split (BLINK_CHANCE_ALWAYS_B), something else on any other set of items.
        answers = [r.answer for r in rows if r.run == first_run and r.answer]
        return {record.columns[0]: 100 * answers.count("B") / len(answers)} if answers else {}
    guesses = [
        (row.run, row.category, 1.0 / len(offered_letters(row.options)))
        for row in rows
        if row.run == first_run
    ]
    return _per_run_accuracy(guesses, benchmark)[first_run]


def build_table(
    runs: Mapping[str, Sequence[ResultRow]],
    benchmark: str,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
) -> ReportTable:
    """A table for ``runs`` (name → result lines) of one benchmark; with ``settings`` (name →
    the run's ``config.json``), the paper's numbers beside the runs that reproduce a row."""
    record = benchmark_record(benchmark)
    columns = list(record.columns)
    table_rows: dict[str, dict[str, tuple[float, float, int]]] = {}
    chance: dict[str, float] = {}
    paper: dict[str, dict[str, dict[str, float]]] = {}
    notes: dict[str, list[str]] = {}
    for name, rows in runs.items():
        rows = [r for r in rows if r.benchmark == benchmark]
        if not rows:
            continue
        per_run = _per_run_accuracy(
            ((r.run, r.category, float(r.correct)) for r in rows), benchmark
        )
        counts = _counts(rows, benchmark)
        cells = {}
        for column in columns:
            values = [acc[column] for acc in per_run.values() if column in acc]
            if values:
                mean, std = mean_std(values)
                cells[column] = (mean, std, counts.get(column, 0))
        table_rows[name] = cells
        chance = chance or _chance(rows, benchmark)
        for comparison in compare((settings or {}).get(name, {}), benchmark):
            row = comparison.row
            label = f"{row.table}, {row.label}"
            if not comparison.comparable:
                # Never a paper number beside a run measured another way: say what differs.
                notes.setdefault(name, []).append(
                    f"paper: {label}: not comparable ({comparison.describe()})"
                )
                continue
            numbers = {("Multi-view" if c == "BLINK MV" else c): v for c, v in row.values.items()}
            paper.setdefault(name, {})[label] = numbers
            for note in record.notes:
                if note not in notes.get(name, []):
                    notes.setdefault(name, []).append(note)
    if record.beside is not None:  # the paper's table 2 puts BLINK Multi-view beside VSI
        other, its_column, column = record.beside
        beside = build_table(runs, other, settings)
        if beside.rows:
            columns = [*columns, column]
            for name, cells in beside.rows.items():
                if its_column in cells:  # rows of other categories give no cell
                    table_rows.setdefault(name, {})[column] = cells[its_column]
            for name, labels in beside.paper.items():
                for label, numbers in labels.items():
                    paper.setdefault(name, {})[label] = {column: numbers[its_column]}
            for name, lines in beside.paper_notes.items():
                notes.setdefault(name, []).extend(lines)
            if its_column in beside.chance:
                chance[column] = beside.chance[its_column]
    return ReportTable(benchmark, columns, table_rows, chance, paper, notes)


def tool_use(rows: Sequence[ResultRow]) -> dict[str, Any]:
    """The tool sets, renders and spatial tool calls per episode, the global/ego split,
    camera choices, tokens and latency."""
    views = [v for r in rows for v in r.views]
    calls: Counter[str] = Counter()
    for row in rows:
        calls.update(row.tool_calls)
    modes = Counter(v.mode for v in views)
    # Every stage is averaged over all episodes (a stage an episode skipped counts 0 s), so
    # the stages add up to the total: reconstruction happens once per question, or never.
    stages = sorted({key for row in rows for key in row.seconds})
    seconds = {key: [float(row.seconds.get(key, 0.0)) for row in rows] for key in stages}
    tokens = [r.usage.total_tokens for r in rows if r.usage.total_tokens]
    return {
        "episodes": len(rows),
        "tools": sorted({r.tools for r in rows}),
        "tool_calls_per_episode": {
            name: count / len(rows) for name, count in sorted(calls.items())
        },
        "renders_per_episode": statistics.fmean(r.renders for r in rows) if rows else 0.0,
        "global_share": modes["global"] / len(views) if views else float("nan"),
        "ego_share": modes["ego"] / len(views) if views else float("nan"),
        "cameras": dict(sorted(Counter(v.camera for v in views).items())),
        "tokens_per_sample": statistics.fmean(tokens) if tokens else 0.0,
        "seconds_per_sample": {k: statistics.fmean(v) for k, v in sorted(seconds.items())},
        "unparsed": sum(1 for r in rows if r.method == "none"),
        "methods": dict(sorted(Counter(r.method for r in rows).items())),
        "failures": sum(1 for r in rows if r.failed),
    }


HEATMAP_AZIMUTH_EDGES = tuple(float(a) for a in range(-180, 181, 15))
"""Bin edges of the viewpoint heatmap's azimuth axis (15° bins)."""
HEATMAP_ELEVATION_EDGES = tuple(float(e) for e in range(-90, 91, 15))
"""Bin edges of its elevation axis (15° bins)."""


def heatmap_counts(rows: Sequence[ResultRow]) -> np.ndarray:
    """Views per (elevation, azimuth) bin of :data:`HEATMAP_ELEVATION_EDGES` ×
    :data:`HEATMAP_AZIMUTH_EDGES`: ``(12, 24)`` int, row 0 the lowest elevations. The PNG
    heatmaps of reports and the viewer's panel both show these counts."""
    views = [v for r in rows for v in r.views]
    counts, _, _ = np.histogram2d(
        [v.elevation for v in views],
        [v.azimuth for v in views],
        bins=[np.asarray(HEATMAP_ELEVATION_EDGES), np.asarray(HEATMAP_AZIMUTH_EDGES)],
    )
    return counts.astype(int)


def heatmap_png(counts: np.ndarray, title: str) -> bytes:
    """The PNG of :func:`heatmap_counts`' counts (matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise MissingDependencyError(
            "heatmaps need matplotlib: pip install 'think3d[bench]'"
        ) from exc
    figure, axis = plt.subplots(figsize=(7, 3.6), dpi=120)
    shown = axis.imshow(
        counts, origin="lower", extent=(-180, 180, -90, 90), aspect="auto", cmap="viridis"
    )
    axis.set_xlabel("azimuth (°)")
    axis.set_ylabel("elevation (°)")
    axis.set_title(f"{title} ({int(counts.sum())} views)")
    figure.colorbar(shown, ax=axis, label="views")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    plt.close(figure)
    return buffer.getvalue()


def write_heatmap(rows: Sequence[ResultRow], path: Path, title: str) -> Path:
    """Azimuth x elevation histogram of the chosen views (PNG, written atomically)."""
    atomic_write_bytes(path, heatmap_png(heatmap_counts(rows), title))
    return path


def write_report(
    folders: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    baseline: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Tables (Markdown + CSV), tool use and heatmaps for run folders; returns a summary."""
    runs = {Path(folder).name: read_results(folder) for folder in folders}
    settings = {Path(folder).name: _settings(Path(folder)) for folder in folders}
    empty = [name for name, rows in runs.items() if not rows]
    if empty:
        raise InvalidInputError(f"report: no results in {', '.join(empty)}")
    base = Path(baseline).name if baseline else None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections: list[str] = []
    summary: dict[str, dict[str, Any]] = {"tables": {}, "tool_use": {}}
    # Only registered benchmarks get tables (their columns are fixed), in the paper's order.
    for record in _in_report_order():
        benchmark = record.name
        table = build_table(runs, benchmark, settings)
        if not table.rows:
            continue
        sections.append(f"## {benchmark}\n\n{table.markdown(base)}\n")
        atomic_write_text(out / f"{benchmark}.csv", table.csv())
        summary["tables"][benchmark] = table.rows
    sections.append("## Tool use and efficiency\n")
    sections.append(
        "Seconds are per sample, averaged over all samples (a sample that needed no "
        "reconstruction counts 0 s for it).\n"
    )
    sections.append(
        "| run | tools | renders/episode | geometry calls/episode | global | ego | "
        "tokens/sample | model s | reconstruction s | render s | total s | unparsed | failures "
        "| answers read by |\n" + "|---" * 14 + "|"
    )
    for name, rows in runs.items():
        use = tool_use(rows)
        summary["tool_use"][name] = use
        per = use["seconds_per_sample"]
        timing = " | ".join(
            f"{per.get(key, 0.0):.2f}" for key in ("model", "reconstruction", "render", "total")
        )
        geometry = ", ".join(
            f"{tool} {mean:.2f}" for tool, mean in use["tool_calls_per_episode"].items()
        )
        sections.append(
            f"| {name} | {', '.join(use['tools'])} | {use['renders_per_episode']:.2f} | "
            f"{geometry or '0'} | "
            f"{_share(use['global_share'])} | {_share(use['ego_share'])} | "
            f"{use['tokens_per_sample']:.0f} | {timing} | {use['unparsed']} | "
            f"{use['failures']} | "
            + ", ".join(f"{method} {count}" for method, count in use["methods"].items())
            + " |"
        )
        by_benchmark: dict[tuple[str, str], list[ResultRow]] = defaultdict(list)
        for row in rows:
            by_benchmark[(row.benchmark, row.category)].append(row)
        for (benchmark, category), group in sorted(by_benchmark.items()):
            if any(r.views for r in group):
                # The name comes from result lines, which anyone can write: through the one
                # sanitiser, so "x/../../PWNED" stays one file name inside the report folder
                # and two categories never share a file.
                stem = safe_name(f"{name}_{benchmark}_{category}", 96)
                write_heatmap(
                    group, out / f"heatmap_{stem}.png", f"{name} · {benchmark} · {category}"
                )
    atomic_write_text(out / "report.md", "# think3d report\n\n" + "\n".join(sections) + "\n")
    return summary


def _share(value: float) -> str:
    return "–" if value != value else f"{value:.0%}"  # NaN: no views at all


def _settings(folder: Path) -> dict[str, Any]:
    """A run's ``config.json`` (``{}`` when absent or unreadable: no paper row then)."""
    try:
        return read_json(folder / "config.json", "run config")
    except InvalidInputError:
        return {}
