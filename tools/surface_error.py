#!/usr/bin/env python3
"""Distance of a binary-PLY mesh's vertices and face centroids to an analytic surface.

Usage: tools/surface_error.py MESH.ply torus|sphere [SCALE]

The shapes are `octosurf sample`'s: a torus around z of major radius SCALE and minor
0.3 SCALE, or a sphere of radius SCALE. Distances are printed as fractions of the shape's
bounding-box diagonal (mean |d|, signed mean, 99th percentile and max). Pure Python (no
numpy), so it runs anywhere; about a second per 100k vertices.
"""

import math
import struct
import sys

TYPES = {
    "char": "b", "int8": "b", "uchar": "B", "uint8": "B",
    "short": "h", "int16": "h", "ushort": "H", "uint16": "H",
    "int": "i", "int32": "i", "uint": "I", "uint32": "I",
    "float": "f", "float32": "f", "double": "d", "float64": "d",
}


def read_ply(path):
    with open(path, "rb") as f:
        elements = []
        while True:
            line = f.readline().decode("ascii").strip()
            words = line.split()
            if not words:
                continue
            if words[0] == "format" and words[1] != "binary_little_endian":
                sys.exit(f"{path}: only binary little-endian PLY is read")
            if words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property":
                elements[-1][2].append(words[1:])
            elif words[0] == "end_header":
                break
        body = f.read()
    at = 0
    vertices, faces = [], []
    for name, count, props in elements:
        if name == "vertex":
            fmt = "<" + "".join(TYPES[p[0]] for p in props)
            names = [p[-1] for p in props]
            xi, yi, zi = names.index("x"), names.index("y"), names.index("z")
            size = struct.calcsize(fmt)
            for row in struct.iter_unpack(fmt, body[at:at + size * count]):
                vertices.append((row[xi], row[yi], row[zi]))
            at += size * count
        elif name == "face":
            (_, count_type, index_type, _) = props[0]
            cfmt, ifmt = "<" + TYPES[count_type], TYPES[index_type]
            csize, isize = struct.calcsize(cfmt), struct.calcsize("<" + ifmt)
            for _ in range(count):
                (n,) = struct.unpack_from(cfmt, body, at)
                at += csize
                faces.append(struct.unpack_from("<" + ifmt * n, body, at))
                at += isize * n
        else:
            sys.exit(f"{path}: unexpected element {name}")
    return vertices, faces


def main():
    path, shape = sys.argv[1], sys.argv[2]
    s = float(sys.argv[3]) if len(sys.argv) > 3 else 1.0
    if shape == "sphere":
        def dist(p):
            return math.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2) - s
        diag = 2 * s * math.sqrt(3)
    elif shape == "torus":
        big, small = s, 0.3 * s

        def dist(p):
            q = math.hypot(p[0], p[1]) - big
            return math.hypot(q, p[2]) - small
        diag = math.sqrt(2 * (2 * (big + small)) ** 2 + (2 * small) ** 2)
    else:
        sys.exit(f"unknown shape {shape}")
    vertices, faces = read_ply(path)
    for label, points in (
        ("vertices", vertices),
        ("centroids", [tuple(sum(vertices[i][a] for i in f) / len(f) for a in range(3)) for f in faces]),
    ):
        d = sorted(dist(p) / diag for p in points)
        a = sorted(abs(x) for x in d)
        n = len(d)
        if n == 0:
            continue
        print(
            f"{label}: n={n} mean|d|={sum(a) / n:.4e} signed={sum(d) / n:.3e} "
            f"p99={a[int(0.99 * (n - 1))]:.3e} max={a[-1]:.3e}"
        )


if __name__ == "__main__":
    main()
