"""``think3d`` commands. Serving: the MCP server and the OpenAI-compatible endpoint."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from think3d.cli._app import (
    DEFAULT_BACKEND,
    BackendOption,
    DeviceOption,
    PresetOption,
    WeightsOption,
    _check_finite,
    _reconstructor,
    _tool,
    app,
    console,
)
from think3d.errors import Think3DError


@app.command()
def mcp(
    root: Annotated[
        list[Path] | None,
        typer.Option(help="A folder clients may read images, videos and scenes from (repeat)."),
    ] = None,
    http: Annotated[bool, typer.Option(help="Streamable HTTP instead of stdio.")] = False,
    host: Annotated[str, typer.Option(help="HTTP: the address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="HTTP: the port.")] = 8765,
    token: Annotated[
        str | None,
        typer.Option(help="HTTP: require 'Authorization: Bearer TOKEN' (else THINK3D_MCP_TOKEN)."),
    ] = None,
) -> None:
    """Serve the 3D toolkit (reconstruct, render_view, ...) to MCP clients (Claude, Cursor, ...)."""
    from think3d.serve.mcp_tools import SceneStore, bearer_guard, build_mcp_server, default_roots
    from think3d.threads import current_threads

    threads = current_threads()
    store = SceneStore(
        roots=default_roots(root),
        backend_options={name: {"threads": threads} for name in ("pi3", "da3", "colmap")},
    )
    server = build_mcp_server(store)
    if not http:
        server.run("stdio")
        return
    import uvicorn

    secret = token or os.environ.get("THINK3D_MCP_TOKEN")
    loopback = host in ("127.0.0.1", "localhost", "::1")
    if not loopback and not secret:
        raise Think3DError(
            f"--host {host} exposes the server beyond this machine: set --token or "
            "THINK3D_MCP_TOKEN (clients then send 'Authorization: Bearer TOKEN')"
        )
    app = server.streamable_http_app(host=host)
    if secret:
        app = bearer_guard(app, secret)
    roots = ", ".join(map(str, store.roots))
    console.print(f"think3d MCP server on http://{host}:{port}/mcp (roots: {roots})")
    uvicorn.run(app, host=host, port=port, log_level="warning")


@app.command()
def serve(
    model: Annotated[str, typer.Option(help="The backend model spec (see README).")],
    api_key: Annotated[str | None, typer.Option(help="Backend API key.")] = None,
    max_renders: Annotated[int, typer.Option(min=0, max=64, help="Render budget K.")] = 3,
    policy: Annotated[str, typer.Option(help="think3d, no-tools, self-refine, fixed, random.")] = (
        "think3d"
    ),
    protocol: Annotated[str | None, typer.Option(help="native or text.")] = None,
    views: Annotated[str, typer.Option(help="'ours' or 'paper'.")] = "ours",
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
    host: Annotated[str, typer.Option(help="Address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port.")] = 8100,
    out: Annotated[Path, typer.Option(help="Folder for the trajectories.")] = Path("runs/serve"),
    concurrency: Annotated[
        int, typer.Option(min=1, max=1024, help="Episodes in flight at once.")
    ] = 16,
    fetch_urls: Annotated[
        bool, typer.Option(help="Fetch http(s) image URLs (off: data URLs only).")
    ] = False,
    timeout: Annotated[float, typer.Option(help="Seconds per backend request.")] = 120.0,
) -> None:
    """Serve Think3D(model) as an OpenAI-compatible chat model (lmms-eval, VLMEvalKit, ...)."""
    from think3d.agent import Policy, Think3DAgent
    from think3d.models.spec import create_model, parse_model_spec
    from think3d.serve.chat_endpoint import ServeSettings, build_app, served_name

    _check_finite(positive=True, timeout=timeout)
    spec = parse_model_spec(model)
    chat = create_model(spec, api_key=api_key, timeout=timeout)
    agent = Think3DAgent(
        chat,
        protocol=protocol or spec.default_protocol,  # type: ignore[arg-type]
        max_renders=max_renders,
        policy=Policy(policy),  # type: ignore[arg-type]
        tool=_tool(None, views),
    )
    reconstructor = (
        None
        if policy in ("no-tools", "self-refine")
        else _reconstructor(backend, weights, device, preset)
    )
    settings = ServeSettings(
        name=served_name(model), out=out, concurrency=concurrency, fetch_urls=fetch_urls
    )
    import uvicorn

    console.print(
        f"Think3D({spec.model}) as {settings.name} on http://{host}:{port}/v1 "
        f"(trajectories in {out})"
    )
    uvicorn.run(
        build_app(agent, reconstructor or backend, settings),
        host=host,
        port=port,
        log_level="warning",
    )
