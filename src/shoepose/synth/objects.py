"""The ``objects`` stage: the meshes of the object class, as BOP model files.

Writes ``models_dir/obj_NNNNNN.ply`` (object ids from 1; binary PLY in millimetres, see
:mod:`shoepose.io.models`) and ``models_info.json`` (``{"1": {"diameter": ..., "min_x": ..., ...}}``,
millimetres). In memory, meshes are in metres in the object frame of docs/architecture.md: origin at the
bounding-box centre, x heel -> toe, z up out of the sole, y = z cross x.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from shoepose.config import ObjectsConfig
from shoepose.errors import ConfigError, DataFileError
from shoepose.geometry.mesh import ObjectMesh
from shoepose.io.images import PartialFolder, write_json
from shoepose.io.models import MESH_SUFFIXES, models_info, read_model_ply, write_model_ply
from shoepose.synth.shoes import generate_shoe

MODEL_GLOB = "obj_??????.ply"


def model_path(models_dir: Path, obj_id: int) -> Path:
    """``models_dir/obj_NNNNNN.ply``, the BOP name of object ``obj_id``."""
    return Path(models_dir) / f"obj_{obj_id:06d}.ply"


def _procedural(cfg: ObjectsConfig) -> list[ObjectMesh]:
    """``cfg.num_objects`` shoes, object i from the i-th child of ``SeedSequence(cfg.seed)``."""
    children = np.random.SeedSequence(cfg.seed).spawn(cfg.num_objects)
    return [
        generate_shoe(int(child.generate_state(1)[0]), cfg.procedural)
        for child in tqdm(children, desc="objects: generating shoes", unit="shoe")
    ]


def _from_mesh_dir(cfg: ObjectsConfig) -> list[ObjectMesh]:
    """Every .ply/.obj in ``cfg.mesh_dir``, sorted by name, scaled to metres and re-centred."""
    if cfg.mesh_dir is None:
        raise ConfigError("objects.mesh_dir = None: expected a folder of meshes when objects.source is mesh_dir")
    mesh_dir = Path(cfg.mesh_dir)
    if not mesh_dir.is_dir():
        raise DataFileError(mesh_dir, "no such folder; expected a folder of .ply/.obj meshes")
    files = sorted(f for f in mesh_dir.iterdir() if f.suffix.lower() in MESH_SUFFIXES and f.is_file())
    if not files:
        raise DataFileError(mesh_dir, "no .ply or .obj files; expected a folder of meshes")
    return [
        read_model_ply(f, scale_to_m=cfg.mesh_scale_to_m).recentred()
        for f in tqdm(files, desc="objects: reading meshes", unit="mesh")
    ]


def make_objects(cfg: ObjectsConfig, models_dir: Path, models_info_path: Path) -> dict[int, ObjectMesh]:
    """Make the object class and write its model files; returns {obj_id: mesh (metres)}, ids from 1.

    ``cfg.source == "procedural"``: ``cfg.num_objects`` shoes from :func:`generate_shoe`, seeds drawn
    from ``numpy.random.SeedSequence(cfg.seed).spawn``. ``"mesh_dir"``: every ``.ply``/``.obj`` file
    in ``cfg.mesh_dir`` sorted by name, scaled by ``cfg.mesh_scale_to_m`` and re-centred on its
    bounding box; they are taken to be oriented in the class frame already, and ``num_objects`` is
    ignored. A missing or empty folder is a :class:`DataFileError`.

    ``models_dir`` is written as ``<models_dir>.partial`` and renamed when complete; it must not
    exist yet (FileExistsError: an earlier class is never silently replaced).
    """
    meshes = _procedural(cfg) if cfg.source == "procedural" else _from_mesh_dir(cfg)
    objects = {obj_id: mesh for obj_id, mesh in enumerate(meshes, start=1)}
    with PartialFolder(models_dir) as partial_dir:
        for obj_id, mesh in objects.items():
            write_model_ply(mesh, model_path(partial_dir, obj_id))
    write_json(models_info_path, {str(obj_id): models_info(mesh) for obj_id, mesh in objects.items()})
    return objects


def load_objects(models_dir: Path) -> dict[int, ObjectMesh]:
    """The models written by :func:`make_objects`: {obj_id: mesh (metres)}, from ``obj_NNNNNN.ply``."""
    models_dir = Path(models_dir)
    files = sorted(models_dir.glob(MODEL_GLOB))
    if not files:
        raise DataFileError(models_dir, f"no model files; expected {MODEL_GLOB} files written by the objects stage")
    return {int(f.stem[len("obj_") :]): read_model_ply(f) for f in files}
