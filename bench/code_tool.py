"""The code kernel's costs: starting it (sandbox, interpreter, NumPy, the scene) and one trivial
cell's round trip, in bubblewrap against an unsandboxed subprocess, interleaved in the same run.

Run: ``.venv/bin/python bench/code_tool.py [--rounds 9]``. The scene is the demo room (about
1M points). Targets on this machine: a start within 1.0 s, a cell within 50 ms beyond its own
work, and the sandbox within 1.2x the plain subprocess.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import logging  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from think3d.sandbox import Kernel  # noqa: E402
from think3d.synthetic import demo_room  # noqa: E402


def one_round(scene, sandbox: str) -> tuple[float, float]:
    """Start (ms) and the median of 20 trivial cells (ms) of one fresh kernel."""
    kernel = Kernel(scene, sandbox=sandbox)
    started = time.perf_counter()
    kernel.start()
    start = 1000 * (time.perf_counter() - started)
    cells = []
    with kernel:
        for _ in range(20):
            began = time.perf_counter()
            result = kernel.run("1 + 1")
            cells.append(1000 * (time.perf_counter() - began))
            assert result.value == "2", result
    return start, statistics.median(cells)


def main() -> None:
    # The plain subprocess is the baseline here, on purpose: not a warning per start.
    logging.getLogger("think3d.sandbox.kernel").setLevel(logging.ERROR)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=9)
    rounds = parser.parse_args().rounds
    scene = demo_room(620, 465)
    print(f"scene: {scene.num_points:,} points; {rounds} rounds, interleaved")
    results: dict[str, list[tuple[float, float]]] = {"bubblewrap": [], "none": []}
    for _ in range(rounds):
        for sandbox in ("none", "bubblewrap"):
            results[sandbox].append(one_round(scene, sandbox))
    plain, boxed = (
        [statistics.median(x) for x in zip(*results[name], strict=True)]
        for name in ("none", "bubblewrap")
    )
    print(f"{'':24s}{'plain subprocess':>18s}{'bubblewrap':>14s}{'ratio':>8s}")
    for label, index in (("start (ms)", 0), ("trivial cell (ms)", 1)):
        ratio = boxed[index] / plain[index]
        print(f"{label:24s}{plain[index]:18.2f}{boxed[index]:14.2f}{ratio:8.2f}")


if __name__ == "__main__":
    main()
