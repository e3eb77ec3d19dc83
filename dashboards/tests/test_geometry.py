"""Unit tests of the dashboard's geometry (run by tests/tests/dashboard.rs, or
`python -m unittest discover -s dashboards/tests` in the venv)."""

import math
import struct
import unittest

import numpy as np

from openvln_dashboard import geometry


def prim(shape, kind="building", center=(1.0, 2.0, 3.0), half=(1.0, 2.0, 3.0), yaw=0.0,
         color=(150, 72, 56)):
    return {"shape": shape, "center": list(center), "half_extents": list(half), "roll": 0.0,
            "pitch": 0.0, "yaw": yaw, "color": list(color), "kind": kind}


def rotate(wxyz, v):
    """v rotated by the unit quaternion wxyz."""
    w, x, y, z = wxyz
    q = np.array([x, y, z])
    v = np.asarray(v, float)
    return v + 2 * np.cross(q, np.cross(q, v) + w * v)


class Meshes(unittest.TestCase):
    def test_unit_meshes_are_closed_and_within_the_unit_box(self):
        for shape, (v, f) in geometry.MESHES.items():
            self.assertLessEqual(np.abs(v).max(), 1.0 + 1e-6, shape)
            self.assertTrue((f < len(v)).all(), shape)
            # Closed: every edge is shared by exactly two triangles.
            edges = {}
            for a, b, c in f:
                for e in [(a, b), (b, c), (c, a)]:
                    key = tuple(sorted(e))
                    edges[key] = edges.get(key, 0) + 1
            self.assertTrue(all(n == 2 for n in edges.values()), shape)

    def test_faces_point_outwards(self):
        # Convex and centred on the origin: an outward face's normal points away from it.
        for shape, (v, f) in geometry.MESHES.items():
            for a, b, c in f:
                normal = np.cross(v[b] - v[a], v[c] - v[a])
                if np.linalg.norm(normal) < 1e-9:  # the cone's apex triangles
                    continue
                centre = (v[a] + v[b] + v[c]) / 3
                self.assertGreater(normal @ centre, 0, shape)


class Rotations(unittest.TestCase):
    def test_yaw_quaternion_turns_x_to_y(self):
        q = geometry.quaternion_rpy(0.0, 0.0, math.pi / 2)
        np.testing.assert_allclose(rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-12)

    def test_order_is_yaw_after_pitch_after_roll(self):
        roll, pitch, yaw = 0.3, -0.4, 1.1
        q = geometry.quaternion_rpy(roll, pitch, yaw)
        cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                                  math.sin(pitch), math.cos(yaw), math.sin(yaw))
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        v = np.array([0.2, -1.3, 0.7])
        np.testing.assert_allclose(rotate(q, v), rz @ ry @ rx @ v, atol=1e-12)


class Batches(unittest.TestCase):
    def test_one_batch_per_kind_and_shape_with_every_instance(self):
        g = {"scene": 1, "size": [100, 100], "primitives": [
            prim("cuboid"), prim("cuboid", center=(5, 5, 5)), prim("cylinder"),
            prim("cuboid", kind="road", color=(90, 90, 90)),
        ]}
        b = geometry.batches(g, offset=(10.0, 0.0, 0.0))
        self.assertEqual([(x.kind, x.shape, len(x.positions)) for x in b],
                         [("building", "cuboid", 2), ("building", "cylinder", 1), ("road", "cuboid", 1)])
        np.testing.assert_allclose(b[0].positions[1], [15, 5, 5])
        np.testing.assert_array_equal(b[2].colors[0], [90, 90, 90])
        np.testing.assert_allclose(b[0].scales[0], [1, 2, 3])

    def test_an_unknown_shape_is_named(self):
        with self.assertRaisesRegex(ValueError, "torus"):
            geometry.batches({"scene": 4, "primitives": [prim("torus")]})


class Images(unittest.TestCase):
    def test_depth_colours_near_bright_far_and_misses_dark(self):
        depth = struct.pack("<4f", 0.0, 50.0, 100.0, float("inf"))
        img = geometry.colormap_depth(depth, 2, 2)
        self.assertEqual(img.shape, (2, 2, 3))
        self.assertEqual(list(img[:, :, 0].ravel()), [255, 127, 0, 0])

    def test_value_colours_run_blue_to_red(self):
        c = geometry.value_colors([0.0, 1.0, 0.5])
        self.assertEqual(list(c[0]), [0, 60, 255])
        self.assertEqual(list(c[1]), [255, 60, 0])
        self.assertEqual(list(geometry.value_colors([2.0, 2.0])[0]), [127, 60, 127])


if __name__ == "__main__":
    unittest.main()
