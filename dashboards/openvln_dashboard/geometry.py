"""Scene geometry as batched meshes: one unit mesh per primitive shape, instanced for every
primitive of one kind, so a city of thousands of boxes is a handful of scene nodes."""

from dataclasses import dataclass

import numpy as np

SEGMENTS = 16


def unit_cube():
    """A cube spanning [-1, 1]^3 (scaled by a primitive's half extents)."""
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float32)
    # Vertex index = 4x + 2y + z with x, y, z in {0, 1}; faces wound outwards.
    f = np.array(
        [
            [0, 1, 3], [0, 3, 2],  # -x
            [4, 6, 7], [4, 7, 5],  # +x
            [0, 4, 5], [0, 5, 1],  # -y
            [2, 3, 7], [2, 7, 6],  # +y
            [0, 2, 6], [0, 6, 4],  # -z
            [1, 5, 7], [1, 7, 3],  # +z
        ],
        np.uint32,
    )
    return v, f


def unit_cylinder(top_radius=1.0):
    """A cylinder (a cone with top_radius 0) of radius 1 on the z axis from z=-1 to z=1."""
    a = np.linspace(0, 2 * np.pi, SEGMENTS, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    bottom = np.column_stack([ring, -np.ones(SEGMENTS)])
    top = np.column_stack([ring * top_radius, np.ones(SEGMENTS)])
    v = np.vstack([bottom, top, [[0, 0, -1], [0, 0, 1]]]).astype(np.float32)
    cb, ct = 2 * SEGMENTS, 2 * SEGMENTS + 1
    faces = []
    for i in range(SEGMENTS):
        j = (i + 1) % SEGMENTS
        faces += [[i, j, SEGMENTS + j], [i, SEGMENTS + j, SEGMENTS + i]]
        faces += [[cb, j, i], [ct, SEGMENTS + i, SEGMENTS + j]]
    return v, np.array(faces, np.uint32)


def unit_sphere():
    """A UV sphere of radius 1: a vertex at each pole, rings between."""
    rings = SEGMENTS // 2
    v = [[0.0, 0.0, 1.0]]
    for r in range(1, rings):
        phi = np.pi * r / rings
        for k in range(SEGMENTS):
            theta = 2 * np.pi * k / SEGMENTS
            v.append([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)])
    v.append([0.0, 0.0, -1.0])
    ring = lambda r, k: 1 + (r - 1) * SEGMENTS + k % SEGMENTS  # noqa: E731
    bottom = len(v) - 1
    faces = []
    for k in range(SEGMENTS):
        faces.append([0, ring(1, k), ring(1, k + 1)])
        faces.append([bottom, ring(rings - 1, k + 1), ring(rings - 1, k)])
        for r in range(1, rings - 1):
            a, b = ring(r, k), ring(r, k + 1)
            c, d = ring(r + 1, k), ring(r + 1, k + 1)
            faces += [[a, c, b], [b, c, d]]
    return np.array(v, np.float32), np.array(faces, np.uint32)


MESHES = {
    "cuboid": unit_cube(),
    "cylinder": unit_cylinder(),
    "cone": unit_cylinder(top_radius=0.0),
    "ball": unit_sphere(),
}


def quaternion_rpy(roll, pitch, yaw):
    """wxyz of Rz(yaw) * Ry(pitch) * Rx(roll) (the contract's convention), for arrays."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


@dataclass
class Batch:
    """Every primitive of one (kind, shape): a unit mesh and one instance per primitive."""

    kind: str
    shape: str
    vertices: np.ndarray
    faces: np.ndarray
    positions: np.ndarray  # (N, 3) float32, world frame
    wxyzs: np.ndarray  # (N, 4) float32
    scales: np.ndarray  # (N, 3) float32: half extents
    colors: np.ndarray  # (N, 3) uint8, sRGB as the cameras see them


def batches(geometry, offset=(0.0, 0.0, 0.0)):
    """The batched meshes of a SceneGeometry (a dict as the JSON reply decodes), shifted by
    `offset`; in a stable order (kind, shape)."""
    groups = {}
    for p in geometry["primitives"]:
        groups.setdefault((p["kind"], p["shape"]), []).append(p)
    out = []
    for (kind, shape), prims in sorted(groups.items()):
        if shape not in MESHES:
            raise ValueError(f"scene {geometry.get('scene')}: unknown primitive shape {shape!r}")
        v, f = MESHES[shape]
        centers = np.array([p["center"] for p in prims], np.float64) + np.asarray(offset)
        half = np.array([p["half_extents"] for p in prims], np.float32)
        rot = quaternion_rpy(
            np.array([p["roll"] for p in prims]),
            np.array([p["pitch"] for p in prims]),
            np.array([p["yaw"] for p in prims]),
        )
        out.append(
            Batch(
                kind=kind,
                shape=shape,
                vertices=v,
                faces=f,
                positions=centers.astype(np.float32),
                wxyzs=rot.astype(np.float32),
                scales=half,
                colors=np.array([p["color"] for p in prims], np.uint8),
            )
        )
    return out


def value_colors(values):
    """Blue (lowest V) to red (highest) for candidate waypoints; all one colour when equal."""
    v = np.asarray(values, float)
    span = v.max() - v.min() if len(v) else 0.0
    t = (v - v.min()) / span if span > 0 else np.full(len(v), 0.5)
    return np.stack([255 * t, 60 * np.ones_like(t), 255 * (1 - t)], axis=1).astype(np.uint8)


def colormap_depth(depth, width, height, far=100.0):
    """A float32 depth buffer (metres, little-endian bytes) as an RGB image: near bright,
    far dark, misses (infinite or beyond `far`) black."""
    d = np.frombuffer(depth, "<f4").reshape(height, width)
    t = np.clip(1.0 - np.nan_to_num(d, nan=far, posinf=far) / far, 0.0, 1.0)
    g = (255 * t).astype(np.uint8)
    return np.stack([g, g, g], axis=-1)


def rgb_image(rgb, width, height):
    return np.frombuffer(rgb, np.uint8).reshape(height, width, 3)
