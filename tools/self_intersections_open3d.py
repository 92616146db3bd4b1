#!/usr/bin/env python3
"""Independent self-intersection check of a mesh: Open3D's get_self_intersecting_triangles,
then every pair it reports re-tested with exact rational arithmetic (Python's Fraction: each
float converts exactly), so a near miss is not mistaken for a crossing.

    tools/self_intersections_open3d.py MESH.ply [MESH2.ply ...]

Runs inside its own virtual environment ($OCTOSURF_OPEN3D_VENV, default under the system temp
dir; made on first use, with
open3d==0.20.0; its wheel needs Debian's libusb-1.0-0, installed with apt-get when missing).
Prints, per mesh: triangles, pairs Open3D reports, and how many of those truly intersect.
Compare with `octosurf check MESH --self-intersections` (exact predicates over all pairs).
"""
import os
import subprocess
import sys
import tempfile

VENV = os.environ.get("OCTOSURF_OPEN3D_VENV", os.path.join(tempfile.gettempdir(), "octosurf-open3d-venv"))


def ensure_venv():
    python = os.path.join(VENV, "bin", "python")
    if not os.path.exists(python):
        subprocess.run([sys.executable, "-m", "venv", VENV], check=True)
        subprocess.run([python, "-m", "pip", "install", "-q", "open3d==0.20.0"], check=True)
    if subprocess.run(["dpkg", "-s", "libusb-1.0-0"], capture_output=True).returncode != 0:
        subprocess.run(["apt-get", "install", "-y", "-q", "libusb-1.0-0"], check=False)
    return python


def exact_check(meshes):
    from fractions import Fraction as F

    import numpy as np
    import open3d as o3d

    def sub(a, b):
        return tuple(x - y for x, y in zip(a, b))

    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    def orient(a, b, c, d):
        n = cross(sub(b, a), sub(c, a))
        e = sub(d, a)
        return (n[0] * e[0] + n[1] * e[1] + n[2] * e[2] > 0) - (n[0] * e[0] + n[1] * e[1] + n[2] * e[2] < 0)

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
    if os.environ.get("OCTOSURF_IN_VENV") != "1":
        python = ensure_venv()
        env = dict(os.environ, OCTOSURF_IN_VENV="1")
        sys.exit(subprocess.run([python, __file__, *sys.argv[1:]], env=env).returncode)
    exact_check(sys.argv[1:])
