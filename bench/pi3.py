"""Pi3 forward benchmark: the full-size network (random weights) on the CPU, or a GPU.

Run: ``.venv/bin/python bench/pi3.py`` (CPU: 2x224² and 4x224², fp32, 2 threads) or
``bench/pi3.py --device cuda --views 8 --height 378 --width 672 --dtype bf16``.

Each case runs in a fresh subprocess so that peak memory (max RSS on the CPU, the CUDA
allocator's peak on a GPU) belongs to that case alone. No official time is printed: the
official Pi3 code is not packaged (it lives only in its GitHub repository, which this
workplace cannot reach), and a time quoted from elsewhere is not a measurement of this run.
Its architecture is checked instead against the official state dict
(``tests/recon/test_pi3_network.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CASE = r"""
import json, resource, sys, time
import torch
from think3d.recon.pi3.network import Pi3

views, height, width = (int(v) for v in sys.argv[1:4])
device, dtype = sys.argv[4:6]
threads, repeats = int(sys.argv[6]), int(sys.argv[7])
torch.set_num_threads(threads)
dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[dtype]
with torch.device("meta"):
    network = Pi3()
network = network.to_empty(device=device)
generator = torch.Generator(device="cpu").manual_seed(0)
with torch.no_grad():
    for name, tensor in network.state_dict().items():
        if name in ("image_mean", "image_std"):
            continue
        tensor.copy_(torch.randn(tensor.shape, generator=generator) * 0.02)
    network.image_mean.copy_(torch.tensor([0.485, 0.456, 0.406]).reshape(1, 3, 1, 1))
    network.image_std.copy_(torch.tensor([0.229, 0.224, 0.225]).reshape(1, 3, 1, 1))
network.eval()
network.encoder.to(dtype)
network.decoder.to(dtype)
images = torch.rand(1, views, 3, height, width, generator=generator).to(device)
if device.startswith("cuda"):
    torch.cuda.reset_peak_memory_stats()
times = []
with torch.inference_mode():
    network(images)  # warm-up
    for _ in range(repeats):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        start = time.perf_counter()
        network(images)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
peak = (torch.cuda.max_memory_allocated() / 2**30 if device.startswith("cuda")
        else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)
params = sum(p.numel() for p in network.parameters())
print(json.dumps({"seconds": sorted(times)[len(times) // 2], "peak_gib": peak, "params": params}))
"""


def run_case(
    views: int, height: int, width: int, device: str, dtype: str, threads: int, repeats: int
) -> dict:
    env = dict(
        os.environ,
        OMP_NUM_THREADS=str(threads),
        OPENBLAS_NUM_THREADS=str(threads),
        MKL_NUM_THREADS=str(threads),
    )
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            CASE,
            str(views),
            str(height),
            str(width),
            device,
            dtype,
            str(threads),
            str(repeats),
        ],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", default=None, choices=["fp32", "bf16"])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--views", type=int, nargs="*", default=None)
    parser.add_argument("--height", type=int, default=None)
    parser.add_argument("--width", type=int, default=None)
    args = parser.parse_args()
    gpu = args.device.startswith("cuda")
    dtype = args.dtype or ("bf16" if gpu else "fp32")
    height = args.height or (378 if gpu else 224)
    width = args.width or (672 if gpu else 224)
    views = args.views or ([8] if gpu else [2, 4])
    print(
        f"Pi3 forward, full-size network with random weights, {args.device}, {dtype}, "
        f"{args.threads} threads, median of {args.repeats} after a warm-up\n"
    )
    print(f"{'views':>5} {'size':>9} {'think3d s':>10} {'peak GiB':>9}")
    params = None
    for count in views:
        result = run_case(count, height, width, args.device, dtype, args.threads, args.repeats)
        params = result["params"]
        print(
            f"{count:>5} {height:>4}x{width:<4} {result['seconds']:>10.2f} "
            f"{result['peak_gib']:>9.2f}"
        )
    print(f"\nparameters: {params:,}")


if __name__ == "__main__":
    main()
