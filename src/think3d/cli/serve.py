"""``think3d`` commands. Serving: the MCP server and the OpenAI-compatible endpoint."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, Literal

import typer

from think3d.cli._app import (
    AgentFlags,
    _model_name,
    agent_flags,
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
    code_sandbox: Annotated[
        Literal["bubblewrap", "none"],
        typer.Option(
            help="Where run_python's code runs: bubblewrap (the OS sandbox) or none (a plain "
            "subprocess with your permissions: only for code you trust)."
        ),
    ] = "bubblewrap",
) -> None:
    """Serve the 3D toolkit (reconstruct, render_view, ...) to MCP clients (Claude, Cursor, ...)."""
    from think3d.serve.mcp_tools import SceneStore, build_mcp_server, default_roots, run_stdio
    from think3d.threads import current_threads

    store = SceneStore(
        roots=default_roots(root), threads=current_threads(), code_sandbox=code_sandbox
    )
    server = build_mcp_server(store)
    try:
        if not http:
            import anyio

            anyio.run(run_stdio, server)
            return
        _serve_http(server, store, host, port, token)
    finally:
        store.close_kernels()  # run_python's kernels end with the server


def _serve_http(server: Any, store: Any, host: str, port: int, token: str | None) -> None:
    """``think3d mcp --http``: streamable HTTP, whole bodies first, a bearer guard."""
    import uvicorn

    from think3d.serve.mcp_tools import bearer_guard, whole_bodies

    secret = token or os.environ.get("THINK3D_MCP_TOKEN")
    from think3d._checks import is_loopback

    if not is_loopback(host) and not secret:
        raise Think3DError(
            f"--host {host} exposes the server beyond this machine: set --token or "
            "THINK3D_MCP_TOKEN (clients then send 'Authorization: Bearer TOKEN')"
        )
    app = whole_bodies(server.streamable_http_app(host=host))
    if secret:
        app = bearer_guard(app, secret)
    roots = ", ".join(map(str, store.roots))
    console.print(f"think3d MCP server on http://{host}:{port}/mcp (roots: {roots})")
    uvicorn.run(app, host=host, port=port, log_level="warning")


@app.command()
@agent_flags
def serve(
    agent: AgentFlags,
    model: Annotated[str, typer.Option(help="The backend model spec (see README).")],
    host: Annotated[str, typer.Option(help="Address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port.")] = 8100,
    out: Annotated[Path, typer.Option(help="Folder for the trajectories.")] = Path("runs/serve"),
    concurrency: Annotated[
        int, typer.Option(min=1, max=1024, help="Episodes in flight at once.")
    ] = 16,
    fetch_urls: Annotated[
        bool,
        typer.Option(
            help="Fetch http(s) image URLs (off: data URLs only); loopback, link-local and "
            "private addresses are refused."
        ),
    ] = False,
    fetch_urls_allow_private: Annotated[
        bool,
        typer.Option(
            help="With --fetch-urls, also fetch from loopback, link-local and private "
            "addresses (other services of this machine or network)."
        ),
    ] = False,
    reply: Annotated[
        Literal["answer", "full"],
        typer.Option(
            help="answer: the reply's content is the episode's answer alone, in the form the "
            "request's instruction asks for (what harnesses score); full: the whole final text."
        ),
    ] = "answer",
) -> None:
    """Serve Think3D(model) as an OpenAI-compatible chat model (lmms-eval, VLMEvalKit, ...)."""
    from think3d._io import writable_folder
    from think3d.agent.build import build_agent

    writable_folder(out, "--out")  # every request saves there: refuse now, not per request
    from think3d.serve.chat_endpoint import ServeSettings, build_app, served_name

    think3d_agent = build_agent(agent.settings())
    settings = ServeSettings(
        name=served_name(model),
        out=out,
        concurrency=concurrency,
        fetch_urls=fetch_urls,
        fetch_urls_allow_private=fetch_urls_allow_private,
        reply=reply,
    )
    import uvicorn

    console.print(
        f"Think3D({_model_name(model)}) as {settings.name} on http://{host}:{port}/v1 "
        f"(trajectories in {out})"
    )
    uvicorn.run(build_app(think3d_agent, settings), host=host, port=port, log_level="warning")
