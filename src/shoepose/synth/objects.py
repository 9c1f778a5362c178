"""The ``objects`` stage: the meshes of the object class, as BOP model files.

Writes ``models_dir/obj_NNNNNN.ply`` (object ids from 1; binary PLY in millimetres, see
:mod:`shoepose.io.models`) and ``models_info.json`` (``{"1": {"diameter": ..., "min_x": ..., ...}}``,
millimetres, with BOP's ``symmetries_discrete`` / ``symmetries_continuous`` where a model has them). In memory, meshes are in metres in the object frame of docs/architecture.md: origin at the
bounding-box centre, x heel -> toe, z up out of the sole, y = z cross x.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from shoepose.config import ObjectsConfig, SymmetryConfig
from shoepose.errors import ConfigError, DataFileError
from shoepose.geometry.mesh import ObjectMesh
from shoepose.geometry.symmetry import Symmetries, find_symmetries
from shoepose.io.images import PartialFolder, write_json
from shoepose.io.models import MESH_SUFFIXES, models_info, read_model, write_model_ply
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


def mesh_dir_files(cfg: ObjectsConfig) -> list[Path]:
    """Every file of ``cfg.mesh_dir`` (meshes, their MTL files and textures; hidden files left out),
    sorted: the ``objects`` rule's inputs. Empty when the class is procedural or the folder is not
    there (the stage then names the problem)."""
    if cfg.source != "mesh_dir" or cfg.mesh_dir is None or not Path(cfg.mesh_dir).is_dir():
        return []
    return sorted(f for f in Path(cfg.mesh_dir).rglob("*") if f.is_file() and not f.name.startswith("."))


def mesh_dir_stamps(cfg: ObjectsConfig) -> dict[str, int]:
    """{file name under ``cfg.mesh_dir``: modification time, ns} of :func:`mesh_dir_files`: a param of
    the ``objects`` rule, so that a touched mesh reruns it as a changed, added or removed one does
    (Snakemake itself reruns only on a changed checksum for files under 1 MB)."""
    root = Path(cfg.mesh_dir) if cfg.mesh_dir is not None else Path()
    return {str(f.relative_to(root)): f.stat().st_mtime_ns for f in mesh_dir_files(cfg)}


def _from_mesh_dir(cfg: ObjectsConfig) -> tuple[list[str], list[ObjectMesh]]:
    """The names of the .ply/.obj files in ``cfg.mesh_dir``, sorted, and their meshes scaled to metres
    and re-centred."""
    if cfg.mesh_dir is None:
        raise ConfigError("objects.mesh_dir = None: expected a folder of meshes when objects.source is mesh_dir")
    mesh_dir = Path(cfg.mesh_dir)
    if not mesh_dir.is_dir():
        raise DataFileError(mesh_dir, "no such folder; expected a folder of .ply/.obj meshes")
    files = sorted(f for f in mesh_dir.iterdir() if f.suffix.lower() in MESH_SUFFIXES and f.is_file())
    if not files:
        raise DataFileError(mesh_dir, "no .ply or .obj files; expected a folder of meshes")
    meshes = [
        read_model(f, scale_to_m=cfg.mesh_scale_to_m).recentred()
        for f in tqdm(files, desc="objects: reading meshes", unit="mesh")
    ]
    return [f.name for f in files], meshes


def _symmetries(cfg: SymmetryConfig, names: list[str], meshes: list[ObjectMesh]) -> list[Symmetries]:
    """Each mesh's symmetries: given in ``cfg.given`` under its file name, else found (``cfg.detect``), else none."""
    unknown = sorted(set(cfg.given) - set(names))
    if unknown:
        raise ConfigError(
            f"objects.symmetry.given names {unknown}; expected mesh file names of objects.mesh_dir: {names}"
        )
    out = []
    for name, mesh in tqdm(list(zip(names, meshes)), desc="objects: symmetries", unit="mesh"):
        if name in cfg.given:
            try:
                out.append(Symmetries.from_models_info(cfg.given[name]))
            except ValueError as error:
                raise ConfigError(f"objects.symmetry.given.{name}: {error}") from None
        elif cfg.detect:
            diameter_m = models_info(mesh)["diameter"] / 1000.0
            out.append(find_symmetries(mesh, diameter_m, cfg.distance_fraction, cfg.colour_tolerance))
        else:
            out.append(Symmetries.none())
    return out


def make_objects(cfg: ObjectsConfig, models_dir: Path, models_info_path: Path) -> dict[int, ObjectMesh]:
    """Make the object class and write its model files; returns {obj_id: mesh (metres)}, ids from 1.

    ``cfg.source == "procedural"``: ``cfg.num_objects`` shoes from :func:`generate_shoe`, seeds drawn
    from ``numpy.random.SeedSequence(cfg.seed).spawn``. ``"mesh_dir"``: every ``.ply``/``.obj`` file
    in ``cfg.mesh_dir`` sorted by name, scaled by ``cfg.mesh_scale_to_m`` and re-centred on its
    bounding box; they are taken to be oriented in the class frame already, and ``num_objects`` is
    ignored. A missing or empty folder is a :class:`DataFileError`. Each model's symmetries
    (``cfg.symmetry``) go into its ``models_info.json`` entry.

    ``models_dir`` is written as ``<models_dir>.partial`` and renamed when complete; it must not
    exist yet (FileExistsError: an earlier class is never silently replaced).
    """
    if cfg.source == "procedural":
        meshes = _procedural(cfg)
        names = [model_path(Path(), obj_id).name for obj_id in range(1, len(meshes) + 1)]
    else:
        names, meshes = _from_mesh_dir(cfg)
    symmetries = _symmetries(cfg.symmetry, names, meshes)
    objects = {obj_id: mesh for obj_id, mesh in enumerate(meshes, start=1)}
    with PartialFolder(models_dir) as partial_dir:
        for obj_id, mesh in objects.items():
            write_model_ply(mesh, model_path(partial_dir, obj_id))
    info = {
        str(obj_id): models_info(mesh) | symmetry.to_models_info()
        for (obj_id, mesh), symmetry in zip(objects.items(), symmetries)
    }
    write_json(models_info_path, info)
    return objects


def load_objects(models_dir: Path) -> dict[int, ObjectMesh]:
    """The models written by :func:`make_objects`: {obj_id: mesh (metres)}, from ``obj_NNNNNN.ply``."""
    models_dir = Path(models_dir)
    files = sorted(models_dir.glob(MODEL_GLOB))
    if not files:
        raise DataFileError(models_dir, f"no model files; expected {MODEL_GLOB} files written by the objects stage")
    return {int(f.stem[len("obj_") :]): read_model(f) for f in files}
