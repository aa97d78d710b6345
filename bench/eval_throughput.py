"""Evaluation throughput: samples per second at concurrency 1, 8 and 32.

Run: ``.venv/bin/python bench/eval_throughput.py``. A loopback Chat Completions server answers
every request after a fixed delay (0.25 s, a fast hosted model); 64 samples of 2 images each
are evaluated with the no-tools policy into a fresh folder per setting. The baseline is
concurrency 1 in the same run; the ratio should approach the concurrency until the machine
(2 cores here: image encoding, JSON, HTTP) saturates.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import openai  # noqa: E402
from PIL import Image  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.chat_server import ChatServer, reply  # noqa: E402

from think3d.agent import Policy, Think3DAgent  # noqa: E402
from think3d.bench.runner import run_eval  # noqa: E402
from think3d.bench.samples import Sample  # noqa: E402
from think3d.models.openai_chat import OpenAIChatModel  # noqa: E402

DELAY = 0.25
SAMPLES = 64


def samples(folder: Path) -> list[Sample]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(SAMPLES):
        paths = []
        for v in range(2):
            path = folder / f"s{k}_{v}.png"
            Image.fromarray(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)).save(path)
            paths.append(str(path))
        out.append(
            Sample(
                id=f"among_{k}",
                images=tuple(paths),
                question="Left or right?",
                options={"A": "left", "B": "right"},
                answer="A",
                category="among",
                source={"benchmark": "mindcube"},
            )
        )
    return out


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        items = samples(Path(folder))
        rates = {}
        with ChatServer(responder=lambda body: reply("<answer>A</answer>"), delay=DELAY) as server:
            client = openai.OpenAI(
                api_key="bench", base_url=server.base_url, max_retries=0, timeout=60
            )
            agent = Think3DAgent(OpenAIChatModel(client, "delayed"), policy=Policy("no-tools"))
            for concurrency in (1, 8, 32):
                out = Path(folder) / f"run_c{concurrency}"
                started = time.perf_counter()
                run_eval(items, agent, out, concurrency=concurrency)  # no-tools: no scene
                rates[concurrency] = SAMPLES / (time.perf_counter() - started)
    print(f"{SAMPLES} samples, server delay {DELAY * 1000:.0f} ms, no-tools policy\n")
    print(f"{'concurrency':>11} {'samples/s':>10} {'vs 1':>6}")
    for concurrency, rate in rates.items():
        print(f"{concurrency:>11} {rate:>10.2f} {rate / rates[1]:>5.1f}x")


if __name__ == "__main__":
    main()
