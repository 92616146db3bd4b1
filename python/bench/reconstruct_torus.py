"""Python's octosurf.reconstruct against the command line's reconstruct, same cloud, same
depth, alternating runs: the issue's target is the Python call within 1.1 x the CLI's wall
time on the 1M-point torus at depth 10.

Usage (a release wheel installed in the running Python, the release binary built):
    python python/bench/reconstruct_torus.py --cli target/release/octosurf \
        [--points 1000000] [--depth 10] [--runs 3] [--work DIR]

The cloud is made once with `octosurf sample torus -n N` (exact normals). The CLI's time is
the process's wall time for `octosurf reconstruct CLOUD -o mesh.ply --depth D` (reading the
cloud, the pipeline in a temporary job, writing the mesh); Python's is the wall time of
`octosurf.reconstruct(points, normals, depth=D)` on arrays read beforehand (writing the
cloud into its temporary job, the pipeline, the mesh back as arrays), and, reported beside
it, the same call followed by `octosurf.write` of the mesh. Both use the default memory
budget (`memory::default_budget`: 512M, less on a small machine).
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import octosurf


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cli", required=True, help="the release octosurf binary")
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--depth", type=int, default=10)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--work", help="folder for the cloud and meshes (default: temporary)")
    args = parser.parse_args()

    work = Path(args.work or tempfile.mkdtemp(prefix="octosurf-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    cloud = work / f"torus{args.points}.ply"
    if not cloud.exists():
        subprocess.run(
            [args.cli, "sample", "torus", "-n", str(args.points), "-o", str(cloud)], check=True
        )
    data = octosurf.read(cloud)
    points, normals = data["vertices"], data["normals"]
    print(f"cloud {cloud}: {len(points)} points; depth {args.depth}; {args.runs} runs each")

    cli_seconds, py_seconds, py_write_seconds = [], [], []
    cli_faces = py_faces = None
    for run in range(args.runs):
        out = work / "cli.ply"
        start = time.perf_counter()
        subprocess.run(
            [args.cli, "--quiet", "reconstruct", str(cloud), "-o", str(out),
             "--depth", str(args.depth)],
            check=True,
        )
        cli_seconds.append(time.perf_counter() - start)
        cli_faces = octosurf.check(out)["faces"]

        start = time.perf_counter()
        vertices, faces = octosurf.reconstruct(points, normals, depth=args.depth)
        py_seconds.append(time.perf_counter() - start)
        octosurf.write(work / "python.ply", vertices, faces)
        py_write_seconds.append(time.perf_counter() - start)
        py_faces = len(faces)
        print(
            f"run {run + 1}: cli {cli_seconds[-1]:.2f} s, python {py_seconds[-1]:.2f} s "
            f"(+ write {py_write_seconds[-1]:.2f} s)",
            flush=True,
        )

    cli, py, py_write = (statistics.median(s) for s in (cli_seconds, py_seconds, py_write_seconds))
    print(f"faces: cli {cli_faces}, python {py_faces}")
    print(f"median wall: cli {cli:.2f} s, python {py:.2f} s, python + write {py_write:.2f} s")
    print(f"ratio python / cli: {py / cli:.3f} (with write {py_write / cli:.3f}); target <= 1.1")
    return 0 if py <= 1.1 * cli else 1


if __name__ == "__main__":
    sys.exit(main())
