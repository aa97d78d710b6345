"""The ``think3d`` command.

Every command prints progress and results through rich; an error is one line saying what is
wrong and how to fix it (exit code 2), never a traceback. ``THINK3D_DEBUG=1`` shows tracebacks.
The commands live in one module per area (``scenes``, ``recon``, ``agent``, ``bench``, ``rl``,
``serve``); ``_app`` holds what they share.
"""

from __future__ import annotations

import importlib
import os

import typer

from think3d._redact import redact_text
from think3d.cli._app import _error, app
from think3d.errors import Think3DError

# Importing a module registers its commands; `think3d --help` lists them in this order.
for _module in ("scenes", "recon", "agent", "bench", "rl", "serve"):
    importlib.import_module(f"think3d.cli.{_module}")

__all__ = ["app", "main"]


def main() -> None:
    """Entry point of the ``think3d`` console script.

    Exit codes: 0 success; 2 a one-line error (bad input, missing file or key, usage, failed
    samples); 1 an internal error (a bug: one line too, ``THINK3D_DEBUG=1`` for the traceback).
    """
    debug = bool(os.environ.get("THINK3D_DEBUG"))
    try:
        code = app(standalone_mode=False)
    except typer.Exit as exc:  # a command that chose its code
        raise SystemExit(exc.exit_code) from None
    except (typer.Abort, KeyboardInterrupt):
        _error("interrupted; rerun the same command to resume an evaluation")
        raise SystemExit(130) from None
    except typer.exceptions.TyperException as exc:  # usage: unknown option, value out of range
        if debug:
            raise
        context = getattr(exc, "ctx", None)
        command = f"{context.command_path} --help" if context else "think3d --help"
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        if not message.strip():  # no arguments at all: the help was printed
            raise SystemExit(2) from None
        _error(f"{redact_text(message)} (see `{command}`)")
        raise SystemExit(2) from None
    except (Think3DError, OSError) as exc:
        if debug:
            raise
        _error(redact_text(str(exc)))
        raise SystemExit(2) from None
    except Exception as exc:  # a bug: still one line, never a traceback
        if debug:
            raise
        _error(
            f"internal error ({type(exc).__name__}: {redact_text(str(exc))[:300]}); rerun with "
            "THINK3D_DEBUG=1 for the traceback and report it"
        )
        raise SystemExit(1) from None
    if isinstance(code, int) and code:  # standalone_mode=False returns --help's and Exit's code
        raise SystemExit(code)
