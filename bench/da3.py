"""Depth Anything 3 (SMALL, BASE) against our Pi3 on the same inputs, CPU, fp32.

Run: ``.venv/bin/python bench/da3.py [--threads 2] [--cases 2x224x224,8x224x224,2x280x504,8x280x504]
[--models da3-small,da3-base,pi3] [--bf16]``. Every case runs in its own process (clean peak RSS): a
full-size network with random weights (the released widths; no checkpoint needed), one warm-up
forward, then the median of ``--repeats`` timed forwards. 280 x 504 is the DA3 input of a 16:9
frame (longer side 504). The ratio column is Pi3's seconds / the model's, measured in this run;
``--bf16`` also times each backend's bf16 mode (DA3: autocast; Pi3: its trunk in bf16) and its
largest difference to fp32 (depth for DA3, points for Pi3), relative to the largest value.

``--official`` times the official package instead, beside ours, in the same run:
``depth-anything-3==0.1.1`` installed ``--no-deps`` (it pins an old numpy) with the few
packages its network imports, into ``.bench-envs/da3-official`` (created on the first run).
The official network is built from its own preset config with seeded random weights, saved as
a checkpoint in the released layout, and our :func:`~think3d.recon.da3.weights.load_da3`
loads that same file strictly; both get the same input. Printed per case and precision: both
forwards' seconds and their ratio (ours / official), each as the median and range of
``--repeats`` rounds that interleave the two (official, ours, official, ours, …; one timed
forward per process after its warm-up, so that a busy machine slows both alike), and the
largest difference of depth, relative to the largest depth. An environment left half-built
by an earlier run (no package index) is detected and rebuilt.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import NETWORKS, network_list, spread

CASE = r"""
import json, resource, sys, time
import torch
views, height, width, threads, repeats = (int(v) for v in sys.argv[2:7])
model = sys.argv[1]
torch.set_num_threads(threads)
generator = torch.Generator().manual_seed(0)
if model == "pi3":
    from think3d.recon.pi3.network import Pi3
    with torch.device("meta"):
        network = Pi3()
    x = torch.rand(1, views, 3, height, width, generator=generator)
else:
    from think3d.recon.da3.network import DA3Config, DA3Network
    config = DA3Config.released(model[4:])
    with torch.device("meta"):
        network = DA3Network(config)
    x = torch.randn(1, views, 3, height, width, generator=generator)
network = network.to_empty(device="cpu")
with torch.no_grad():
    for name, tensor in network.state_dict().items():
        tensor.copy_(torch.randn(tensor.shape, generator=generator) * 0.02)
    if model == "pi3":
        network.image_mean.copy_(torch.tensor([0.485, 0.456, 0.406]).reshape(1, 3, 1, 1))
        network.image_std.copy_(torch.tensor([0.229, 0.224, 0.225]).reshape(1, 3, 1, 1))
network.eval()

def timed(run):
    times = []
    with torch.inference_mode():
        result = run()
        for _ in range(repeats):
            start = time.perf_counter()
            run()
            times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2], result

def main_output(out):
    return (out.points if model == "pi3" else out["depth"]).float()

seconds, reference = timed(lambda: main_output(network(x)))
params = sum(p.numel() for p in network.parameters())
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
row = {"seconds": seconds, "peak_gib": peak, "params": params}
if sys.argv[7] == "bf16":
    if model == "pi3":  # what Pi3Reconstructor(dtype=bf16) does: the trunk in bf16
        network.encoder.to(torch.bfloat16)
        network.decoder.to(torch.bfloat16)
        run = lambda: main_output(network(x))
    else:  # what DA3Reconstructor(dtype=bf16) does: autocast
        def run():
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return main_output(network(x))
    row["bf16_seconds"], low = timed(run)
    row["bf16_rel_diff"] = float((low - reference).abs().max() / reference.abs().max())
print(json.dumps(row))
"""


def run(model: str, case: tuple[int, int, int], threads: int, repeats: int, bf16: bool) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    precision = "bf16" if bf16 else "fp32"
    result = subprocess.run(
        [sys.executable, "-c", CASE, model, *map(str, case), str(threads), str(repeats), precision],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


OFFICIAL_ENV = Path(__file__).resolve().parents[1] / ".bench-envs" / "da3-official"
OFFICIAL_PACKAGES = [
    ["torch==2.13.0"],
    ["--no-deps", "depth-anything-3==0.1.1"],
    ["numpy", "einops", "safetensors", "huggingface_hub", "omegaconf", "addict", "pillow",
     "opencv-python-headless"],
]  # fmt: skip

# The timed part of both children below (each in its own environment): ``net``, ``folder``,
# ``precision`` and ``repeats`` are set; leaves ``depth`` (the warm-up's) and ``times``.
TIME_FORWARD = r"""
x = torch.load(f"{folder}/input.pt")
def run():
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16,
                                                enabled=precision == "bf16"):
        return net(x)["depth"].float()
depth = run()
times = []
for _ in range(repeats):
    start = time.perf_counter(); run(); times.append(time.perf_counter() - start)
"""

# Runs in the official environment: build, seed, save the checkpoint, time, save depth.
OFFICIAL = (
    r"""
import json, sys, time, warnings
warnings.filterwarnings("ignore")
import torch
from safetensors.torch import save_file
from depth_anything_3.cfg import create_object, load_config
from depth_anything_3.registry import MODEL_REGISTRY
preset, folder, precision = sys.argv[1], sys.argv[2], sys.argv[5]
threads, repeats = int(sys.argv[3]), int(sys.argv[4])
torch.set_num_threads(threads)
torch.manual_seed(0)
net = create_object(load_config(MODEL_REGISTRY[f"da3-{preset}"])).eval()
generator = torch.Generator().manual_seed(0)
with torch.no_grad():
    for tensor in net.state_dict().values():
        if tensor.is_floating_point():
            tensor.copy_(torch.randn(tensor.shape, generator=generator) * 0.02)
# As the released file holds them: a tensor that several modules share, stored once.
tensors, seen = {}, set()
for key, value in net.state_dict().items():
    if value.data_ptr() not in seen:
        seen.add(value.data_ptr())
        tensors[f"model.{key}"] = value.contiguous().clone()
save_file(tensors, f"{folder}/model.safetensors")
"""
    + TIME_FORWARD
    + r"""torch.save(depth, f"{folder}/official_depth.pt")
print(json.dumps({"seconds": sorted(times)[len(times) // 2]}))
"""
)

# Runs in the project's environment on the same checkpoint and input.
OURS = (
    r"""
import json, sys, time
import torch
from think3d.recon.da3.weights import load_da3
folder, threads, repeats, precision = sys.argv[1], *map(int, sys.argv[2:4]), sys.argv[4]
torch.set_num_threads(threads)
net = load_da3(f"{folder}/model.safetensors").eval()
"""
    + TIME_FORWARD
    + r"""official = torch.load(f"{folder}/official_depth.pt")
difference = float((depth - official).abs().max() / official.abs().max())
print(json.dumps({"seconds": sorted(times)[len(times) // 2], "rel_diff": difference}))
"""
)


def official_environment() -> Path:
    """The official package's environment, made once and checked every time: one that an
    earlier run left half-built (an unreachable package index, an interrupted install) is
    rebuilt, never used."""
    python = OFFICIAL_ENV / "bin" / "python"
    complete = OFFICIAL_ENV / ".complete"
    if python.exists() and complete.exists() and _imports_official(python):
        return python
    if OFFICIAL_ENV.exists():
        print(f"{OFFICIAL_ENV} is incomplete (an earlier install stopped): rebuilding it",
              flush=True)  # fmt: skip
        shutil.rmtree(OFFICIAL_ENV)
    print(f"creating {OFFICIAL_ENV} (once) ...", flush=True)
    steps = [("python -m venv", [sys.executable, "-m", "venv", str(OFFICIAL_ENV)])]
    steps += [
        (f"pip install {' '.join(group)}", [str(python), "-m", "pip", "install", "-q", *group])
        for group in OFFICIAL_PACKAGES
    ]
    for label, step in steps:
        done = subprocess.run(step, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise SystemExit(
                f"could not build {OFFICIAL_ENV}: `{label}` failed:\n"
                f"{(done.stderr or done.stdout)[-1500:]}\nIs the package index reachable? The "
                f"half-built folder is removed on the next run (or delete {OFFICIAL_ENV})."
            )
    if not _imports_official(python):
        raise SystemExit(f"{OFFICIAL_ENV} was built but cannot import depth_anything_3; delete it")
    complete.write_text("depth-anything-3==0.1.1\n")
    return python


def _imports_official(python: Path) -> bool:
    check = "import torch, depth_anything_3.cfg, safetensors"
    return (
        subprocess.run([str(python), "-c", check], capture_output=True, check=False).returncode == 0
    )


def _child_seconds(command: list[str], env: dict[str, str], what: str) -> dict:
    done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{what} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def official_comparison(args: argparse.Namespace) -> None:
    import tempfile

    import torch

    python = official_environment()
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads), MKL_NUM_THREADS=str(args.threads))
    cases = [tuple(int(v) for v in case.split("x")) for case in args.cases.split(",")]
    precisions = ["fp32", "bf16"] if args.bf16 else ["fp32"]
    print(f"{'views x H x W':>14} {'model':>10} {'prec.':>5} {'official s (min-max)':>24} "
          f"{'ours s (min-max)':>24} {'ours / official':>24} "
          f"{'max rel. diff (depth)':>22}")  # fmt: skip
    for preset in [m[4:] for m in args.models if m.startswith("da3-")]:
        for views, height, width in cases:
            for precision in precisions:
                with tempfile.TemporaryDirectory() as folder:
                    generator = torch.Generator().manual_seed(1)
                    x = torch.randn(1, views, 3, height, width, generator=generator)
                    torch.save(x, f"{folder}/input.pt")
                    # Interleaved, official then ours, one timed forward each per round: a
                    # busy machine slows both alike (one after the other, a repeat gave
                    # ours / official 8.7 and the next run 0.16).
                    theirs, mine, differences = [], [], []
                    for _ in range(args.repeats):
                        official = _child_seconds(
                            [str(python), "-c", OFFICIAL, preset, folder, str(args.threads), "1",
                             precision], env, "the official forward",
                        )  # fmt: skip
                        ours = _child_seconds(
                            [sys.executable, "-c", OURS, folder, str(args.threads), "1",
                             precision], env, "our forward",
                        )  # fmt: skip
                        theirs.append(official["seconds"])
                        mine.append(ours["seconds"])
                        differences.append(ours["rel_diff"])
                ratios = [m / t for m, t in zip(mine, theirs, strict=True)]
                print(
                    f"{f'{views}x{height}x{width}':>14} {'da3-' + preset:>10} {precision:>5} "
                    f"{spread(theirs):>24} {spread(mine):>24} {spread(ratios):>24} "
                    f"{max(differences):>22.1e}"
                )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", default="2x224x224,8x224x224,2x280x504,8x280x504")
    parser.add_argument("--models", type=network_list, default="da3-small,da3-base,pi3",
                        help=f"comma-separated, of {', '.join(NETWORKS)}")  # fmt: skip
    parser.add_argument("--bf16", action="store_true", help="also time bf16 and its difference")
    parser.add_argument(
        "--official", action="store_true", help="the official DA3 package beside ours"
    )
    args = parser.parse_args()
    if args.official:
        official_comparison(args)
        return
    models = args.models
    cases = [tuple(int(v) for v in case.split("x")) for case in args.cases.split(",")]
    print(
        f"{'views x H x W':>14} {'model':>10} {'params M':>9} {'seconds':>8} {'peak GiB':>9} "
        f"{'Pi3 / this':>10}"
    )
    for case in cases:
        results = {
            model: run(model, case, args.threads, args.repeats, args.bf16) for model in models
        }
        for model, result in results.items():
            ratio = (
                f"{results['pi3']['seconds'] / result['seconds']:>9.1f}x"
                if "pi3" in results
                else ""
            )
            bf16 = ""
            if "bf16_seconds" in result:
                share = result["bf16_seconds"] / result["seconds"]
                bf16 = (
                    f"  bf16 {result['bf16_seconds']:.2f} s ({share:.2f}x of fp32, max rel. "
                    f"diff {result['bf16_rel_diff']:.1e})"
                )
            print(
                f"{'x'.join(map(str, case)):>14} {model:>10} {result['params'] / 1e6:>9.1f} "
                f"{result['seconds']:>8.2f} {result['peak_gib']:>9.2f} {ratio:>10}{bf16}"
            )


if __name__ == "__main__":
    main()
