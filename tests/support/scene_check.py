"""Loads the scene `planner plan --export DIR` wrote with PyPI's trimesh and numpy only (no
softjig code) and measures it: the part mesh's own volume and COM, the surface mesh against its
grid, and the plan's contacts against the part placed at its SPP and against the surface.
Prints JSON on stdout. Usage: scene_check.py DIR"""
import json
import sys

import numpy as np
import trimesh


def pose(p):
    t = trimesh.transformations.quaternion_matrix(p["quat_wxyz"])  # (w, x, y, z)
    t[:3, 3] = p["position_m"]
    return t


def main(d):
    scene = json.load(open(f"{d}/scene.json"))
    grid = json.load(open(f"{d}/surface.json"))
    part = trimesh.load(f"{d}/{scene['part_mesh']}", force="mesh")
    surface = trimesh.load(f"{d}/{scene['surface_mesh']}", force="mesh", process=False)
    z = np.array(grid["z_m"])
    half, step, n = grid["half_m"], grid["step_m"], grid["n"]

    def height(x, y):
        fx = np.clip((x + half) / step, 0, n - 1)
        fy = np.clip((y + half) / step, 0, n - 1)
        j = np.minimum(fx.astype(int), n - 2)
        i = np.minimum(fy.astype(int), n - 2)
        u, v = fx - j, fy - i
        return (1 - v) * ((1 - u) * z[i, j] + u * z[i, j + 1]) + v * (
            (1 - u) * z[i + 1, j] + u * z[i + 1, j + 1])

    placed = part.copy()
    placed.apply_transform(pose(scene["spp"]))
    tri = placed.triangles
    contacts = np.array([c["point_m"] for c in scene["contacts"]]).reshape(-1, 3)
    to_part = [
        float(np.min(np.linalg.norm(
            trimesh.triangles.closest_point(tri, np.tile(c, (len(tri), 1))) - c, axis=1)))
        for c in contacts
    ]
    sv = surface.vertices
    clearance = placed.vertices[:, 2] - height(placed.vertices[:, 0], placed.vertices[:, 1])
    print(json.dumps({
        "part_watertight": bool(part.is_watertight),
        "part_volume_m3": float(part.volume),
        "part_com_m": part.center_mass.tolist(),
        "surface_triangles": int(len(surface.faces)),
        "surface_z_error_m": float(np.max(np.abs(sv[:, 2] - height(sv[:, 0], sv[:, 1])))),
        "contacts": int(len(contacts)),
        "contact_to_part_m": max(to_part, default=None),
        "contact_to_surface_m": float(np.max(np.abs(
            contacts[:, 2] - height(contacts[:, 0], contacts[:, 1])))) if len(contacts) else None,
        "min_clearance_m": float(clearance.min()),
        "ddp_above_spp_m": scene["ddp"]["position_m"][2] - scene["spp"]["position_m"][2],
    }))


if __name__ == "__main__":
    main(sys.argv[1])
