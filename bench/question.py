"""One question on a laptop CPU: the whole ``think3d ask`` path, timed by stage.

Run: ``.venv/bin/python bench/question.py [--threads 2] [--backends da3-small,pi3]``. Each
backend runs in a fresh process (so start-up is real): 8 images of 504 x 378 px (the demo room's
surfaces seen by 8 cameras, written as JPEG files as a user's photos are), a full-size network
with random weights (the released widths, no checkpoint; a random network reconstructs nonsense,
but at the real cost), and a scripted model on loopback that renders three times, then answers.
Stages: start-up (interpreter and imports, measured by the child from its own start), the
network (building it and filling its weights: random here, read from the checkpoint in real
use), image decode, reconstruction, renders (render + JPEG encode), model I/O (the loopback
round trips), saving (trajectory and page). Target (issue 23): under 10 s on two threads with
DA3-SMALL. The backends' totals are printed side by side with their ratio, measured in the
same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _timing import NETWORKS, network_list

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, sys, time
started_at = float(sys.argv[1])
backend, threads, folder = sys.argv[2], int(sys.argv[3]), sys.argv[4]
for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[name] = str(threads)
sys.path.insert(0, sys.argv[5])
import torch
from tests.chat_server import ChatServer, reply
from think3d.agent import Task, Think3DAgent
from think3d.images import load_images
from think3d.models.openai_chat import OpenAIChatModel
from think3d.models.retry import RetryPolicy
from think3d.threads import limit_threads
from think3d.viz.trajectory_page import write_trajectory_page
import openai

limit_threads(threads)
torch.set_num_threads(threads)
startup = time.time() - started_at

def random_network():
    generator = torch.Generator().manual_seed(0)
    if backend == "pi3":
        from think3d.recon.pi3.network import Pi3
        with torch.device("meta"):
            network = Pi3()
    else:
        from think3d.recon.da3.network import DA3Config, DA3Network
        with torch.device("meta"):
            network = DA3Network(DA3Config.released(backend[4:]))
    network = network.to_empty(device="cpu")
    with torch.no_grad():
        for tensor in network.state_dict().values():
            tensor.copy_(torch.randn(tensor.shape, generator=generator) * 0.02)
        if backend == "pi3":
            network.image_mean.copy_(torch.tensor([0.485, 0.456, 0.406]).reshape(1, 3, 1, 1))
            network.image_std.copy_(torch.tensor([0.229, 0.224, 0.225]).reshape(1, 3, 1, 1))
    return network.eval()

if backend == "pi3":
    from think3d.recon.pi3.backend import Pi3Reconstructor as Reconstructor
else:
    from think3d.recon.da3.backend import DA3Reconstructor as Reconstructor
t_network = time.perf_counter()
reconstructor = Reconstructor(network=random_network(), weights_id=f"random-{backend}",
                              threads=threads)
network_seconds = time.perf_counter() - t_network
# Timed here as well as by the episode: a random Pi3 predicts no valid camera, and the
# episode then ends at reconstruction without a stage time of its own.
recon_seconds = []
untimed_reconstruct = reconstructor.reconstruct
def timed_reconstruct(*args, **kwargs):
    started = time.perf_counter()
    try:
        return untimed_reconstruct(*args, **kwargs)
    finally:
        recon_seconds.append(time.perf_counter() - started)
reconstructor.reconstruct = timed_reconstruct
paths = sorted(str(p) for p in __import__("pathlib").Path(folder).glob("view_*.jpg"))
t0 = time.perf_counter()
images = load_images(paths)
question = "Is the red cube left or right of camera 1?"
task = Task.from_images(images, question, {"A": "left", "B": "right"})
decode = time.perf_counter() - t0
calls = [(1, "global", 30, 20), (2, "ego", -45, 0), (1, "global", 0, 90)]
script = [reply("", [{"arguments": dict(zip(("camera", "mode", "azimuth", "elevation"), c))}])
          for c in calls] + [reply("<answer>B</answer>")]
with ChatServer(script) as server:
    client = openai.OpenAI(api_key="x", base_url=server.base_url, max_retries=0, timeout=60)
    model = OpenAIChatModel(client, "scripted", retry=RetryPolicy(max_attempts=1))
    agent = Think3DAgent(model, reconstructor=reconstructor)
    episode = agent.run(task, agent.scene_for(images))
t1 = time.perf_counter()
out = __import__("pathlib").Path(folder) / f"trajectory-{backend}"
episode.save(out)
write_trajectory_page(out)
saving = time.perf_counter() - t1
s = episode.seconds
stages = {
    "start-up": startup,
    "network (weights)": network_seconds,
    "image decode": decode,
    "reconstruction": sum(recon_seconds),
    "renders": s.get("render", 0.0) + s.get("encode", 0.0),
    "model I/O": s.get("model", 0.0),
    "saving": saving,
}
stages["total"] = time.time() - started_at
complete = episode.status == "answered" and len(episode.renders) == 3
assert complete or (episode.status == "error" and recon_seconds), (episode.status, episode.error)
print(json.dumps({"stages": stages, "stopped": None if complete else episode.error}))
"""


def write_images(folder: Path) -> None:
    """The demo room seen by 8 cameras around it, 504 x 378 JPEGs."""
    sys.path.insert(0, str(ROOT / "src"))
    import numpy as np

    from think3d.geometry import look_at
    from think3d.images import save_image
    from think3d.render import RenderOptions, render_points
    from think3d.scene import Camera
    from think3d.synthetic import demo_room, pinhole

    room = demo_room(640, 480)
    target = np.array([0.0, 0.5, 3.0])
    for k in range(8):
        angle = np.radians(-60 + 120 * k / 7)
        eye = target + 3.2 * np.array([np.sin(angle), -0.35, -np.cos(angle)])
        camera = Camera(K=pinhole(504, 378, 70.0), R=look_at(eye, target), t=eye,
                        width=504, height=378)  # fmt: skip
        image = render_points(room.points, room.colors, camera,
                              render_options=RenderOptions(splat=2)).image  # fmt: skip
        save_image(image, folder / f"view_{k + 1}.jpg")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--backends", type=network_list, default="da3-small,pi3",
                        help=f"comma-separated, of {', '.join(NETWORKS)}")  # fmt: skip
    args = parser.parse_args()
    results: dict[str, dict[str, float]] = {}
    stopped: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as folder:
        write_images(Path(folder))
        for backend in args.backends:
            import time

            started = time.time()
            done = subprocess.run(
                [sys.executable, "-c", CHILD, str(started), backend, str(args.threads), folder,
                 str(ROOT)],
                capture_output=True, text=True, env={**os.environ, "THINK3D_CACHE_DIR": folder},
            )  # fmt: skip
            if done.returncode != 0:
                print(done.stderr[-3000:])
                raise SystemExit(f"{backend} failed")
            outcome = json.loads(done.stdout.strip().splitlines()[-1])
            results[backend] = outcome["stages"]
            if outcome["stopped"]:
                stopped[backend] = outcome["stopped"]
    stages = list(next(iter(results.values())))
    print(f"8 images of 504 x 378 px, 3 renders, {args.threads} threads; seconds")
    print(f"{'stage':>16} " + " ".join(f"{b:>10}" for b in results))
    for stage in stages:
        print(f"{stage:>16} " + " ".join(f"{results[b][stage]:10.2f}" for b in results))
    names = list(results)
    if len(names) == 2:
        a, b = names
        print(f"total {b} / {a}: {results[b]['total'] / results[a]['total']:.2f}")
    for backend, reason in stopped.items():
        print(f"{backend}: the episode ended at reconstruction (random weights: {reason[:90]}...);"
              " its reconstruction is timed, the later stages did not run")  # fmt: skip
    for backend, stage_seconds in results.items():
        slowest = max((k for k in stage_seconds if k != "total"), key=stage_seconds.get)
        verdict = "under" if stage_seconds["total"] < 10 else "OVER"
        print(f"{backend}: {stage_seconds['total']:.2f} s ({verdict} the 10 s target); "
              f"slowest stage: {slowest}")  # fmt: skip


if __name__ == "__main__":
    main()
