"""What every ``think3d`` command shares: the Typer apps, the consoles, option types and
the helpers that turn options into think3d objects."""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from think3d.errors import Think3DError
from think3d.limits import MAX_TURN_TOKENS, MAX_VIDEO_FRAMES
from think3d.threads import default_threads, limit_threads

if TYPE_CHECKING:
    from think3d.agent.build import AgentSettings
    from think3d.geometry import ViewMode, ViewOptions
    from think3d.recon.base import BackendOptions

# Literal aliases, written here rather than imported: typer needs them at import time, and
# importing think3d.agent would load numpy for `think3d --help`. test_public_api checks that
# they equal the library's.
ViewPreset = Literal["ours", "paper"]
ProtocolName = Literal["native", "text"]
PolicyName = Literal[
    "think3d",
    "no-tools",
    "self-refine",
    "self-review",
    "fixed",
    "random",
    "random-uniform",
    "geometry",
]
Ablation = Literal["table3-row1", "table3-row2", "table3-row3", "table3-row4"]
Dtype = Literal["auto", "fp32", "bf16"]
BENCHMARK_NAMES = ("mindcube", "blink", "vsibench")
"""The benchmark registry's names (think3d.bench.benchmarks), for the options' help; the
commands themselves check a name against the registry."""
BenchmarkOption = Annotated[
    str, typer.Option(help=", ".join(BENCHMARK_NAMES) + " (think3d.bench.benchmarks).")
]

app = typer.Typer(
    name="think3d",
    help="Think with space: reconstruct scenes, render novel views, reason over them.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# No console markup: what is printed holds text from files, servers and models, where
# "[/x]" would raise rich's MarkupError (a traceback instead of the one error line) and
# "[link=…]" would style the terminal. Styles are given as Text parts (:func:`styled`).
console = Console(stderr=True, markup=False)
output = Console(markup=False)


def styled(style: str, head: str, rest: object = "") -> Text:
    """``head`` in ``style``, then ``rest`` as plain text (never read as markup)."""
    return Text.assemble((head, style), f" {rest}" if rest != "" else "")


# No default value here: ``None`` is recon.default_backend(), read when the command runs, so
# that THINK3D_BACKEND sets the default of every command (and of the MCP tool) alike.
BackendOption = Annotated[
    str | None,
    typer.Option(
        help="Reconstruction backend: pi3 (the paper's), da3 (CPU-fast) or colmap "
        "[default: $THINK3D_BACKEND, else pi3]."
    ),
]
PresetOption = Annotated[
    Literal["small", "base"], typer.Option(help="da3: small (34 M) or base (135 M).")
]
WeightsOption = Annotated[
    Path | None, typer.Option(help="Reconstruction weights (else the backend's variable or hub).")
]
DeviceOption = Annotated[str, typer.Option(help="Reconstruction device: auto, cpu, cuda, ...")]
FramesOption = Annotated[
    int, typer.Option(min=1, max=MAX_VIDEO_FRAMES, help="Frames to sample from --video.")
]

# The agent's options, shared by ask, eval and serve; Literal types give typer its choices.
PolicyOption = Annotated[
    PolicyName,
    typer.Option(
        help="think3d (the tool), or a baseline: no-tools, self-refine (the paper's: feedback "
        "and refinement prompts), self-review (ours), fixed, random (the supplement's: eight "
        "candidate views), random-uniform (ours), geometry (ours: no model; BLINK "
        "Multi-view's left/right from camera_pose alone)."
    ),
]
ViewsOption = Annotated[
    ViewPreset,
    typer.Option("--views", help="'ours' or 'paper' (Eq. 3 about the mean, no back-off; Eq. 4)."),
]
ProtocolOption = Annotated[
    ProtocolName | None,
    typer.Option(help="'native' tool calls or 'text' <tool_call> tags [default: the model's]."),
]
AblationOption = Annotated[
    Ablation | None,
    typer.Option(help="A Table 3 row: table3-row1 (3D rec. only) ... table3-row4 (all)."),
]
ApiKeyOption = Annotated[
    str | None, typer.Option(help="API key (else OPENAI_API_KEY / GEMINI_API_KEY).")
]
TimeoutOption = Annotated[float, typer.Option(help="Seconds per model request.")]
MaxImagesOption = Annotated[
    int | None,
    typer.Option(
        min=1,
        help="Most images per request (the server's limit, e.g. vLLM --limit-mm-per-prompt): "
        "older renders are dropped from the context, and the model told so [default: none].",
    ),
]
ToolsOption = Annotated[
    str,
    typer.Option(
        "--tools",
        help="think3d (render_view alone: the paper's), spatial (+ camera_pose, locate, "
        "measure, top_down_map), code (+ run_python: the model's code in a sandboxed kernel) "
        "or a comma-separated list, e.g. render_view,camera_pose.",
    ),
]
MaxToolCallsOption = Annotated[
    int,
    typer.Option(
        min=0, max=64, help="Budget of the text tools (camera_pose, locate, measure), besides K."
    ),
]
MaxTokensOption = Annotated[
    int, typer.Option(min=1, help="Tokens per model turn (the paper's 1,024).")
]

SceneArgument = Annotated[Path, typer.Argument(help="A scene .npz (see `think3d demo-scene`).")]

AGENT_FLAGS: dict[str, tuple[Any, Any]] = {
    "model": (
        Annotated[
            str, typer.Option(help="openai:MODEL[@URL], gemini:MODEL or hf:REPO (see README).")
        ],
        "",
    ),
    "api_key": (ApiKeyOption, None),
    "max_renders": (
        Annotated[
            int,
            typer.Option(
                min=0, max=64, help="Render budget K (paper: 3; 2 for GPT-4.1/Gemini on VSI/BLINK)."
            ),
        ],
        3,
    ),
    "policy": (PolicyOption, "think3d"),
    "protocol": (ProtocolOption, None),
    "view_preset": (ViewsOption, "ours"),
    "ablation": (AblationOption, None),
    "max_images": (MaxImagesOption, None),
    "tools": (ToolsOption, "think3d"),
    "max_tool_calls": (MaxToolCallsOption, 8),
    "max_tokens": (MaxTokensOption, MAX_TURN_TOKENS),
    "backend": (BackendOption, None),
    "preset": (PresetOption, "small"),
    "weights": (WeightsOption, None),
    "device": (DeviceOption, "auto"),
    "timeout": (TimeoutOption, 120.0),
    "code_sandbox": (
        Annotated[
            Literal["bubblewrap", "none"],
            typer.Option(
                help="Where run_python's code runs: bubblewrap (the OS sandbox) or none (a "
                "plain subprocess with your permissions: only for code you trust)."
            ),
        ],
        "bubblewrap",
    ),
    "cell_timeout": (
        Annotated[
            float,
            typer.Option(min=0.1, max=600, help="Seconds per run_python cell (then a restart)."),
        ],
        30.0,
    ),
}
"""The agent's flags of ``ask``, ``eval`` and ``serve``, declared once: name → (typer type,
default). :func:`agent_flags` adds them to a command as one :class:`AgentFlags`."""


@dataclass(frozen=True)
class AgentFlags:
    """The values of :data:`AGENT_FLAGS` on one command line."""

    model: str
    api_key: str | None
    max_renders: int
    policy: str
    protocol: str | None
    view_preset: str
    ablation: str | None
    max_images: int | None
    tools: str
    max_tool_calls: int
    max_tokens: int
    backend: str | None
    preset: Literal["small", "base"]
    weights: Path | None
    device: str
    timeout: float
    code_sandbox: Literal["bubblewrap", "none"]
    cell_timeout: float

    def settings(self, **extra: Any) -> AgentSettings:
        """The agent these flags describe (``extra``: a command's own settings, such as
        ``eval``'s temperature)."""
        return _agent_settings(
            self.model,
            api_key=self.api_key,
            timeout=self.timeout,
            policy=self.policy,
            protocol=self.protocol,
            max_renders=self.max_renders,
            max_images=self.max_images,
            max_tokens=self.max_tokens,
            view_preset=self.view_preset,
            ablation=self.ablation,
            tools=self.tools,
            max_tool_calls=self.max_tool_calls,
            backend=_backend_options(self.backend, self.weights, self.device, self.preset),
            code_sandbox=self.code_sandbox,
            cell_timeout=self.cell_timeout,
            **extra,
        )


def agent_flags(command: Callable[..., None]) -> Callable[..., None]:
    """``command`` with the agent's flags (:data:`AGENT_FLAGS`), which it receives as one
    ``agent: AgentFlags``. A flag the command declares itself (its own help; ``serve``'s
    required ``--model``) is the command's declaration, and the command gets its value too."""
    own = inspect.signature(command, eval_str=True)
    declared = [p for p in own.parameters.values() if p.name != "agent"]
    names = {p.name for p in declared}
    added = [
        inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=kind)
        for name, (kind, default) in AGENT_FLAGS.items()
        if name not in names
    ]

    @functools.wraps(command)
    def run(**given: Any) -> None:
        flags = AgentFlags(**{name: given[name] for name in AGENT_FLAGS})
        command(agent=flags, **{key: value for key, value in given.items() if key in names})

    # Typer reads the options from the signature (inspect.signature honours __signature__).
    parameters = [*declared, *added]
    run.__signature__ = own.replace(parameters=parameters)  # type: ignore[attr-defined]
    run.__annotations__ = {p.name: p.annotation for p in parameters} | {"return": None}
    return run


@app.callback()
def _configure(
    threads: Annotated[
        int | None,
        typer.Option(help="CPU threads for BLAS and numba (default: THINK3D_THREADS or 1)."),
    ] = None,
) -> None:
    limit_threads(threads if threads is not None else default_threads())


cache_app = typer.Typer(help="The reconstruction cache.", no_args_is_help=True)
app.add_typer(cache_app, name="cache")
rl_app = typer.Typer(help="Think3D-RL: data and training curves.", no_args_is_help=True)
app.add_typer(rl_app, name="rl")


def _shard(shard: str) -> tuple[int, int]:
    """``"i/n"`` → ``(i, n)``: this process takes every n-th item, starting at i."""
    index, _, count = shard.partition("/")
    if not (index.isdigit() and count.isdigit() and int(index) < int(count)):
        raise Think3DError(f"--shard {shard!r}: use i/n with 0 <= i < n, e.g. 0/4")
    return int(index), int(count)


def _check_inputs(images: list[Path] | None, video: Path | None) -> None:
    if bool(images) == (video is not None):
        raise Think3DError("pass either IMAGES... or --video FILE (with --frames N)")


def _model_name(spec: str) -> str:
    """A model spec's model name, for progress lines (no backend prefix, no server URL); an
    invalid spec is the spec parser's one-line error."""
    from think3d.models.spec import parse_model_spec

    return parse_model_spec(spec).model if spec else "geometry (no model)"


def _backend_options(
    backend: str | None,
    weights: Path | None,
    device: str,
    preset: Literal["small", "base"] = "small",
    dtype: Dtype = "auto",
) -> BackendOptions:
    """The reconstruction options of a command line (threads: the CLI's ``--threads``)."""
    from think3d.recon.base import BackendOptions, default_backend
    from think3d.threads import current_threads

    return BackendOptions(
        name=backend or default_backend(),
        preset=preset,
        weights=weights,
        device=device,
        dtype=dtype,
        threads=current_threads(),
    )


def _agent_settings(
    model: str, *, timeout: float, backend: BackendOptions | None, **options: Any
) -> AgentSettings:
    """The agent of a command line; the numbers typer cannot bound are checked by flag name."""
    from think3d.agent.build import AgentSettings

    if not model and options.get("policy") != "geometry":
        raise Think3DError(
            "--model is required, e.g. --model openai:gpt-4.1 or "
            "--model openai:Qwen/Qwen3-VL-4B-Instruct@http://localhost:8000/v1"
        )
    _check_finite(positive=True, timeout=timeout)
    return AgentSettings(model=model, timeout=timeout, backend=backend, **options)


def _view_options(view_preset: str, zoom: float, back_off: bool, fov: float) -> ViewOptions:
    """``--views paper`` is the paper's Eq. 3/4 exactly; ``ours`` takes the fine options."""
    from think3d.geometry import ViewOptions

    if view_preset == "paper" and fov != 110.0:
        raise Think3DError("--views paper keeps the anchor's intrinsics; drop --fov")
    if view_preset not in ("ours", "paper"):
        raise Think3DError(f"--views: {view_preset!r}; use 'ours' or 'paper'")
    # "paper": no back-off, whatever --back-off says.
    return ViewOptions.preset(view_preset, zoom=zoom, back_off=back_off, ego_fov_deg=fov)


def _check_finite(*, positive: bool = False, **values: float) -> None:
    """Numbers from the command line that typer reads as floats but nothing can use (``nan``,
    ``inf``, negative prices; with ``positive``, also 0, as for a timeout)."""
    for name, value in values.items():
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            flag = "--" + name.replace("_", "-")
            bound = "> 0" if positive else "≥ 0"
            raise Think3DError(f"{flag}: must be a finite number {bound}, got {value}")


def _view_mode(mode: str) -> ViewMode:
    if mode == "global":
        return "global"
    if mode == "ego":
        return "ego"
    raise Think3DError(f"--mode: {mode!r} is not a view mode; use 'global' or 'ego'")


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )


def _error(message: str) -> None:
    """One line on stderr: newlines in a message (from a file, a server) are flattened."""
    flat = " ".join(message.split())
    console.print(styled("bold red", "error:", flat), highlight=False, soft_wrap=True)
