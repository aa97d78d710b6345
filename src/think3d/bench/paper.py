"""The paper's reported numbers (Tables 1–3), the protocol that produced them, and which run
reproduces which row.

A run stands for a row when its ``config.json`` names the row's model, benchmark, policy and
Table 3 row (:func:`compare`). ``think3d report`` then prints the paper's numbers beneath the
run only when the run also used the paper's protocol (:data:`PAPER_PROTOCOL`: the row's subset,
three runs at temperature 1.0, 1,024 tokens per turn, the paper's views, Pi3, the row's K);
otherwise it prints what differs, and no numbers.

Models are matched by name, exactly: the served name without the server URL, its last path
component (``Qwen/Qwen3-VL-4B-Instruct``), case-insensitive, a dated snapshot allowed
(``gpt-4.1-2025-04-14``). A trained checkpoint has no name of its own to match; its run declares
the paper's model it stands for (``think3d eval --paper-row qwen3-vl-4b-t3rl``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from think3d.limits import MAX_TURN_TOKENS

__all__ = [
    "MINDCUBE_COMPOSITION_NOTE",
    "PAPER_MODELS",
    "PAPER_PROTOCOL",
    "PAPER_ROWS",
    "PaperComparison",
    "PaperModel",
    "PaperProtocol",
    "PaperRow",
    "compare",
    "paper_budget",
    "paper_model_key",
]


@dataclass(frozen=True)
class PaperProtocol:
    """How the paper's cells were measured. Each cell is the mean of three runs (BLINK's
    47.87 / 48.62 / 52.38 are 191 / 194 / 209 of 3 × 133); the earlier public version of the
    paper gives temperature 1.0 and a 1,024-token response limit."""

    runs: int = 3
    temperature: float = 1.0
    max_tokens: int = MAX_TURN_TOKENS
    views: str = "paper"
    backend: str = "pi3"
    tools: str = "think3d"


PAPER_PROTOCOL = PaperProtocol()


@dataclass(frozen=True)
class PaperModel:
    """A model of the paper's tables.

    Args:
        key: its name here (``--paper-row``).
        names: the served names that are this model (lower case, last path component).
        proprietary: K on VSI-Bench and BLINK is 2 for proprietary models, 3 for the others.
        spec: the ``--model`` of the reproduction commands (``None``: not reproducible here).
        note: why a model cannot be reproduced, or how it is served.
        protocol: the ``--protocol`` of its Think3D commands: ``text`` for open models, which
            then see the layout Think3D-RL trains on (see :mod:`think3d.agent.protocols`).
    """

    key: str
    names: tuple[str, ...]
    proprietary: bool
    spec: str | None
    note: str = ""
    protocol: str = "native"


_VLLM = "@http://localhost:8000/v1"
PAPER_MODELS: dict[str, PaperModel] = {
    model.key: model
    for model in (
        PaperModel("gpt-4.1", ("gpt-4.1",), True, "openai:gpt-4.1"),
        PaperModel("gemini-2.5-pro", ("gemini-2.5-pro",), True, "gemini:gemini-2.5-pro"),
        PaperModel(
            "qwen3-vl-4b-instruct",
            ("qwen3-vl-4b-instruct",),
            False,
            f"openai:Qwen/Qwen3-VL-4B-Instruct{_VLLM}",
            protocol="text",
        ),
        PaperModel(
            "qwen3-vl-4b-t3rl",
            (),
            False,
            f"openai:runs/rl/think3d{_VLLM}",
            "the checkpoint of configs/think3d_rl.yaml (a trained Qwen3-VL-4B-Instruct)",
            "text",
        ),
        PaperModel(
            "qwen3-vl-4b-grpo",
            (),
            False,
            f"openai:runs/rl/standard_grpo{_VLLM}",
            "the checkpoint of configs/standard_grpo.yaml (a trained Qwen3-VL-4B-Instruct)",
            "text",
        ),
        PaperModel(
            "spatialladder-3b",
            ("spatialladder-3b",),
            False,
            f"openai:hongxingli/SpatialLadder-3B{_VLLM}",
            "a Qwen2.5-VL-3B fine-tune: vLLM serves it",
        ),
        PaperModel(
            "spatial-mllm-4b",
            ("spatial-mllm-4b",),
            False,
            None,
            "adds a VGGT spatial encoder to Qwen2.5-VL: vLLM and transformers' Qwen2.5-VL "
            "class cannot run it; use the authors' code",
        ),
        PaperModel(
            "vst-7b-sft",
            ("vst-7b-sft",),
            False,
            f"openai:rayruiyang/VST-7B-SFT{_VLLM}",
            "a Qwen2.5-VL-7B fine-tune: vLLM serves it",
        ),
        PaperModel("tiger", (), True, None, "another tool-augmented system, not this tool"),
        PaperModel("pyspatial", (), True, None, "another tool-augmented system, not this tool"),
        PaperModel("gca", (), True, None, "another tool-augmented system, not this tool"),
    )
}


def paper_budget(model: PaperModel, benchmark: str) -> int:
    """The paper's render budget K: 3 on MindCube; on VSI-Bench and BLINK "up to two
    exploration iterations for proprietary models and up to three for Qwen3-VL-4B" (Table 2),
    which the T3RL and GRPO checkpoints are."""
    return 2 if model.proprietary and benchmark != "mindcube" else 3


@dataclass(frozen=True)
class PaperRow:
    """One row of a paper table on one benchmark.

    Args:
        table: ``"Table 1"``, ``"Table 2"`` or ``"Table 3"``.
        label: the row as the paper names it.
        model: the :data:`PAPER_MODELS` key.
        policy: ``think3d`` or ``no-tools`` (``other`` for another system's own method).
        benchmark: the report's benchmark (``mindcube``, ``vsibench``, ``blink``).
        subset: the benchmark subset of the run.
        max_renders: the render budget K of the paper's run (``None`` without Think3D).
        ablation: the Table 3 row, ``None`` for the full tool.
        values: report column → the paper's number (%).
    """

    table: str
    label: str
    model: str
    policy: str
    benchmark: str
    subset: str
    max_renders: int | None
    ablation: str | None
    values: Mapping[str, float]

    @property
    def reproducible(self) -> bool:
        """Whether think3d can run this row (another system's agent cannot be)."""
        return self.policy != "other" and PAPER_MODELS[self.model].spec is not None

    def command(self, out: str) -> str | None:
        """The ``think3d eval`` command of this row with the paper's protocol."""
        model = PAPER_MODELS[self.model]
        if not self.reproducible or model.spec is None:
            return None
        parts = [
            f"think3d eval --benchmark {self.benchmark} --subset {self.subset}",
            f"--model {model.spec}",
        ]
        if not model.names:
            parts.append(f"--paper-row {model.key}")
        if self.policy == "no-tools":
            parts.append("--policy no-tools")
        parts.append(f"--runs {PAPER_PROTOCOL.runs} --temperature {PAPER_PROTOCOL.temperature}")
        parts.append(f"--max-tokens {PAPER_PROTOCOL.max_tokens}")
        if self.policy == "think3d":
            parts.append(
                f"--max-renders {self.max_renders} --views {PAPER_PROTOCOL.views} "
                f"--backend {PAPER_PROTOCOL.backend}"
            )
            if model.protocol != "native":
                parts.append(f"--protocol {model.protocol}")
        if self.ablation:
            parts.append(f"--ablation {self.ablation}")
        parts.append(f"--out {out}")
        return " ".join(parts)


_MC = ("Among", "Rotation", "Around", "Overall")
_VSI = ("Route Plan", "Rel. Dir.", "Rel. Dist.", "App. Order", "Avg")


def _t1(label: str, model: str, policy: str, values: tuple[float, ...]) -> PaperRow:
    budget = paper_budget(PAPER_MODELS[model], "mindcube") if policy == "think3d" else None
    return PaperRow(
        "Table 1",
        label,
        model,
        policy,
        "mindcube",
        "tiny",
        budget,
        None,
        dict(zip(_MC, values, strict=True)),
    )


def _t2(label: str, model: str, think3d: bool, values: tuple[float, ...]) -> list[PaperRow]:
    policy = "think3d" if think3d else "no-tools"
    rows = []
    for benchmark, subset, numbers in (
        ("vsibench", "tiny", dict(zip(_VSI, values[:5], strict=True))),
        ("blink", "val", {"BLINK MV": values[5]}),
    ):
        budget = paper_budget(PAPER_MODELS[model], benchmark) if think3d else None
        rows.append(
            PaperRow("Table 2", label, model, policy, benchmark, subset, budget, None, numbers)
        )
    return rows


def _t3(row: int, blink: float, mindcube: float) -> list[PaperRow]:
    ablation = None if row == 4 else f"table3-row{row}"
    label = f"row {row} (GPT-4.1)"
    return [
        PaperRow("Table 3", label, "gpt-4.1", "think3d", "blink", "val", 2, ablation,
                 {"BLINK MV": blink}),
        PaperRow("Table 3", label, "gpt-4.1", "think3d", "mindcube", "tiny", 3, ablation,
                 {"Overall": mindcube}),
    ]  # fmt: skip


PAPER_ROWS: tuple[PaperRow, ...] = (
    # Table 1's specialized spatial models and other tool-augmented systems: one decimal.
    _t1("SpatialLadder-3B", "spatialladder-3b", "no-tools", (43.2, 35.0, 50.8, 43.5)),
    _t1("Spatial-MLLM-4B", "spatial-mllm-4b", "no-tools", (30.5, 39.0, 36.0, 33.5)),
    _t1("VST-7B-SFT", "vst-7b-sft", "no-tools", (35.9, 37.0, 50.8, 39.7)),
    _t1("Tiger", "tiger", "other", (26.7, 33.0, 28.3, 28.3)),
    _t1("PySpatial", "pyspatial", "other", (64.9, 41.8, 72.7, 62.3)),
    _t1("GCA", "gca", "other", (59.8, 82.0, 61.8, 64.2)),
    _t1("Gemini 2.5 Pro", "gemini-2.5-pro", "no-tools", (26.00, 85.50, 38.40, 47.00)),
    _t1("Think3D (Gemini 2.5 Pro)", "gemini-2.5-pro", "think3d", (49.67, 87.00, 62.75, 59.97)),
    _t1("GPT-4.1", "gpt-4.1", "no-tools", (43.50, 60.00, 47.50, 47.58)),
    _t1("Think3D (GPT-4.1)", "gpt-4.1", "think3d", (51.17, 63.00, 57.50, 55.25)),
    _t1("Qwen3-VL-4B Instruct", "qwen3-vl-4b-instruct", "no-tools", (27.83, 30.50, 32.50, 29.83)),
    _t1("Think3D (Qwen3-VL-4B)", "qwen3-vl-4b-instruct", "think3d", (30.33, 32.00, 20.50, 27.33)),
    _t1("Qwen3-VL-4B T3RL", "qwen3-vl-4b-t3rl", "no-tools", (28.00, 34.50, 30.75, 30.00)),
    _t1("Think3D (Qwen3-VL-4B T3RL)", "qwen3-vl-4b-t3rl", "think3d", (32.50, 39.00, 32.50, 33.58)),
    _t1("Qwen3-VL-4B GRPO", "qwen3-vl-4b-grpo", "no-tools", (26.00, 37.50, 31.80, 29.58)),
    *_t2("GPT-4.1", "gpt-4.1", False, (40.80, 40.63, 43.30, 68.00, 48.18, 36.84)),
    *_t2("Think3D (GPT-4.1)", "gpt-4.1", True, (45.26, 45.30, 46.00, 68.00, 51.14, 63.91)),
    *_t2("Gemini-2.5-Pro", "gemini-2.5-pro", False, (45.58, 28.67, 50.67, 55.73, 45.16, 47.37)),
    *_t2(
        "Think3D (Gemini-2.5-Pro)",
        "gemini-2.5-pro",
        True,
        (46.93, 37.30, 54.00, 68.24, 51.61, 50.38),
    ),
    *_t2(
        "Qwen3-VL-4B",
        "qwen3-vl-4b-instruct",
        False,
        (34.69, 40.67, 35.33, 42.44, 38.28, 47.87),
    ),
    *_t2(
        "Think3D (Qwen3-VL-4B)",
        "qwen3-vl-4b-instruct",
        True,
        (30.61, 44.00, 29.33, 52.38, 39.08, 48.62),
    ),
    *_t2("Qwen3-VL-4B T3RL", "qwen3-vl-4b-t3rl", False, (27.89, 30.67, 32.00, 42.86, 33.36, 46.11)),
    *_t2(
        "Think3D (Qwen3-VL-4B T3RL)",
        "qwen3-vl-4b-t3rl",
        True,
        (36.73, 39.00, 44.67, 61.22, 45.41, 53.39),
    ),
    *_t2("Qwen3-VL-4B GRPO", "qwen3-vl-4b-grpo", False, (28.57, 38.00, 36.00, 30.61, 33.30, 52.38)),
    *_t3(1, 41.17, 50.16),
    *_t3(2, 55.46, 51.90),
    *_t3(3, 61.65, 52.46),
    *_t3(4, 63.91, 55.25),
)

MINDCUBE_COMPOSITION_NOTE = (
    "MindCube-1K here is the whole tinybench (1,050: among 600, around 250, rotation 200). "
    "The paper's cells fit Among 600 and Rotation 200 in every row, but Around fits 250 items "
    "in only one row (47.50 % of 250 = 118.75); seven of nine Around cells fit 400, and six "
    "rows' Overall is the mean weighted 600 : 200 : 400, so the paper's Around set may differ."
)
"""Printed beneath a MindCube paper row (``docs/reproducing.md`` gives the counts)."""

_SNAPSHOT = re.compile(r"-\d{4}-\d{2}-\d{2}$")
_BACKENDS = ("openai:", "gemini:", "hf:")


def paper_model_key(settings: Mapping[str, Any]) -> str | None:
    """The paper's model a run stands for: its declared ``paper_row``, else the model whose
    name the run's model name is, exactly (see the module docstring)."""
    declared = settings.get("paper_row")
    if declared:
        return str(declared).lower() if str(declared).lower() in PAPER_MODELS else None
    name = str(settings.get("model") or "")
    for prefix in _BACKENDS:
        name = name.removeprefix(prefix)
    name = name.partition("@")[0].rstrip("/").rsplit("/", 1)[-1].lower()
    name = _SNAPSHOT.sub("", name)
    for model in PAPER_MODELS.values():
        if name in model.names:
            return model.key
    return None


@dataclass(frozen=True)
class PaperComparison:
    """A paper row a run reproduces, and how the run's protocol differs from the paper's
    (``differences``: empty when the numbers are comparable)."""

    row: PaperRow
    differences: tuple[tuple[str, str, str], ...]
    """(setting, the paper's value, the run's value) for each setting that differs."""

    @property
    def comparable(self) -> bool:
        return not self.differences

    def describe(self) -> str:
        """``paper: 3 runs, T = 1; this run: 1 run, T = 0`` (empty when comparable)."""
        if self.comparable:
            return ""
        paper = ", ".join(f"{name} {ours}" for name, ours, _ in self.differences)
        run = ", ".join(f"{name} {theirs}" for name, _, theirs in self.differences)
        return f"paper: {paper}; this run: {run}"


def _number(value: Any) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return "none" if value is None else str(value)


_SAME_ITEMS = {("blink", "tiny"): "val"}
"""Subset names that load the same items: BLINK's ``tiny`` is its whole val split."""


def _differences(settings: Mapping[str, Any], row: PaperRow) -> tuple[tuple[str, str, str], ...]:
    subset = settings.get("subset")
    subset = _SAME_ITEMS.get((row.benchmark, str(subset)), subset)
    expected: list[tuple[str, Any, Any]] = [
        ("subset", row.subset, subset),
        ("runs", PAPER_PROTOCOL.runs, settings.get("runs")),
        ("T =", PAPER_PROTOCOL.temperature, settings.get("temperature")),
        ("tokens/turn", PAPER_PROTOCOL.max_tokens, settings.get("max_tokens")),
    ]
    if row.policy == "think3d":
        expected += [
            ("K =", row.max_renders, settings.get("max_renders")),
            ("views", PAPER_PROTOCOL.views, settings.get("views")),
            ("backend", PAPER_PROTOCOL.backend, settings.get("backend")),
            # Runs from before tool sets existed had render_view alone: the paper's set.
            ("tools", PAPER_PROTOCOL.tools, settings.get("tools", "think3d")),
        ]
    differences = []
    for name, paper, run in expected:
        same = (
            isinstance(run, int | float) and float(run) == float(paper)
            if isinstance(paper, int | float)
            else run == paper
        )
        if not same:
            differences.append((name, _number(paper), _number(run)))
    return tuple(differences)


def compare(settings: Mapping[str, Any], benchmark: str) -> list[PaperComparison]:
    """The paper rows a run (its ``config.json`` as ``settings``) stands for on ``benchmark``,
    each with what of the protocol differs."""
    model = paper_model_key(settings)
    if model is None or settings.get("benchmark") != benchmark:
        return []
    policy = settings.get("policy")
    ablation = settings.get("ablation")
    ablation = None if ablation in (None, "table3-row4") else ablation
    rows = [
        row
        for row in PAPER_ROWS
        if (row.model, row.policy, row.benchmark, row.ablation)
        == (model, policy, benchmark, ablation)
    ]
    # A Table 3 row 4 run is also Tables 1/2's Think3D run: show each number once.
    kept: list[PaperRow] = []
    for row in rows:
        if not any(row.values.items() <= other.values.items() for other in kept):
            kept.append(row)
    return [PaperComparison(row, _differences(settings, row)) for row in kept]
