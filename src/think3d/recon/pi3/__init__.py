"""Pi3 (π³): our implementation of the network, strict loading of the official weights, and
the reconstruction backend. Weights licence: CC BY-NC 4.0 (see ``weights.py``)."""

from think3d.recon.pi3.backend import Pi3Reconstructor
from think3d.recon.pi3.network import Pi3, Pi3Config, Pi3Output
from think3d.recon.pi3.weights import PI3_REPO, load_pi3, resolve_weights

__all__ = [
    "PI3_REPO",
    "Pi3",
    "Pi3Config",
    "Pi3Output",
    "Pi3Reconstructor",
    "load_pi3",
    "resolve_weights",
]
