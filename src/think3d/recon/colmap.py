"""Classical reconstruction with COLMAP (pycolmap): SIFT, exhaustive matching, incremental SfM.

No learned weights and CPU only: for users without a GPU or Pi3 weights, and as a pose oracle
in tests. One camera model (``SIMPLE_PINHOLE``, one focal length shared by all views) keeps
few-view problems well posed. The points are COLMAP's sparse triangulated points, colored from
the images. Real few-view inputs often fail to register: that is a clear error naming ``pi3``,
never an empty or partial scene.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from think3d.errors import MissingDependencyError, ReconstructionError
from think3d.recon.base import Progress, ReconstructionSettings
from think3d.recon.postprocess import reanchor
from think3d.scene import Camera, Scene
from think3d.threads import check_threads

__all__ = ["ColmapReconstructor"]


class ColmapReconstructor:
    """Incremental structure from motion with pycolmap.

    Args:
        threads: CPU threads for extraction, matching and mapping (``-1``: all).
        seed: COLMAP's random seed, for repeatable results.
    """

    name = "colmap"

    def __init__(self, threads: int = 1, seed: int = 0) -> None:
        try:
            import pycolmap
        except ImportError as exc:
            raise MissingDependencyError(
                "the colmap backend needs pycolmap: pip install 'think3d[recon]'"
            ) from exc
        self._pycolmap = pycolmap
        # -1 is COLMAP's "all"; any other count is bounded by the CPUs (a billion threads
        # ended in std::bad_alloc inside COLMAP).
        self.threads = threads if threads == -1 else check_threads(threads, "colmap threads")
        self.seed = seed

    @property
    def weights_id(self) -> str:
        return f"pycolmap-{self._pycolmap.__version__}-simple-pinhole-seed{self.seed}"

    def reconstruct(
        self,
        images: Sequence[np.ndarray],
        settings: ReconstructionSettings,
        progress: Progress | None = None,
    ) -> Scene:
        pycolmap = self._pycolmap
        report = progress or (lambda stage: None)
        if len(images) < 2:
            raise ReconstructionError(
                "colmap needs at least 2 images; use --backend pi3 for a single image"
            )
        quiet = pycolmap.logging.minloglevel
        pycolmap.logging.minloglevel = 3  # our own error says what failed; keep glog quiet
        try:
            return self._run(images, settings, report)
        finally:
            pycolmap.logging.minloglevel = quiet

    def _run(
        self, images: Sequence[np.ndarray], settings: ReconstructionSettings, report: Progress
    ) -> Scene:
        pycolmap = self._pycolmap
        with tempfile.TemporaryDirectory(prefix="think3d-colmap-") as folder:
            root = Path(folder)
            image_dir = root / "images"
            image_dir.mkdir()
            names = [f"{k + 1:04d}.png" for k in range(len(images))]
            report("preprocess")
            for name, image in zip(names, images, strict=True):
                Image.fromarray(image).save(image_dir / name)
            database = root / "database.db"
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = "SIMPLE_PINHOLE"
            extraction = pycolmap.FeatureExtractionOptions()
            extraction.num_threads = self.threads
            extraction.use_gpu = False
            report("forward")
            pycolmap.extract_features(
                database,
                image_dir,
                image_names=names,
                camera_mode=pycolmap.CameraMode.SINGLE,
                reader_options=reader,
                extraction_options=extraction,
                device=pycolmap.Device.cpu,
            )
            matching = pycolmap.FeatureMatchingOptions()
            matching.num_threads = self.threads
            matching.use_gpu = False
            pycolmap.match_exhaustive(
                database, matching_options=matching, device=pycolmap.Device.cpu
            )
            options = pycolmap.IncrementalPipelineOptions()
            options.num_threads = self.threads
            options.random_seed = self.seed
            options.min_model_size = 2
            options.multiple_models = False
            models = pycolmap.incremental_mapping(
                database, image_dir, root / "sparse", options=options
            )
            report("filter")
            model = max(models.values(), key=lambda m: m.num_reg_images(), default=None)
            registered = 0 if model is None else model.num_reg_images()
            if model is None or registered < len(images) or model.num_points3D() == 0:
                raise ReconstructionError(
                    f"colmap registered {registered} of {len(images)} images; few-view and "
                    "low-texture inputs often fail with classical SfM: use --backend pi3"
                )
            return self._scene(model, names, images, settings)

    def _scene(
        self,
        model,
        names: list[str],
        images: Sequence[np.ndarray],
        settings: ReconstructionSettings,
    ) -> Scene:
        by_name = {image.name: image for image in model.images.values()}
        c2w, intrinsics = [], []
        for name in names:
            image = by_name[name]
            w2c = np.eye(4)
            w2c[:3, :4] = image.cam_from_world().matrix()
            c2w.append(np.linalg.inv(w2c))
            camera = model.cameras[image.camera_id]
            K = np.asarray(camera.calibration_matrix(), dtype=np.float64)
            # COLMAP puts the center of the top-left pixel at (0.5, 0.5); we put it at (0, 0).
            K[0, 2] -= 0.5
            K[1, 2] -= 0.5
            intrinsics.append(K)
        points = np.array([p.xyz for p in model.points3D.values()], dtype=np.float64)
        colors = np.array([p.color for p in model.points3D.values()], dtype=np.uint8)
        if len(points) > settings.max_points:
            keep = np.linspace(0, len(points) - 1, settings.max_points).round().astype(np.int64)
            points, colors = points[keep], colors[keep]
        poses, points = reanchor(np.stack(c2w), points)
        cameras = tuple(
            Camera.from_c2w(intrinsics[k], poses[k], images[k].shape[1], images[k].shape[0])
            for k in range(len(names))
        )
        return Scene(
            points=points.astype(np.float32),
            colors=colors,
            cameras=cameras,
            # What only this backend knows; recon.api adds backend, weights, settings, images.
            source={"sparse_points": len(points)},
        )
