"""lmms-eval against ``think3d serve``, offline, beside ``think3d eval`` on the same items.

Run: ``.venv/bin/python bench/harness_lmms.py [--items 24]``. Not in CI: the first run creates
its own environment, ``.bench-envs/lmms-eval`` (lmms-eval 0.7.3 with PyPI's torch/torchvision
pair, torch 2.14.1 + torchvision 0.29.1, since torchvision does not import beside the project's
torch 2.13.0, and ``filelock<4``, without which lmms-eval 0.7.3 ends every run with "No module
named 'filelock._api'" and exits 0).

What runs, all on loopback:

1. a local BLINK Multi-view val file (``Multi-view_Reasoning/val.parquet``: BLINK's columns,
   random images, each prompt naming its item) read by ``integrations/lmms_eval`` (lmms-eval's
   own BLINK prompt, extractor and metric) and by ``think3d eval --benchmark blink``;
2. a scripted backend model that reasons, then answers ``<answer>X</answer>``, right on three
   items in four (X by the item named in the prompt, so both runs get the same replies; it
   never renders, so the agent runs with ``--max-renders 0`` and no reconstruction weights);
3. ``think3d serve`` (``--reply answer``, the default) in front of it, which lmms-eval's
   ``openai_compatible_chat`` model calls;
4. lmms-eval's accuracy (its results file; its exit status is 0 even on errors, so the file is
   what counts), ``think3d score --from lmms-eval`` on its samples file, and ``think3d eval``'s
   accuracy on the same items, printed side by side; they must agree within one item. Also
   printed: lmms-eval's accuracy with ``--reply full`` (the reasoning before the answer, as
   ``think3d serve`` replied before: lmms-eval reads the leading letter, so about 0 %).
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.chat_server import ChatServer, reply  # noqa: E402
from tests.serve.conftest import running  # noqa: E402

from think3d.agent.build import AgentSettings, build_agent  # noqa: E402
from think3d.bench.evaluate import EvalSettings, evaluate, rescore  # noqa: E402
from think3d.bench.scoring import accuracy  # noqa: E402
from think3d.serve.chat_endpoint import ServeSettings, build_app  # noqa: E402

ENV = ROOT / ".bench-envs" / "lmms-eval"
PACKAGES = [
    ["torch==2.14.1", "torchvision==0.29.1"],
    ["lmms-eval==0.7.3", "filelock<4", "pyarrow"],
]


def ensure_environment() -> Path:
    """The benchmark's own Python with lmms-eval (created on the first run)."""
    python = ENV / "bin" / "python"
    if not python.exists():
        print(f"creating {ENV} (once; several GB) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(ENV)], check=True)
        for group in PACKAGES:
            subprocess.run([str(python), "-m", "pip", "install", "-q", *group], check=True)
    return python


def answer_of(item: int) -> str:
    return "B" if item % 3 else "A"


def backend_reply(item: int) -> str:
    """The scripted model's reply for an item: right on three items in four."""
    truth = answer_of(item)
    said = truth if item % 4 else ("A" if truth == "B" else "B")
    direction = "right" if said == "B" else "left"
    return f"The objects shift, so the camera moved {direction}. <answer>{said}</answer>"


def png(seed: int) -> bytes:
    pixels = np.random.default_rng(seed).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    return buffer.getvalue()


def write_blink(root: Path, items: int) -> Path:
    """BLINK's Multi-view val columns, ``items`` rows, each prompt naming its item."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = [
        {
            "idx": f"val_Multi-view_Reasoning_{k}",
            "question": "Is the camera moving left or right?",
            "sub_task": "Multi-view_Reasoning",
            "image_1": {"bytes": png(2 * k), "path": None},
            "image_2": {"bytes": png(2 * k + 1), "path": None},
            "image_3": None,
            "image_4": None,
            "choices": ["left", "right"],
            "answer": f"({answer_of(k)})",
            "prompt": f"The images are frames from a video (item {k}). The camera is either "
            "moving clockwise (left) or counter-clockwise (right) around the object. Is the "
            "camera moving left or right when shooting the video? Select from the following "
            "options.\n(A) left\n(B) right",
        }
        for k in range(1, items + 1)
    ]
    folder = root / "Multi-view_Reasoning"
    folder.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), folder / "val.parquet")
    return root


def responder(body: dict) -> object:
    text = json.dumps(body["messages"])
    found = re.search(r"\(item (\d+)\)", text)
    return reply(backend_reply(int(found.group(1))) if found else "<answer>A</answer>")


def lmms_accuracy(python: Path, work: Path, url: str) -> tuple[float, Path]:
    env = {**os.environ, "OPENAI_API_BASE": f"{url}/v1", "OPENAI_API_KEY": "EMPTY",
           "HF_DATASETS_OFFLINE": "1", "HF_HUB_OFFLINE": "1"}  # fmt: skip
    command = [
        str(python), "-m", "lmms_eval", "--model", "openai_compatible_chat",
        "--model_args", "model_version=think3d/scripted",
        "--tasks", "think3d_blink_multi_view",
        "--include_path", str(ROOT / "integrations" / "lmms_eval"),
        "--batch_size", "1", "--log_samples", "--output_path", str(work / "logs"),
    ]  # fmt: skip
    started = time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    (work / "data").symlink_to(work.parent / "data")  # the task reads data/ where it runs
    done = subprocess.run(command, cwd=work, env=env, capture_output=True, text=True)
    print(f"lmms-eval exited {done.returncode} after {time.perf_counter() - started:.1f} s")
    results = sorted((work / "logs").rglob("*results*.json"))
    samples = sorted((work / "logs").rglob("*samples*think3d_blink_multi_view*.jsonl"))
    if not results or not samples:  # lmms-eval exits 0 on errors: its files tell
        print(done.stdout[-3000:], done.stderr[-6000:], sep="\n")
        raise SystemExit("lmms-eval wrote no results (see its output above)")
    scores = json.loads(results[-1].read_text())["results"]["think3d_blink_multi_view"]
    value = next(v for k, v in scores.items() if k.startswith("blink_acc"))
    return 100 * float(value), samples[-1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--items", type=int, default=24)
    parser.add_argument("--keep", type=Path, help="work in this folder and keep its files")
    args = parser.parse_args()
    python = ensure_environment()
    with tempfile.TemporaryDirectory() as folder:
        work = args.keep or Path(folder)
        work.mkdir(parents=True, exist_ok=True)
        data = write_blink(work / "data" / "blink", args.items)
        os.environ["THINK3D_CACHE_DIR"] = str(work / "cache")
        with ChatServer(responder=responder) as backend:
            settings = AgentSettings(
                model=f"openai:scripted@{backend.base_url}", max_renders=0, backend=None
            )
            agent = build_agent(settings)
            scores = {}
            for mode in ("full", "answer"):  # full: what the harnesses scored before
                serve = ServeSettings(name="think3d/scripted", out=work / "serve", reply=mode)
                with running(build_app(agent, serve)) as url:
                    scores[mode], samples = lmms_accuracy(python, work / mode, url)
            harness = scores["answer"]
            outcome = evaluate(
                EvalSettings(benchmark="blink", subset="val", data_dir=data, agent=settings),
                work / "eval",
            )
        ours = accuracy(r.correct for r in outcome.rows)
        rescored = rescore(samples, "blink", source="lmms-eval")
        again = accuracy(r.correct for r in rescored.rows)
    expected = accuracy(k % 4 != 0 for k in range(1, args.items + 1))
    print(f"items: {args.items}; the scripted model is right on {expected:.2f} %")
    print(f"{'lmms-eval (think3d serve --reply full)':>44}: {scores['full']:6.2f} %")
    print(f"{'lmms-eval (think3d serve --reply answer)':>44}: {harness:6.2f} %")
    print(f"{'think3d score --from lmms-eval (same file)':>44}: {again:6.2f} %")
    print(f"{'think3d eval (same items, same replies)':>44}: {ours:6.2f} %")
    require_agreement(harness, again, ours, args.items)


def require_agreement(harness: float, rescored: float, ours: float, items: int) -> None:
    """Say whether the harness's, the rescored and think3d's own accuracies agree within one
    item, and exit 1 when they do not."""
    one_item = 100 / items + 1e-9
    agree = abs(harness - ours) <= one_item and abs(rescored - ours) <= one_item
    print("agree within one item" if agree else "DISAGREE")
    if not agree:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
