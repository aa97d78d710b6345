"""The render kernels compiled ahead of time, so that a process renders without importing numba.

Importing numba and loading its cache of the kernels costs about 0.45 s on a small machine,
which every ``think3d`` command that renders used to pay before its first frame. ``build()``
(run by ``think3d warmup``, which the install runs) compiles the very functions of
``think3d._kernels`` with numba's ahead-of-time compiler into one extension module; ``kernels()``
then imports that module (a millisecond) and falls back to the JIT kernels, which import numba,
when it is missing, stale or unloadable. One source, two ways to compile it: the results are
identical (tested).

The module is specialised for this CPU, like numba's JIT cache, and its file name carries a
fingerprint of everything it depends on (the kernels' source, this file, the Python ABI and
the CPU's name and feature flags from ``/proc/cpuinfo``): a changed kernel, another
interpreter or a venv copied to another machine finds no module under its own name and uses
the JIT until the next warm-up. Where the CPU cannot be read (not Linux), the JIT is used.
It is built where numba keeps its cache: ``$NUMBA_CACHE_DIR`` when set, else the package's
``__pycache__`` or, for an install the user cannot write, ``~/.cache/think3d/kernels``; it is
looked for in all three (a ``NUMBA_CACHE_DIR`` set after the install's warm-up still finds the
module the warm-up built).

Beside the module, the build records a digest of the file (``<module>.blake2b``); a module is
loaded only when its bytes match it. A truncated module would otherwise kill the process with
SIGBUS when it is mapped, and a foreign file under the right name with the right symbols would
render differently. Which kernels a process uses is logged once (``think3d._aot``, INFO) and
told by :func:`kernels_in_use`.
"""

from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

try:  # the C module behind hashlib.blake2b: 0.4 ms to import where hashlib takes 6 ms, and
    # this runs before every process's first frame
    from _blake2 import blake2b
except ImportError:  # another Python implementation
    from hashlib import blake2b

__all__ = ["build", "kernels", "kernels_in_use", "module_path"]
_PACKAGE = Path(__file__).resolve().parent
_SOURCES = (_PACKAGE / "_kernels.py", Path(__file__).resolve())
_PREFIX = "_think3d_kernels_"
_EXPORTS = (
    "zbuffer_centers", "min_filter_rows", "min_filter_columns", "stamp_larger", "resolve",
    "draw_segment", "draw_segments",
)  # fmt: skip


def _cpu_fingerprint() -> str | None:
    """The CPU's model and feature flags as Linux reports them; ``None`` where it does not
    (code specialised for one CPU must not run on another, so elsewhere the JIT is used)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            lines = [line for line in cpuinfo if line.startswith(("model name", "flags"))]
    except OSError:
        return None
    return "".join(sorted(set(lines))) or None


@functools.cache
def module_path() -> Path | None:
    """Where the compiled module of the current kernels belongs (it may not exist yet);
    ``None`` where the CPU cannot be told (not Linux)."""
    cpu = _cpu_fingerprint()
    if cpu is None:
        return None
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]  # the ABI and the platform
    digest = blake2b(digest_size=16)
    for source in _SOURCES:
        digest.update(source.read_bytes())
    digest.update(sys.version.encode())
    digest.update(suffix.encode())
    digest.update(cpu.encode())
    file_name = f"{_PREFIX}{digest.hexdigest()}{suffix}"
    built = _built(file_name)
    if built:  # a module already built, wherever it was put
        return built[0]
    folders = _folders()
    for folder in folders:  # else where a build can write
        if _writable(folder):
            return folder / file_name
    return folders[-1] / file_name


def _built(file_name: str) -> list[Path]:
    """The modules named ``file_name`` that exist, in :func:`_folders` order."""
    return [folder / file_name for folder in _folders() if (folder / file_name).is_file()]


def _folders() -> list[Path]:
    """Where compiled modules live, in the order they are looked for and built: numba's cache
    ``$NUMBA_CACHE_DIR`` when set, the package's ``__pycache__``, then (for an install this
    user cannot write) the user's cache folder."""
    user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    folders = [_PACKAGE / "__pycache__", user_cache / "think3d" / "kernels"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        folders.insert(0, Path(os.environ["NUMBA_CACHE_DIR"]))
    return folders


def _digest_path(module: Path) -> Path:
    return module.with_name(module.name + ".blake2b")


def _file_digest(data: bytes) -> str:
    return blake2b(data, digest_size=32).hexdigest()


def _writable(folder: Path) -> bool:
    """``folder`` exists and can be written, or can be created."""
    while not folder.exists():
        if folder.parent == folder:
            return False
        folder = folder.parent
    return folder.is_dir() and os.access(folder, os.W_OK | os.X_OK)


def _load(path: Path) -> ModuleType | None:
    """The extension module at ``path``, or ``None`` when its bytes are not the ones its build
    recorded (truncated, foreign, or built before digests were recorded), it does not load or
    it lacks a kernel."""
    try:
        recorded = _digest_path(path).read_text(encoding="ascii").strip()
        actual = _file_digest(path.read_bytes())  # read, not mapped: a short file is no SIGBUS
    except (OSError, UnicodeDecodeError):
        _warn(f"the compiled render kernels at {path} have no recorded digest; using the JIT "
              "(run think3d warmup to rebuild them)")  # fmt: skip
        return None
    if actual != recorded:
        _warn(f"the compiled render kernels at {path} are not the file their build recorded "
              "(truncated or replaced); using the JIT (run think3d warmup to rebuild)")  # fmt: skip
        return None
    name = path.name.split(".")[0]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        return None
    try:
        module = importlib.util.module_from_spec(spec)  # the dlopen happens here
        spec.loader.exec_module(module)
    except ImportError as error:  # a broken or foreign file: the JIT kernels still work
        _warn(f"the compiled render kernels at {path} do not load ({error}); using the JIT")
        return None
    if not all(hasattr(module, kernel) for kernel in _EXPORTS):
        _warn(f"the compiled render kernels at {path} are incomplete; using the JIT")
        return None
    return module


def _warn(message: str) -> None:
    import logging  # only on this rare path: 3 ms before a first frame otherwise

    logging.getLogger(__name__).warning(message)


_in_use = "not chosen yet"


def kernels_in_use() -> str:
    """Which kernels this process renders with: ``compiled <path>`` or ``jit (<why>)``."""
    kernels()
    return _in_use


@functools.cache
def kernels() -> Any:
    """The kernel functions: the first ahead-of-time module built for this setup that loads
    (see :func:`_folders`), else ``think3d._kernels`` (numba JIT). ``THINK3D_KERNELS=jit``
    forces the latter."""
    global _in_use
    if os.environ.get("THINK3D_KERNELS", "").lower() == "jit":
        why = "THINK3D_KERNELS=jit"
    else:
        path = module_path()
        why = "not compiled for this setup: run think3d warmup" if path else "not Linux"
        for candidate in _built(path.name) if path is not None else []:
            module = _load(candidate)
            if module is not None:
                _in_use = f"compiled {candidate}"
                _report(_in_use)
                return module
            why = f"the module at {candidate} was refused"
    from think3d import _kernels

    _in_use = f"jit ({why})"
    _report(_in_use)
    return _kernels


def _report(choice: str) -> None:
    """Log the choice where logging is set up already (importing it costs a first frame 3 ms;
    a process that never imported it has no handler that would show the line)."""
    if "logging" in sys.modules:
        sys.modules["logging"].getLogger(__name__).info("render kernels: %s", choice)


def _signatures() -> dict[str, Any]:
    """Each exported kernel's one signature: the types ``render.py`` calls it with (C-contiguous
    arrays; the compiled module does not check layouts, so its callers must)."""
    from numba import types

    def array(dtype: Any, ndim: int, readonly: bool = False) -> Any:
        return types.Array(dtype, ndim, "C", readonly=readonly)

    coords = array(types.float32, 1, readonly=True)
    keys_1d, keys_2d = array(types.int64, 1), array(types.int64, 2)
    image = array(types.uint8, 3)
    index = types.intp
    return {
        "zbuffer_centers": types.void(
            coords, coords, coords, array(types.float32, 1, readonly=True), index, index, index,
            keys_1d,
        ),
        "min_filter_rows": types.void(keys_2d, keys_2d, index, index, index),
        "min_filter_columns": types.void(keys_2d, keys_2d, index, index, index),
        "stamp_larger": types.void(keys_2d, keys_2d, index, types.float64, index),
        "resolve": types.void(
            keys_1d, array(types.uint32, 1, readonly=True), types.uint32,
            array(types.uint8, 2), array(types.float32, 1), array(types.int32, 1),
        ),
        "draw_segment": types.void(
            image, types.float64, types.float64, types.float64, types.float64,
            array(types.uint8, 1, readonly=True), index,
        ),
        "draw_segments": types.void(
            image, array(types.float64, 2, readonly=True), array(types.uint8, 2, readonly=True),
            array(types.int64, 1, readonly=True),
        ),
    }  # fmt: skip


def build() -> Path:
    """Compile the kernels into :func:`module_path` (atomically: a file there is complete) and
    return that path. Needs numba, setuptools and a C compiler; takes seconds."""
    import tempfile
    import warnings

    from numba.core import compiler
    from numba.core.errors import NumbaPendingDeprecationWarning

    with warnings.catch_warnings():
        # numba.pycc is "pending deprecation" with no replacement released yet.
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        from numba.pycc import CC
        from numba.pycc import compiler as pycc_compiler

    from think3d import _kernels

    # The AOT compiler compiles with default flags, not the decorators' options: without
    # error_model="numpy" every division checks for zero and projection does not vectorise
    # (3.5x slower), and without release_gil the threaded render runs one share at a time.
    flags_base: Any = compiler.Flags

    class _KernelFlags(flags_base):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.error_model = "numpy"
            self.release_gil = True

    target = module_path()
    if target is None:
        raise RuntimeError(
            "the render kernels are compiled ahead of time on Linux only; elsewhere numba's "
            "JIT compiles them on first use"
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    stem = target.name.split(".")[0]  # the module's name; the rest is the ABI suffix
    patched: Any = pycc_compiler  # the one place pycc reads its flags from
    original_flags = patched.Flags
    patched.Flags = _KernelFlags
    try:
        # Built beside its final place, so that the rename is atomic (same file system).
        with tempfile.TemporaryDirectory(dir=target.parent) as scratch:
            module = CC(stem)
            module.output_dir = scratch
            module.target_cpu = "host"  # like the JIT: this machine's instruction set
            module.verbose = False
            signatures = _signatures()
            assert tuple(signatures) == _EXPORTS
            for name, signature in signatures.items():
                module.export(name, signature)(getattr(_kernels, name).py_func)
            module.compile()
            (built,) = Path(scratch).glob(stem + "*")
            recorded = _file_digest(built.read_bytes())
            os.replace(built, target)
            # The digest after the module: a reader between the two finds no match and uses
            # the JIT for that process, never a module its build did not finish.
            digest_file = Path(scratch) / "digest"
            digest_file.write_text(recorded + "\n", encoding="ascii")
            os.replace(digest_file, _digest_path(target))
        # Modules of earlier kernels (another fingerprint, same ABI) are never loaded again.
        for stale in target.parent.glob(_PREFIX + "*" + target.name[len(stem) :]):
            if stale != target:
                stale.unlink(missing_ok=True)
                _digest_path(stale).unlink(missing_ok=True)
    finally:
        patched.Flags = original_flags
    kernels.cache_clear()
    return target
