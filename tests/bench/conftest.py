"""Benchmark tests reuse the tiny Pi3 networks of the reconstruction tests."""

from ..recon.conftest import pinhole_pi3  # noqa: F401  (a fixture, registered by import)
