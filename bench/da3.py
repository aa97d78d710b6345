"""Depth Anything 3 (SMALL, BASE) against our Pi3 on the same inputs, CPU, fp32.

Run: ``.venv/bin/python bench/da3.py [--threads 2] [--cases 2x224x224,8x224x224,2x280x504,8x280x504]
[--models da3-small,da3-base,pi3] [--bf16]``. Every case runs in its own process (clean peak RSS): a
full-size network with random weights (the released widths; no checkpoint needed), one warm-up
forward, then the median of ``--repeats`` timed forwards. 280 x 504 is the DA3 input of a 16:9
frame (longer side 504). The ratio column is Pi3's seconds / the model's, measured in this run;
``--bf16`` also times each backend's bf16 mode (DA3: autocast; Pi3: its trunk in bf16) and its
largest difference to fp32 (depth for DA3, points for Pi3), relative to the largest value.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", default="2x224x224,8x224x224,2x280x504,8x280x504")
    parser.add_argument("--models", default="da3-small,da3-base,pi3")
    parser.add_argument("--bf16", action="store_true", help="also time bf16 and its difference")
    args = parser.parse_args()
    models = args.models.split(",")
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
