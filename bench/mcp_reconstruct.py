"""The MCP server's second reconstruction: with its backend pool (the network stays loaded)
against building a fresh backend per call (the network reloaded), in the same run.

Run: ``.venv/bin/python bench/mcp_reconstruct.py [--threads 1]``. A DA3-SMALL-sized network
with random weights (the released widths, 34 M parameters; written to a temporary checkpoint,
no download), three 320x240 images per call, each call a cache miss (new images). Printed: the
first call (network load + forward), the second call through the server (forward only), and the
second call with a fresh backend (what every miss cost before the pool), and their ratio.
"""

from __future__ import annotations

import argparse
import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import asyncio  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from think3d.recon import BackendOptions, create_backend, reconstruct  # noqa: E402
from think3d.recon.da3.network import RAY_NORM, DA3Config, DA3Network  # noqa: E402
from think3d.serve.mcp_tools import SceneStore, build_mcp_server  # noqa: E402

SMALL = DA3Config.released("small")


def random_checkpoint(path: Path) -> None:
    """A DA3-SMALL file in the released layout (``model.`` prefix, the ray head's shared
    LayerNorm once, a pose encoder): N(0, 0.02) weights, as ``bench/da3.py`` uses."""
    import torch
    from safetensors.torch import save_file

    generator = torch.Generator().manual_seed(0)
    state = {}
    for key, value in DA3Network(SMALL).state_dict().items():
        if any(key.startswith(RAY_NORM.format(level=level)) for level in (1, 2, 3)):
            continue
        state[f"model.{key}"] = (torch.randn(value.shape, generator=generator) * 0.02).contiguous()
    state["model.cam_enc.pose_branch.0.weight"] = torch.randn(8, 9, generator=generator)
    state["model.cam_enc.token_norm.weight"] = torch.ones(SMALL.dim)
    save_file(state, str(path))


def image_set(folder: Path, seed: int) -> list[str]:
    rng = np.random.default_rng(seed)
    names = []
    for k in range(3):
        name = f"set{seed}_{k}.png"
        Image.fromarray(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)).save(folder / name)
        names.append(name)
    return names


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    import torch
    from mcp import Client

    torch.set_num_threads(args.threads)
    folder = Path(tempfile.mkdtemp())
    random_checkpoint(folder / "da3-small.safetensors")
    os.environ["THINK3D_DA3_WEIGHTS"] = str(folder / "da3-small.safetensors")
    os.environ["THINK3D_CACHE_DIR"] = str(folder / "cache")
    sets = [image_set(folder, seed) for seed in range(3)]

    async def server_calls() -> list[float]:
        server = build_mcp_server(SceneStore(roots=[folder], threads=args.threads))
        times = []
        async with Client(server) as client:
            for images in sets[:2]:
                started = time.perf_counter()
                result = await client.call_tool("reconstruct", {"images": images, "backend": "da3"})
                times.append(time.perf_counter() - started)
                assert not result.is_error, result
        return times

    first, pooled = asyncio.run(server_calls())
    options = BackendOptions("da3", threads=args.threads)
    started = time.perf_counter()  # the old way: a fresh backend (and network load) per miss
    reconstruct([folder / name for name in sets[2]], create_backend(options))
    fresh = time.perf_counter() - started
    print(f"MCP reconstruct, DA3-SMALL random weights, 3 x 320x240, {args.threads} thread(s):")
    print(f"  first call (load + forward)        {first:6.2f} s")
    print(f"  second call, pooled backend        {pooled:6.2f} s")
    print(f"  second call, fresh backend (old)   {fresh:6.2f} s")
    print(f"  fresh / pooled: {fresh / pooled:.2f}x (saved {fresh - pooled:.2f} s per miss)")


if __name__ == "__main__":
    main()
