#!/usr/bin/env python3
"""Independent self-intersection check of a mesh: Open3D's get_self_intersecting_triangles,
then every pair it reports re-tested with exact rational arithmetic (Python's Fraction: each
float converts exactly), so a near miss is not mistaken for a crossing.

    tools/self_intersections_open3d.py MESH.ply [MESH2.ply ...]

Runs inside the tools' shared virtual environment (`octobench`: numpy, and Open3D 0.20.0
with Debian's libusb-1.0-0, installed on first use).
Prints, per mesh: triangles, pairs Open3D reports, and how many of those truly intersect.
Compare with `octosurf check MESH --self-intersections` (exact predicates over all pairs).
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import octobench as ob  # noqa: E402


def exact_check(meshes):
    from fractions import Fraction as F

    import numpy as np

    o3d = ob.open3d_or_none()
    if o3d is None:
        sys.exit("Open3D is not available")

    def sub(a, b):
        return tuple(x - y for x, y in zip(a, b))

    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    def orient(a, b, c, d):
        n = cross(sub(b, a), sub(c, a))
        e = sub(d, a)
        v = n[0] * e[0] + n[1] * e[1] + n[2] * e[2]
        return (v > 0) - (v < 0)

    def seg_tri(p, q, t):
        if orient(*t, p) == orient(*t, q):
            return False
        s = [orient(p, q, t[0], t[1]), orient(p, q, t[1], t[2]), orient(p, q, t[2], t[0])]
        return all(x >= 0 for x in s) or all(x <= 0 for x in s)

    for path in meshes:
        mesh = o3d.io.read_triangle_mesh(path)
        v = np.asarray(mesh.vertices)
        t = np.asarray(mesh.triangles)
        pairs = np.asarray(mesh.get_self_intersecting_triangles())
        true_pairs = 0
        undecided = 0
        for a, b in pairs:
            if set(t[a]) & set(t[b]):
                undecided += 1  # neighbours: left to `octosurf check`
                continue
            ta = [tuple(F(float(x)) for x in v[i]) for i in t[a]]
            tb = [tuple(F(float(x)) for x in v[i]) for i in t[b]]
            if all(orient(*ta, p) == 0 for p in tb):
                true_pairs += 1  # coplanar: count as a hit (conservative)
                continue
            if any(seg_tri(tb[k], tb[(k + 1) % 3], ta) for k in range(3)) or any(
                seg_tri(ta[k], ta[(k + 1) % 3], tb) for k in range(3)
            ):
                true_pairs += 1
        print(
            f"{path}: {len(t)} triangles; Open3D reports {len(pairs)} pairs; "
            f"{true_pairs} intersect exactly, {len(pairs) - true_pairs - undecided} are near misses, "
            f"{undecided} share a vertex"
        )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    ob.ensure_venv(["numpy"])
    exact_check(sys.argv[1:])
