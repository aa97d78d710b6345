"""VLMEvalKit against ``think3d serve``, offline, beside ``think3d eval`` on the same items.

Run: ``.venv/bin/python bench/harness_vlmevalkit.py [--items 24]``. Not in CI: the first run
creates its own environment, ``.bench-envs/vlmevalkit`` (VLMEvalKit is not on PyPI as
``vlmeval``: ModelScope's ``ms-vlmeval`` 0.0.20 packages it; with PyPI's torch/torchvision pair
and ``filelock<4``, as for lmms-eval).

The same items, scripted backend and ``think3d serve`` as ``bench/harness_lmms.py``; VLMEvalKit
reads them as a ``CustomMCQDataset`` (a TSV in its data folder, ``$LMUData``: index, question,
the options A and B, answer, image as base64) through its ``GPT4V`` API model, and judges with
``--judge exact_matching`` (no judge model). Printed: VLMEvalKit's accuracy (its ``_acc`` file),
``think3d score --from vlmevalkit`` on its prediction table, and ``think3d eval``'s accuracy.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import base64  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ beside src/

from tests.chat_server import ChatServer  # noqa: E402
from tests.serve.conftest import running  # noqa: E402

from harness_lmms import (  # noqa: E402
    ROOT,
    answer_of,
    png,
    require_agreement,
    responder,
    write_blink,
)
from think3d.agent.build import AgentSettings, build_agent  # noqa: E402
from think3d.bench.evaluate import EvalSettings, evaluate, rescore  # noqa: E402
from think3d.bench.scoring import accuracy  # noqa: E402
from think3d.serve.chat_endpoint import ServeSettings, build_app  # noqa: E402

ENV = ROOT / ".bench-envs" / "vlmevalkit"
PACKAGES = [
    ["torch==2.14.1", "torchvision==0.29.1"],
    ["ms-vlmeval==0.0.20", "filelock<4"],
]
DATASET = "think3d_blink_mv"


def ensure_environment() -> Path:
    python = ENV / "bin" / "python"
    if not python.exists():
        print(f"creating {ENV} (once; several GB) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(ENV)], check=True)
        for group in PACKAGES:
            subprocess.run([str(python), "-m", "pip", "install", "-q", *group], check=True)
    return python


def write_tsv(folder: Path, items: int) -> Path:
    """The items as a VLMEvalKit MCQ TSV (one image each: the server's reply does not depend
    on the images, and a single ``image`` cell is the form every version reads)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{DATASET}.tsv"
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, delimiter="\t")
        writer.writerow(["index", "question", "A", "B", "answer", "image"])
        for k in range(1, items + 1):
            question = (
                f"The images are frames from a video (item {k}). Is the camera moving left or "
                "right when shooting the video?"
            )
            image = base64.b64encode(png(2 * k)).decode()
            writer.writerow([k, question, "left", "right", answer_of(k), image])
    return path


def vlmevalkit_accuracy(python: Path, work: Path, url: str) -> tuple[float, Path]:
    config = {
        "model": {"think3d": {"class": "GPT4V", "model": "think3d/scripted",
                              "api_base": f"{url}/v1/chat/completions", "key": "EMPTY",
                              "temperature": 0, "img_detail": "high", "retry": 1}},
        "data": {DATASET: {"class": "CustomMCQDataset", "dataset": DATASET}},
    }  # fmt: skip
    (work / "config.json").write_text(json.dumps(config))
    env = {**os.environ, "LMUData": str(work / "LMUData"), "HF_HUB_OFFLINE": "1"}
    command = [
        str(python), "-m", "vlmeval", "--config", "config.json", "--mode", "all",
        "--judge", "exact_matching", "--work-dir", "outputs", "--api-nproc", "1",
    ]  # fmt: skip
    started = time.perf_counter()
    done = subprocess.run(command, cwd=work, env=env, capture_output=True, text=True)
    print(f"VLMEvalKit exited {done.returncode} after {time.perf_counter() - started:.1f} s")
    accuracy = sorted((work / "outputs").rglob(f"*{DATASET}*acc*.csv"))
    tables = [
        p for p in sorted((work / "outputs").rglob(f"*{DATASET}.*"))
        if p.suffix in (".xlsx", ".tsv", ".csv") and "acc" not in p.name
    ]  # fmt: skip
    if not accuracy or not tables:
        print(done.stdout[-3000:], done.stderr[-6000:], sep="\n")
        raise SystemExit("VLMEvalKit wrote no accuracy (see its output above)")
    with open(accuracy[-1], newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    overall = next(float(v) for k, v in rows[0].items() if k.lower() == "overall")
    return overall * (100 if overall <= 1 else 1), as_tsv(python, tables[-1])


def as_tsv(python: Path, table: Path) -> Path:
    """VLMEvalKit's .xlsx prediction table as .tsv, converted in its own environment (the
    project's has no openpyxl; ``think3d score --from vlmevalkit`` reads .xlsx where it is)."""
    if table.suffix != ".xlsx":
        return table
    target = table.with_suffix(".tsv")
    script = (
        "import pandas, sys; "
        "pandas.read_excel(sys.argv[1]).to_csv(sys.argv[2], sep='\\t', index=False)"
    )
    subprocess.run([str(python), "-c", script, str(table), str(target)], check=True)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--items", type=int, default=24)
    parser.add_argument("--keep", type=Path, help="work in this folder and keep its files")
    args = parser.parse_args()
    python = ensure_environment()
    with tempfile.TemporaryDirectory() as folder:
        work = args.keep or Path(folder)
        work.mkdir(parents=True, exist_ok=True)
        write_tsv(work / "LMUData", args.items)
        data = write_blink(work / "data" / "blink", args.items)
        os.environ["THINK3D_CACHE_DIR"] = str(work / "cache")
        with ChatServer(responder=responder) as backend:
            settings = AgentSettings(
                model=f"openai:scripted@{backend.base_url}", max_renders=0, backend=None
            )
            serve = ServeSettings(name="think3d/scripted", out=work / "serve")
            with running(build_app(build_agent(settings), serve)) as url:
                harness, table = vlmevalkit_accuracy(python, work, url)
            outcome = evaluate(
                EvalSettings(benchmark="blink", subset="val", data_dir=data, agent=settings),
                work / "eval",
            )
        ours = accuracy(r.correct for r in outcome.rows)
        rescored = rescore(table, "blink", source="vlmevalkit")
        again = accuracy(r.correct for r in rescored.rows)
    print(f"items: {args.items}")
    print(f"{'VLMEvalKit (exact_matching)':>44}: {harness:6.2f} %")
    print(f"{'think3d score --from vlmevalkit (same table)':>44}: {again:6.2f} %")
    print(f"{'think3d eval (same items, same replies)':>44}: {ours:6.2f} %")
    require_agreement(harness, again, ours, args.items)


if __name__ == "__main__":
    main()
