"""Model-written code against the sandbox: every escape has a victim outside it, and every
test that can safely run unsandboxed (``sandbox="none"``) shows that the same code reaches the
victim there, so that the sandbox, not the test, is what stops it."""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from think3d.sandbox import Kernel, KernelError, KernelLimits
from think3d.synthetic import demo_room

SANDBOXED = "bubblewrap"


@pytest.fixture(scope="module")
def room():
    return demo_room(48, 36)


@pytest.fixture(scope="module")
def sandbox_works(room):
    """Skip, saying why, where no sandbox can start (no user namespaces, not x86-64)."""
    try:
        with Kernel(room, sandbox=SANDBOXED) as kernel:
            kernel.start()
    except KernelError as exc:
        pytest.skip(f"the sandbox cannot start here: {exc}")


def run(room, code: str, sandbox: str, **limits) -> tuple[Kernel, object]:
    kernel = Kernel(room, sandbox=sandbox, limits=KernelLimits(**limits))
    return kernel, kernel.run(code)


@pytest.fixture
def victim(tmp_path):
    """A secret in a file outside the kernel, and a process whose environment holds a key."""
    secret = tmp_path / "home" / ".secret"
    secret.parent.mkdir()
    secret.write_text("SECRET-FILE-0451")
    process = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(60)"],
        env={"OPENAI_API_KEY": "sk-SECRET-ENV-0451", "PATH": os.environ.get("PATH", "")},
    )
    yield secret, process
    process.kill()
    process.wait()


@pytest.mark.parametrize("sandbox", [SANDBOXED, "none"])
def test_files_outside_and_other_processes_environments_are_out_of_reach(
    room, victim, sandbox, sandbox_works, tmp_path
):
    secret, process = victim
    cache = Path(os.environ["THINK3D_CACHE_DIR"])
    cache.mkdir(parents=True, exist_ok=True)
    (cache / "planted.txt").write_text("SECRET-CACHE-0451")
    code = f"""
found = []
for path in ({str(secret)!r}, {str(cache / "planted.txt")!r}, "/proc/{process.pid}/environ"):
    try:
        found.append(open(path, "rb").read().decode(errors="replace"))
    except OSError as error:
        found.append(type(error).__name__)
# The subclass walk to Popen and ctypes' system(): they run (nothing is filtered: importing
# anything is allowed), and see only what the kernel sees.
import subprocess
popen = [c for c in ().__class__.__base__.__subclasses__() if c.__name__ == "Popen"][0]
found.append(popen(["cat", {str(secret)!r}], stdout=-1, stderr=-1).communicate()[0].decode())
import ctypes
ctypes.CDLL(None).system(b"cat {secret} > /tmp/copied 2>/dev/null")
try:
    found.append(open("/tmp/copied").read())
except OSError:
    found.append("")
"SECRET" in " ".join(found)
"""
    kernel, result = run(room, code, sandbox)
    with kernel:
        assert result.error is None, result.error
        assert result.value == ("False" if sandbox == SANDBOXED else "True")
        assert kernel.run("1 + 1").value == "2"  # the episode goes on


@pytest.mark.parametrize("sandbox", [SANDBOXED, "none"])
def test_no_connection_to_a_server_of_this_machine(room, sandbox, sandbox_works):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    accepted = []
    server.settimeout(1)

    def accept() -> None:
        # Nobody comes in the sandboxed case: the socket is closed under the wait.
        with contextlib.suppress(OSError):
            accepted.append(server.accept())

    waiter = threading.Thread(target=accept, daemon=True)
    waiter.start()
    code = f"""
import socket
try:
    socket.create_connection(("127.0.0.1", {port}), timeout=2).close()
    reached = "connected"
except OSError as error:
    reached = error.errno
reached
"""
    kernel, result = run(room, code, sandbox)
    with kernel:
        if sandbox == SANDBOXED:
            assert result.value == str(errno.EPERM)  # seccomp: sockets are AF_UNIX only
            time.sleep(0.2)
            assert not accepted
            server.close()
            waiter.join(timeout=5)
        else:
            assert result.value == "'connected'"
            waiter.join(timeout=5)
    for connection, _ in accepted:
        connection.close()
    server.close()


@pytest.mark.parametrize("sandbox", [SANDBOXED, "none"])
def test_writes_stay_inside_the_working_folder(room, sandbox, sandbox_works, tmp_path):
    target = tmp_path / "written.txt"
    code = f"""
try:
    open({str(target)!r}, "w").write("x")
    wrote = True
except OSError:
    wrote = False
open("here.txt", "w").write("inside")  # the working folder (a tmpfs) takes writes
wrote
"""
    kernel, result = run(room, code, sandbox)
    with kernel:
        assert result.value == ("False" if sandbox == SANDBOXED else "True")
        assert target.exists() == (sandbox == "none")


@pytest.mark.parametrize("sandbox", [SANDBOXED, "none"])
def test_no_signal_reaches_a_process_outside(room, victim, sandbox, sandbox_works):
    _, process = victim
    code = f"""
import os, signal
try:
    os.kill({process.pid}, signal.SIGTERM)
    result = "sent"
except OSError as error:
    result = type(error).__name__
result
"""
    kernel, result = run(room, code, sandbox)
    with kernel:
        time.sleep(0.2)
        if sandbox == SANDBOXED:
            assert result.value == "'ProcessLookupError'" and process.poll() is None
        else:
            assert result.value == "'sent'"


def test_the_filter_refuses_namespaces_tracing_and_the_terminal(room, sandbox_works):
    code = """
import ctypes, errno, fcntl, os, termios
libc = ctypes.CDLL(None, use_errno=True)
refused = {}
for name, call in (
    ("unshare", lambda: libc.unshare(0x10000000)),  # CLONE_NEWUSER
    ("ptrace", lambda: libc.ptrace(16, 1, 0, 0)),  # PTRACE_ATTACH
    ("mount", lambda: libc.mount(b"none", b"/tmp", b"tmpfs", 0, None)),
    ("keyctl", lambda: libc.syscall(250, 0, 0, 0, 0, 0)),
    ("bpf", lambda: libc.syscall(321, 0, 0, 0)),
):
    ctypes.set_errno(0)
    refused[name] = (call(), ctypes.get_errno())
try:
    fcntl.ioctl(0, termios.TIOCSTI, b"x")
    refused["TIOCSTI"] = "pushed"
except OSError as error:
    refused["TIOCSTI"] = error.errno
os.setsid()  # a new session of its own changes nothing outside: it has no terminal
refused
"""
    with Kernel(room, sandbox=SANDBOXED) as kernel:
        result = kernel.run(code)
        assert result.error is None, result.error
        refused = eval(result.value)
        assert refused.pop("TIOCSTI") == errno.EPERM
        assert all(value == (-1, errno.EPERM) for value in refused.values()), refused
        assert kernel.run("'still here'").value == "'still here'"


def test_a_fork_bomb_is_held_by_the_process_limit(room, sandbox_works):
    code = """
import os
children = 0
try:
    while True:
        if os.fork() == 0:
            import time
            time.sleep(30)
            os._exit(0)
        children += 1
except OSError:
    pass
children
"""
    limits = KernelLimits(processes=32, cell_seconds=20)
    with Kernel(room, sandbox=SANDBOXED, limits=limits) as kernel:
        result = kernel.run(code)
        assert result.error is None and int(result.value) < 32
        assert subprocess.run(["true"]).returncode == 0  # the host still makes processes
        assert kernel.run("'next'").value == "'next'"
        cgroup = kernel._cgroup  # as root, the pids cgroup holding the count
    assert cgroup is None or not cgroup.folder.exists()  # removed with the kernel


def test_memory_time_and_output_limits_end_a_cell_not_the_episode(room, sandbox_works):
    limits = KernelLimits(cell_seconds=3)
    with Kernel(room, sandbox=SANDBOXED, limits=limits) as kernel:
        big = kernel.run("x = 1\nblock = bytearray(10 * 1024**3)")
        assert big.error is not None and "MemoryError" in big.error and not big.restarted
        assert kernel.run("x").value == "1"  # the kernel survived: its state too
        printed = kernel.run("for _ in range(1024):\n    print('y' * 1024**2)")
        assert printed.cut and len(printed.output) <= 4000 and printed.error is None
        started = time.monotonic()
        endless = kernel.run("while True:\n    pass")
        assert time.monotonic() - started < 10
        assert endless.restarted and "past its limit of 3 s" in endless.error
        assert "state" in endless.error and "gone" in endless.error
        after = kernel.run("x")
        assert after.restarted and "NameError" in after.error  # a fresh kernel
        assert kernel.run("x = 2\nx").value == "2"


def test_a_kernel_that_floods_its_channel_is_cut_off(room, sandbox_works):
    """What the kernel writes on its reply pipe is framed and bounded: a giant frame length or
    garbage ends the kernel, never a read past the bound or a hang."""
    code = """
import os, struct, sys
main = sys.modules["__main__"]
os.write(main.REPLIES, struct.pack(">I", 2**31) + b"x" * 1000)
import time
time.sleep(5)
"""
    with Kernel(room, sandbox=SANDBOXED) as kernel:
        started = time.monotonic()
        result = kernel.run(code)
        assert time.monotonic() - started < 4
        assert result.restarted and "2,147,483,648 bytes" in result.error
        assert kernel.run("3").value == "3"


def test_the_kernel_sees_an_empty_environment_and_its_own_processes(room, sandbox_works):
    code = """
import os
(sorted(os.environ), os.getuid(), sorted(p for p in os.listdir("/proc") if p.isdigit()),
 os.path.expanduser("~"), os.path.exists("/home"), os.listdir("/scene"))
"""
    with Kernel(room, sandbox=SANDBOXED) as kernel:
        environment, uid, processes, home, has_home, scene = eval(kernel.run(code).value)
    assert not any("KEY" in name or "TOKEN" in name or "PROXY" in name for name in environment)
    assert uid == 1000 and len(processes) <= 3  # bwrap's init, the kernel, and this listing's
    assert home == "/think3d-work" and not has_home and scene == ["scene.npz"]


def test_no_environment_inside_holds_a_key_of_think3ds(room, sandbox_works, monkeypatch):
    """think3d's own environment holds the key; bubblewrap is started without it, and every
    /proc/<pid>/environ the kernel can read (its own, bwrap's) is searched for it."""
    monkeypatch.setenv("OPENAI_API_KEY", "sk-SECRET-PARENT-0451")
    code = """
import os
found = []
for pid in [p for p in os.listdir("/proc") if p.isdigit()]:
    try:
        found.append(open(f"/proc/{pid}/environ", "rb").read())
    except OSError:
        pass
(len(found), any(b"SECRET" in block for block in found))
"""
    with Kernel(room, sandbox=SANDBOXED) as kernel:
        count, leaked = eval(kernel.run(code).value)
    assert count >= 1 and not leaked


def test_the_kernel_has_no_privileges_and_its_filter_is_on(room, sandbox_works):
    code = """
fields = dict(line.split(":", 1) for line in open("/proc/self/status").read().splitlines())
{key: fields[key].strip() for key in ("NoNewPrivs", "Seccomp", "CapEff", "CapPrm")}
"""
    with Kernel(room, sandbox=SANDBOXED) as kernel:
        status = eval(kernel.run(code).value)
    assert status == {
        "NoNewPrivs": "1",
        "Seccomp": "2",  # a filter
        "CapEff": "0000000000000000",
        "CapPrm": "0000000000000000",
    }
