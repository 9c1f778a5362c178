"""Ray-cast renderer of objects on a table: RGB, exact depth, instance ids, normals, object coordinates.

Conventions:

- World frame: z up, the table top is the plane z = 0, the table a square centred at the origin.
- Cameras use the OpenCV frame (x right, y down, z forward) with pixel centres at integer (u, v);
  poses are ``T_world_camera`` (4, 4), ``p_world = T_world_camera @ p_camera``.
- Depth is exact z-depth in metres (distance along the optical axis), 0 where no surface is hit.
- Instance ids: -1 plain background, 0 the table, k >= 1 the object with ``instance_id`` k.
- Colours (mesh vertex colours or textures, table textures, the background) are sRGB; shading
  happens in linear light (an sRGB gamma of 2.2) and the result is encoded back to sRGB uint8. A
  textured mesh's albedo is its texture sampled at each hit's texture coordinates (interpolated
  from its triangle's corners); other meshes interpolate their vertex colours.

Shading: Lambertian diffuse under one directional light plus an ambient term and a small
Blinn-Phong highlight; a point is in shadow when a ray towards the light hits any geometry. One
primary ray per pixel centre (no anti-aliasing), cast with Open3D's Embree ``RaycastingScene``.
"""

from __future__ import annotations

import colorsys
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import open3d as o3d

from shoepose.config import LightingConfig
from shoepose.geometry.camera import PinholeCamera, camera_rays, project
from shoepose.geometry.mesh import ObjectMesh
from shoepose.geometry.transforms import invert_transform, rotate_vectors, transform_points
from shoepose.synth.textures import TEXTURES

GAMMA = 2.2
SPECULAR_WEIGHT = 0.12
SHININESS = 40.0
SHADOW_OFFSET_M = 1e-4  # shadow rays start this far off the surface, so they do not hit it
MESH_CASTERS_KEPT = 64  # meshes whose ray-casting scenes a MeshCasters keeps (least recently cast dropped)


def _check_transform(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {T.shape}")
    return T


def _normalised(vectors: np.ndarray) -> np.ndarray:
    """(N, 3) vectors scaled to unit length (zero vectors stay zero)."""
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    return vectors / np.where(norms > 0, norms, 1.0)


def srgb_to_linear(rgb: np.ndarray) -> np.ndarray:
    """sRGB values in [0, 1] to linear light (gamma 2.2)."""
    return np.clip(rgb, 0.0, 1.0) ** GAMMA


def linear_to_srgb(rgb: np.ndarray) -> np.ndarray:
    """Linear light to sRGB values in [0, 1] (gamma 1 / 2.2), clipping overexposure."""
    return np.clip(rgb, 0.0, 1.0) ** (1.0 / GAMMA)


# --------------------------------------------------------------------------- the light


@dataclass(frozen=True)
class Light:
    """A directional light and an ambient term.

    direction_world: (3,) unit vector from the scene towards the light.
    intensity: diffuse (and specular) strength of the light, in multiples of the albedo.
    ambient: strength of the uniform ambient light, in multiples of the albedo.
    shadows: whether points hidden from the light get only the ambient term.
    """

    direction_world: np.ndarray
    intensity: float
    ambient: float
    shadows: bool

    def __post_init__(self) -> None:
        direction = np.asarray(self.direction_world, dtype=np.float64)
        if direction.shape != (3,):
            raise ValueError(f"direction_world: expected shape (3,), got {direction.shape}")
        if abs(np.linalg.norm(direction) - 1.0) > 1e-6:
            raise ValueError(f"direction_world: expected a unit vector, got norm {np.linalg.norm(direction):.6f}")
        object.__setattr__(self, "direction_world", direction)


def random_light(cfg: LightingConfig, rng: np.random.Generator) -> Light:
    """A light from a uniform azimuth, with elevation, intensity and ambient uniform in ``cfg``'s ranges."""
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    elevation = np.radians(rng.uniform(*cfg.elevation_deg_range))
    direction = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return Light(
        direction_world=direction,
        intensity=float(rng.uniform(*cfg.intensity_range)),
        ambient=float(rng.uniform(*cfg.ambient_range)),
        shadows=cfg.shadows,
    )


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Table:
    """A square table top of side ``size_m`` centred at the world origin, top at z = 0.

    texture: a key of :data:`shoepose.synth.textures.TEXTURES`; color_a, color_b: its two sRGB
    colours in [0, 1]; scale_m: its characteristic length (plank width, tile size) in metres;
    seed: fixes the pattern.
    """

    size_m: float
    texture: str
    color_a: tuple[float, float, float]
    color_b: tuple[float, float, float]
    scale_m: float
    seed: int

    def __post_init__(self) -> None:
        if self.texture not in TEXTURES:
            raise ValueError(f"texture: expected one of {', '.join(TEXTURES)}, got {self.texture!r}")
        if not (self.size_m > 0 and self.scale_m > 0):
            raise ValueError(f"Table: expected positive size_m and scale_m, got {self.size_m}, {self.scale_m}")

    def albedo_srgb(self, xy_world_m: np.ndarray) -> np.ndarray:
        """(N, 3) sRGB colours in [0, 1] of the table at world points ``xy_world_m`` (N, 2), metres."""
        return TEXTURES[self.texture](
            xy_world_m, np.array(self.color_a), np.array(self.color_b), self.scale_m, self.seed
        )


def _random_color(
    rng: np.random.Generator, hue: tuple[float, float], saturation: tuple[float, float], value: tuple[float, float]
):
    return colorsys.hsv_to_rgb(rng.uniform(*hue), rng.uniform(*saturation), rng.uniform(*value))


def _darker(color: tuple[float, float, float], factor: float) -> tuple[float, float, float]:
    return tuple(float(c) * factor for c in color)


def random_table(size_m: float, rng: np.random.Generator) -> Table:
    """A table of side ``size_m`` with a random texture kind, colours, scale and pattern seed."""
    texture = str(rng.choice(sorted(TEXTURES)))
    if texture == "wood":
        color_a = _random_color(rng, (0.05, 0.11), (0.45, 0.75), (0.45, 0.8))
        color_b, scale_m = _darker(color_a, rng.uniform(0.5, 0.75)), rng.uniform(0.08, 0.2)
    elif texture == "tiles":
        color_a = _random_color(rng, (0.0, 1.0), (0.0, 0.5), (0.5, 0.9))
        color_b, scale_m = _random_color(rng, (0.0, 1.0), (0.0, 0.5), (0.3, 0.8)), rng.uniform(0.05, 0.2)
    elif texture == "mottled":
        color_a = _random_color(rng, (0.0, 1.0), (0.1, 0.5), (0.4, 0.8))
        color_b, scale_m = _darker(color_a, rng.uniform(0.5, 0.8)), rng.uniform(0.02, 0.1)
    else:
        color_a = _random_color(rng, (0.0, 1.0), (0.0, 0.4), (0.3, 0.85))
        color_b, scale_m = _darker(color_a, 0.8), 0.3
    return Table(
        float(size_m),
        texture,
        tuple(map(float, color_a)),
        tuple(map(float, color_b)),
        float(scale_m),
        int(rng.integers(2**31)),
    )


# --------------------------------------------------------------------------- scene contents and output


@dataclass(frozen=True)
class PlacedObject:
    """An object instance in the scene: ``instance_id`` >= 1, its mesh and its pose ``T_world_object`` (4, 4)."""

    instance_id: int
    mesh: ObjectMesh
    T_world_object: np.ndarray

    def __post_init__(self) -> None:
        if self.instance_id < 1:
            raise ValueError(f"instance_id: expected an integer >= 1, got {self.instance_id}")
        object.__setattr__(self, "T_world_object", _check_transform("T_world_object", self.T_world_object))

    @cached_property
    def vertices_world_m(self) -> np.ndarray:
        """(V, 3) the mesh's vertices in the world frame, metres (computed on first use)."""
        return transform_points(self.T_world_object, self.mesh.vertices_m)


@dataclass
class RenderOutput:
    """One rendered view; H, W are the camera's height and width.

    rgb: (H, W, 3) uint8 sRGB.
    depth_m: (H, W) float32 exact z-depth in metres, 0 where no surface is hit.
    instance_id: (H, W) int32, -1 background, 0 table, k >= 1 object instance k.
    normals_camera: (H, W, 3) float32 unit surface normals in the camera frame, facing the camera
        (smooth, interpolated from vertex normals on objects); 0 where no surface is hit.
    object_coords_m: (H, W, 3) float32 object-frame coordinates in metres of the surface point seen
        where the pixel shows an object; NaN on the table and the background.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    instance_id: np.ndarray
    normals_camera: np.ndarray
    object_coords_m: np.ndarray


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals of a mesh with (V, 3) ``vertices``, (F, 3) ``triangles``."""
    p0, p1, p2 = (vertices[triangles[:, k]] for k in range(3))
    face_normals = np.cross(p1 - p0, p2 - p0)  # length = twice the area: area weighting for free
    normals = np.stack(
        [np.bincount(triangles.ravel(), np.repeat(face_normals[:, c], 3), minlength=len(vertices)) for c in range(3)],
        axis=1,
    )
    return _normalised(normals)


def _world_rays(camera: PinholeCamera, T_world_camera: np.ndarray) -> np.ndarray:
    """(H * W, 6) float32 rays (origin, direction) in the world, one per pixel; direction z = 1 in the camera."""
    directions_world = rotate_vectors(T_world_camera, camera_rays(camera).reshape(-1, 3))
    origins_world = np.broadcast_to(T_world_camera[:3, 3], directions_world.shape)
    return np.concatenate([origins_world, directions_world], axis=1).astype(np.float32)


def _stack(arrays: list[np.ndarray]) -> np.ndarray:
    """The (N, 3) arrays stacked along their first axis; (0, 3) for none."""
    return np.concatenate(arrays) if arrays else np.zeros((0, 3))


def _raycasting_scene(
    vertices_world: list[np.ndarray], triangles: list[np.ndarray]
) -> tuple[o3d.t.geometry.RaycastingScene, list[int]]:
    """A scene of the given meshes and the geometry id of each."""
    scene = o3d.t.geometry.RaycastingScene()
    ids = [
        scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
        for v, f in zip(vertices_world, triangles)
    ]
    return scene, ids


class MeshCasters:
    """Rays cast against one mesh at any pose, each mesh's scene built once in its object frame.

    A world ray mapped into the object frame (its origin by ``T_object_world``, its direction
    rotated) keeps its parameter t, so one bounding-volume hierarchy serves every pose of a mesh
    and every scene that shows it: building one costs far more than casting a view's rays. The
    :data:`MESH_CASTERS_KEPT` meshes cast last are kept: Open3D crashes with about a thousand
    ray-casting scenes alive.
    """

    def __init__(self) -> None:
        # by the mesh's id; the mesh itself is kept beside its scene, so that its id stays its own
        self._scenes: OrderedDict[int, tuple[ObjectMesh, o3d.t.geometry.RaycastingScene]] = OrderedDict()

    def __len__(self) -> int:
        """How many meshes' ray-casting scenes are kept."""
        return len(self._scenes)

    def t_hit(self, mesh: ObjectMesh, T_world_object: np.ndarray, rays_world: np.ndarray) -> np.ndarray:
        """(N,) float32 ray parameters of the first hits on ``mesh`` at ``T_world_object`` (4, 4) of
        (N, 6) world rays (origin, direction); inf where a ray misses."""
        if id(mesh) in self._scenes:
            self._scenes.move_to_end(id(mesh))
        else:
            self._scenes[id(mesh)] = (mesh, _raycasting_scene([mesh.vertices_m], [mesh.triangles])[0])
            if len(self._scenes) > MESH_CASTERS_KEPT:
                self._scenes.popitem(last=False)
        T_object_world = invert_transform(_check_transform("T_world_object", T_world_object))
        rays = np.concatenate(
            [transform_points(T_object_world, rays_world[:, :3]), rotate_vectors(T_object_world, rays_world[:, 3:])],
            axis=1,
        )
        return self._scenes[id(mesh)][1].cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()


# --------------------------------------------------------------------------- the renderer


class SceneRenderer:
    """Renders a fixed scene (objects on an optional table before a plain background) from any camera.

    objects: the placed objects, with distinct instance ids >= 1.
    table: the table top, or None for objects floating before the background.
    background_rgb: (3,) sRGB uint8 colour of pixels where nothing is hit.
    casters: the silhouettes' ray casting, shared with other scenes of the same meshes (default:
        this renderer's own).

    The scene is built once: every mesh in the world frame, and the objects' per-vertex world
    normals, linear-light albedo and object-frame positions for barycentric interpolation.
    """

    def __init__(
        self,
        objects: list[PlacedObject],
        table: Table | None,
        background_rgb: tuple[int, int, int],
        casters: MeshCasters | None = None,
    ) -> None:
        ids = [o.instance_id for o in objects]
        if len(set(ids)) != len(ids):
            raise ValueError(f"objects: expected distinct instance ids, got {ids}")
        if len(background_rgb) != 3:
            raise ValueError(f"background_rgb: expected 3 values, got {len(background_rgb)}")
        self._objects = {o.instance_id: o for o in objects}
        self._table = table
        self._background_rgb = np.asarray(background_rgb, dtype=np.uint8)

        # Every mesh of the scene in the world frame, and the instance id of each (0 for the table).
        instances, vertices_world, triangles = [], [], []
        if table is not None:
            half = table.size_m / 2
            instances.append(0)
            vertices_world.append(
                np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0], [-half, half, 0.0]])
            )
            triangles.append(np.array([[0, 1, 2], [0, 2, 3]]))  # counter-clockwise seen from above
        for placed in objects:
            instances.append(placed.instance_id)
            vertices_world.append(placed.vertices_world_m)
            triangles.append(placed.mesh.triangles)
        self._scene, geometry_ids = _raycasting_scene(vertices_world, triangles)

        # The objects' vertex attributes, stacked for barycentric interpolation (float32 is ample).
        meshes = [placed.mesh for placed in objects]
        vertex_offsets = np.cumsum([0] + [len(mesh.vertices_m) for mesh in meshes])
        triangle_offsets = np.cumsum([0] + [len(mesh.triangles) for mesh in meshes])
        self._triangles = _stack([mesh.triangles + offset for mesh, offset in zip(meshes, vertex_offsets)]).astype(
            np.int64
        )
        self._normals_world = _stack(
            [rotate_vectors(p.T_world_object, vertex_normals(p.mesh.vertices_m, p.mesh.triangles)) for p in objects]
        ).astype(np.float32)
        self._colors_linear = _stack([srgb_to_linear(mesh.vertex_colors) for mesh in meshes]).astype(np.float32)
        self._vertices_object = _stack([mesh.vertices_m for mesh in meshes]).astype(np.float32)
        # Lookups by geometry id: the instance id and, for objects, the offset of its triangles.
        self._instance_of_geometry = np.full(max(geometry_ids, default=-1) + 1, -1, dtype=np.int32)
        self._triangle_offset = np.zeros(len(self._instance_of_geometry), dtype=np.int64)
        self._instance_of_geometry[geometry_ids] = instances
        object_geometry_ids = geometry_ids[int(table is not None) :]
        self._triangle_offset[object_geometry_ids] = triangle_offsets[:-1]
        self._textured_meshes = {g: p.mesh for g, p in zip(object_geometry_ids, objects) if p.mesh.textured}
        self._casters = casters if casters is not None else MeshCasters()

    def render(
        self,
        camera: PinholeCamera,
        T_world_camera: np.ndarray,
        light: Light,
        rng: np.random.Generator,
        rgb_noise_std: float = 0.0,
    ) -> RenderOutput:
        """Render the view of ``camera`` at pose ``T_world_camera`` (4, 4) under ``light``.

        ``rgb_noise_std`` is the standard deviation of Gaussian noise added to the sRGB image, in
        8-bit levels, drawn from ``rng``. Depth is exact; see :mod:`shoepose.synth.sensor` for the
        depth sensor model.
        """
        T_world_camera = _check_transform("T_world_camera", T_world_camera)
        if rgb_noise_std < 0:
            raise ValueError(f"rgb_noise_std: expected a value >= 0, got {rgb_noise_std}")
        shape = (camera.height, camera.width)
        rays = _world_rays(camera, T_world_camera)
        hits = self._scene.cast_rays(o3d.core.Tensor(rays))
        t_hit = hits["t_hit"].numpy()
        hit = np.isfinite(t_hit)

        geometry = hits["geometry_ids"].numpy()[hit]
        instance = self._instance_of_geometry[geometry]
        on_object = instance > 0
        # Barycentric interpolation of the objects' vertex attributes at their hit points.
        object_geometry = geometry[on_object]
        local_triangle = hits["primitive_ids"].numpy()[hit][on_object].astype(np.int64)
        triangle = self._triangle_offset[object_geometry] + local_triangle
        corners = self._triangles[triangle]  # (K, 3) vertex indices
        uv = hits["primitive_uvs"].numpy()[hit][on_object]
        weights = np.column_stack([1.0 - uv.sum(axis=1), uv])  # (K, 3) weights of the corners

        def interpolate(vertex_values: np.ndarray) -> np.ndarray:
            return np.einsum("kc,kcd->kd", weights, vertex_values[corners])

        directions_world = rays[hit, 3:].astype(np.float64)
        points_world = T_world_camera[:3, 3] + t_hit[hit, None] * directions_world
        # Normals face the camera: smooth on objects, flat on the table; where the smooth normal turns
        # away (near silhouettes, or a surface seen from behind) the geometric one replaces it.
        geometric_normals = hits["primitive_normals"].numpy()[hit].astype(np.float64)
        geometric_normals *= -np.sign(np.sum(geometric_normals * directions_world, axis=1, keepdims=True))
        normals_world = geometric_normals.copy()
        normals_world[on_object] = _normalised(interpolate(self._normals_world))
        turned_away = np.sum(normals_world * directions_world, axis=1) >= 0
        normals_world[turned_away] = geometric_normals[turned_away]

        albedo = np.empty((len(instance), 3))
        object_albedo = interpolate(self._colors_linear)
        for geometry_id, mesh in self._textured_meshes.items():
            here = object_geometry == geometry_id
            if here.any():
                object_albedo[here] = srgb_to_linear(mesh.surface_colors(local_triangle[here], weights[here]))
        albedo[on_object] = object_albedo
        if self._table is not None:
            on_table = instance == 0
            albedo[on_table] = srgb_to_linear(self._table.albedo_srgb(points_world[on_table, :2]))
        object_coords = np.full((len(instance), 3), np.nan)
        object_coords[on_object] = interpolate(self._vertices_object)
        radiance = self._shade(points_world, directions_world, normals_world, geometric_normals, albedo, light)

        srgb = np.tile(self._background_rgb / 255.0, (rays.shape[0], 1))
        srgb[hit] = linear_to_srgb(radiance)
        rgb_levels = srgb * 255.0
        if rgb_noise_std > 0:
            rgb_levels += rng.normal(0.0, rgb_noise_std, rgb_levels.shape)

        def image(values_at_hits: np.ndarray, fill: float, dtype: type) -> np.ndarray:
            full = np.full((rays.shape[0],) + values_at_hits.shape[1:], fill, dtype=dtype)
            full[hit] = values_at_hits
            return full.reshape(shape + values_at_hits.shape[1:])

        return RenderOutput(
            rgb=np.clip(np.rint(rgb_levels), 0, 255).astype(np.uint8).reshape(shape + (3,)),
            depth_m=image(t_hit[hit], 0.0, np.float32),
            instance_id=image(instance, -1, np.int32),
            normals_camera=image(rotate_vectors(invert_transform(T_world_camera), normals_world), 0.0, np.float32),
            object_coords_m=image(object_coords, np.nan, np.float32),
        )

    def _shade(
        self,
        points_world: np.ndarray,
        directions_world: np.ndarray,
        normals_world: np.ndarray,
        geometric_normals_world: np.ndarray,
        albedo_linear: np.ndarray,
        light: Light,
    ) -> np.ndarray:
        """(M, 3) linear radiance of M hit points; all arguments (M, 3), normals unit, facing the camera."""
        to_light = light.direction_world
        n_dot_l = normals_world @ to_light
        lit = n_dot_l > 0
        if light.shadows:
            origins = points_world[lit] + SHADOW_OFFSET_M * geometric_normals_world[lit]
            shadow_rays = np.concatenate([origins, np.broadcast_to(to_light, origins.shape)], axis=1).astype(np.float32)
            lit[lit] = ~self._scene.test_occlusions(o3d.core.Tensor(shadow_rays)).numpy()
        to_eye = -_normalised(directions_world)
        half_vectors = _normalised(to_eye + to_light)
        specular = SPECULAR_WEIGHT * np.clip(np.sum(normals_world * half_vectors, axis=1), 0.0, 1.0) ** SHININESS
        direct = light.intensity * np.where(lit, n_dot_l, 0.0)
        return (
            albedo_linear * (light.ambient + direct)[:, None]
            + (light.intensity * np.where(lit, specular, 0.0))[:, None]
        )

    def silhouette(self, camera: PinholeCamera, T_world_camera: np.ndarray, instance_id: int) -> np.ndarray:
        """(H, W) bool: where object ``instance_id`` would be seen if nothing occluded it.

        Ray casts that object alone (:class:`MeshCasters`), through the pixels of the box that its
        projected vertices span (all of them when part of the object is behind the camera): a
        triangle in front of the camera projects inside its corners' hull.
        """
        T_world_camera = _check_transform("T_world_camera", T_world_camera)
        if instance_id not in self._objects:
            raise ValueError(f"instance_id: expected one of {sorted(self._objects)}, got {instance_id}")
        placed = self._objects[instance_id]
        silhouette = np.zeros((camera.height, camera.width), dtype=bool)
        T_camera_object = invert_transform(T_world_camera) @ placed.T_world_object
        uv, _ = project(camera, transform_points(T_camera_object, placed.mesh.vertices_m))
        u0, v0, u1, v1 = 0, 0, camera.width - 1, camera.height - 1
        if not np.isnan(uv).any():
            u0, v0 = np.maximum(np.floor(uv.min(axis=0)).astype(int), 0)
            u1, v1 = np.minimum(np.ceil(uv.max(axis=0)).astype(int), [camera.width - 1, camera.height - 1])
            if u0 > u1 or v0 > v1:
                return silhouette
        rays = _world_rays(camera, T_world_camera).reshape(camera.height, camera.width, 6)[v0 : v1 + 1, u0 : u1 + 1]
        t_hit = self._casters.t_hit(placed.mesh, placed.T_world_object, rays.reshape(-1, 6))
        silhouette[v0 : v1 + 1, u0 : u1 + 1] = np.isfinite(t_hit).reshape(rays.shape[:2])
        return silhouette
