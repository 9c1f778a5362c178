"""Frames rendered per second: ray casting, shading, shadows and the depth sensor model.

Scenes: one shoe (as render_single) and seven dropped shoes (the most render_clutter draws), each
at 640x480 (the paper profile) and 320x240 (the demo profile), with the demo shoes (2.5 mm voxels).
Run: ``.venv/bin/python benchmarks/bench_render.py`` (or ``make bench``).
"""

from __future__ import annotations

import time

import numpy as np
from common import write_result

from shoepose.config import compose
from shoepose.geometry.transforms import look_at
from shoepose.synth.renderer import MeshCasters, PlacedObject, SceneRenderer, random_light, random_table
from shoepose.synth.scenes import camera_of, place_clutter
from shoepose.synth.sensor import apply_depth_sensor
from shoepose.synth.shoes import generate_shoe

FRAMES = 10


def frames_per_second(renderer: SceneRenderer, render, camera, rng: np.random.Generator) -> float:
    poses = [
        look_at([0.5 * np.cos(a), 0.5 * np.sin(a), 0.45], [0.0, 0.0, 0.05]) for a in np.linspace(0, 2 * np.pi, FRAMES)
    ]
    renderer.render(camera, poses[0], random_light(render.lighting, rng), rng)  # warm-up
    start = time.perf_counter()
    for T_world_camera in poses:
        out = renderer.render(camera, T_world_camera, random_light(render.lighting, rng), rng, render.rgb_noise_std)
        apply_depth_sensor(out.depth_m, out.normals_camera, camera, render.sensor, rng)
    return FRAMES / (time.perf_counter() - start)


def main() -> None:
    rng = np.random.default_rng(0)
    demo = compose(["profile=demo"])
    meshes = {i: generate_shoe(i, demo.objects.procedural) for i in range(1, 8)}
    clutter = place_clutter(meshes, list(meshes), rng, demo.render_clutter, MeshCasters())
    single = [PlacedObject(1, meshes[1], clutter[0].T_world_object)]
    rows = []
    for profile in ("paper", "demo"):
        render = compose([f"profile={profile}"]).render
        camera = camera_of(render)
        for name, objects in (("1 shoe", single), ("7 shoes", clutter)):
            renderer = SceneRenderer(objects, random_table(render.table_size_m, rng), tuple(render.background_rgb))
            fps = frames_per_second(renderer, render, camera, rng)
            rows.append({"size": f"{camera.width}x{camera.height}", "scene": name, "frames_per_second": round(fps, 2)})
            print(f"{camera.width}x{camera.height} {name}: {fps:.1f} frames/s")
    triangles = int(np.mean([len(m.triangles) for m in meshes.values()]))
    print("wrote", write_result("render", {"triangles_per_shoe": triangles, "frames": FRAMES, "rows": rows}))


if __name__ == "__main__":
    main()
