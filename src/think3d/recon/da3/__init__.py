"""Depth Anything 3: our implementation of the network, strict loading of the official
SMALL/BASE weights (Apache-2.0) and the reconstruction backend. Importing this package imports
PyTorch and OpenCV; ``think3d.recon.load_da3`` reaches :func:`load_da3` lazily."""

from think3d.recon.da3.backend import DA3_CONF_PERCENTILE, DA3Reconstructor, da3_points
from think3d.recon.da3.network import DA3Config, DA3Network
from think3d.recon.da3.preprocess import DA3_PROCESS_RES
from think3d.recon.da3.weights import DA3_CHECKPOINTS, Preset, load_da3, resolve_weights

__all__ = [
    "DA3_CHECKPOINTS",
    "DA3_CONF_PERCENTILE",
    "DA3_PROCESS_RES",
    "DA3Config",
    "DA3Network",
    "DA3Reconstructor",
    "Preset",
    "da3_points",
    "load_da3",
    "resolve_weights",
]
