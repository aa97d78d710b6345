"""Model-written code, run in an operating-system sandbox: the kernel of the ``run_python``
tool (bubblewrap namespaces, a seccomp filter and resource limits; never a filtered
interpreter). See ``docs/reliability.md``, "The code sandbox"."""

from think3d.sandbox.bubblewrap import SANDBOXES, KernelLimits, SandboxName
from think3d.sandbox.kernel import CellResult, Kernel, KernelError, check_sandbox

__all__ = [
    "SANDBOXES",
    "CellResult",
    "Kernel",
    "KernelError",
    "KernelLimits",
    "SandboxName",
    "check_sandbox",
]
