"""The sandbox's seccomp filter, written as a classic BPF program (what ``bwrap --seccomp FD``
loads): no library, every instruction here.

It refuses, with ``EPERM``, what a kernel cell never needs and an escape always does: tracing
other processes, mounting, new namespaces (``unshare``, ``setns``, namespace flags of
``clone``), the kernel keyring, BPF, perf events, module and kexec loading, reading or writing
another process's memory, and sockets other than ``AF_UNIX`` (no network even if a namespace
were shared); ``TIOCSTI`` (pushing input into a terminal); ``clone3`` answers ``ENOSYS``, so
that the C library falls back to ``clone``, whose flags the filter can read. A system call of
another ABI (32-bit ``int 0x80``, x32) kills the process: the numbers below are x86-64's.

Written for x86-64 only; :func:`filter_program` refuses other machines (the sandbox then does
not start, and says why) rather than guess another architecture's numbers.
"""

from __future__ import annotations

import errno
import platform
import struct
from dataclasses import dataclass

from think3d.errors import MissingDependencyError

__all__ = ["DENIED_SYSCALLS", "filter_program"]

AUDIT_ARCH_X86_64 = 0xC000003E
X32_SYSCALL_BIT = 0x40000000

SECCOMP_RET_KILL_PROCESS = 0x80000000
SECCOMP_RET_ERRNO = 0x00050000
SECCOMP_RET_ALLOW = 0x7FFF0000

# struct seccomp_data: int nr; u32 arch; u64 instruction_pointer; u64 args[6].
_NR, _ARCH = 0, 4


def _argument(index: int) -> int:
    """The offset of argument ``index``'s low 32 bits (little-endian)."""
    return 16 + 8 * index


DENIED_SYSCALLS: dict[str, int] = {
    "ptrace": 101,
    "syslog": 103,
    "uselib": 134,
    "vhangup": 153,
    "pivot_root": 155,
    "chroot": 161,
    "acct": 163,
    "mount": 165,
    "umount2": 166,
    "swapon": 167,
    "swapoff": 168,
    "reboot": 169,
    "sethostname": 170,
    "setdomainname": 171,
    "iopl": 172,
    "ioperm": 173,
    "init_module": 175,
    "delete_module": 176,
    "quotactl": 179,
    "kexec_load": 246,
    "add_key": 248,
    "request_key": 249,
    "keyctl": 250,
    "unshare": 272,
    "perf_event_open": 298,
    "name_to_handle_at": 303,
    "open_by_handle_at": 304,
    "setns": 308,
    "process_vm_readv": 310,
    "process_vm_writev": 311,
    "finit_module": 313,
    "kexec_file_load": 320,
    "bpf": 321,
    "userfaultfd": 323,
    "open_tree": 428,
    "move_mount": 429,
    "fsopen": 430,
    "fsconfig": 431,
    "fsmount": 432,
    "fspick": 433,
    "mount_setattr": 442,
}
"""x86-64 system calls refused with ``EPERM`` whatever their arguments."""

_SOCKET, _SOCKETPAIR, _IOCTL, _CLONE, _CLONE3 = 41, 53, 16, 56, 435
_AF_UNIX = 1
_TIOCSTI = 0x5412
# CLONE_NEWNS, NEWCGROUP, NEWUTS, NEWIPC, NEWUSER, NEWPID, NEWNET (and NEWTIME, 0x80).
_NAMESPACE_FLAGS = 0x00020000 | 0x02000000 | 0x04000000 | 0x08000000 | 0x10000000
_NAMESPACE_FLAGS |= 0x20000000 | 0x40000000 | 0x00000080


@dataclass(frozen=True)
class _Instruction:
    code: int
    k: int
    true: str | None = None  # a label to jump to when the test holds
    false: str | None = None  # ... and when it does not (None: the next instruction)


_LOAD = 0x20  # BPF_LD | BPF_W | BPF_ABS
_JEQ, _JSET, _JGE = 0x15, 0x45, 0x35  # BPF_JMP | BPF_{JEQ,JSET,JGE} | BPF_K
_RET = 0x06  # BPF_RET | BPF_K


def _assemble(program: list[_Instruction | str]) -> bytes:
    """Instructions and labels (strings) → ``struct sock_filter`` bytes, jumps resolved."""
    labels: dict[str, int] = {}
    instructions: list[_Instruction] = []
    for item in program:
        if isinstance(item, str):
            labels[item] = len(instructions)
        else:
            instructions.append(item)
    encoded = []
    for position, instruction in enumerate(instructions):

        def offset(label: str | None, position: int = position) -> int:
            if label is None:
                return 0
            distance = labels[label] - position - 1
            if not 0 <= distance <= 255:
                raise ValueError(f"jump to {label} out of range")
            return distance

        encoded.append(
            struct.pack(
                "<HBBI",
                instruction.code,
                offset(instruction.true),
                offset(instruction.false),
                instruction.k & 0xFFFFFFFF,
            )
        )
    return b"".join(encoded)


def filter_program() -> bytes:
    """The compiled filter for this machine.

    Raises:
        MissingDependencyError: not x86-64 (the filter's numbers are x86-64's).
    """
    if platform.machine() not in ("x86_64", "AMD64"):
        raise MissingDependencyError(
            f"the code sandbox's seccomp filter is written for x86-64; this machine is "
            f"{platform.machine()}: run_python is not available here (or use --code-sandbox "
            "none for code you trust)"
        )
    deny = SECCOMP_RET_ERRNO | errno.EPERM
    program: list[_Instruction | str] = [
        _Instruction(_LOAD, _ARCH),
        _Instruction(_JEQ, AUDIT_ARCH_X86_64, false="kill"),
        _Instruction(_LOAD, _NR),
        _Instruction(_JGE, X32_SYSCALL_BIT, true="kill"),
    ]
    program += [_Instruction(_JEQ, number, true="deny") for number in DENIED_SYSCALLS.values()]
    program += [
        _Instruction(_JEQ, _CLONE3, true="nosys"),
        _Instruction(_JEQ, _SOCKET, true="domain"),
        _Instruction(_JEQ, _SOCKETPAIR, true="domain"),
        _Instruction(_JEQ, _IOCTL, true="ioctl"),
        _Instruction(_JEQ, _CLONE, true="clone"),
        _Instruction(_RET, SECCOMP_RET_ALLOW),
        "domain",
        _Instruction(_LOAD, _argument(0)),
        _Instruction(_JEQ, _AF_UNIX, true="allow", false="deny"),
        "ioctl",
        _Instruction(_LOAD, _argument(1)),
        _Instruction(_JEQ, _TIOCSTI, true="deny", false="allow"),
        "clone",
        _Instruction(_LOAD, _argument(0)),
        _Instruction(_JSET, _NAMESPACE_FLAGS, true="deny", false="allow"),
        "allow",
        _Instruction(_RET, SECCOMP_RET_ALLOW),
        "deny",
        _Instruction(_RET, deny),
        "nosys",
        _Instruction(_RET, SECCOMP_RET_ERRNO | errno.ENOSYS),
        "kill",
        _Instruction(_RET, SECCOMP_RET_KILL_PROCESS),
    ]
    return _assemble(program)
