#!/usr/bin/env python3
"""The slab solve's agreement (issue 25): the mesh from N slab tasks (`octosurf solve --task K
--tasks N`, then `octosurf solve` to assemble) against the one-process mesh, on the same
ingested store, by the mean distance to the true surface.

Owns: running both solves on copies of one job (the plain solve and the slab tasks
alternating per repetition, so a change in machine load hits both), extracting both meshes,
their distance to the truth (mean |d| over the vertices and over 200k area-uniform samples
of the mesh, over the truth's bounding-box diagonal: `octobench.surface_error`), their
watertightness (`octosurf check --json`), and each slab task's wall time, CPU time and peak
memory (the first task also makes the tasks' shared `coarse.bin`, with the whole set-up).

Truths: `--shape torus|sphere|...` samples `--points` of the analytic shape (exact signed
distance); `--input CLOUD --truth MESH` uses an existing cloud and the distance to a mesh
(Open3D, installed into the benchmarks' venv).

    tools/slab_agreement.py --shape torus --points 1M --depth 9 --tasks 4
    tools/slab_agreement.py --input ../shared/data/scans/bunny_oriented.ply \\
        --truth ../shared/data/meshes/bunny.off --depth 9 --tasks 4
    tools/slab_agreement.py --shape torus --points 1M --depth 9 --halo 2,4,8,16 --reps 1
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import octobench as ob  # noqa: E402

AREA_SAMPLES = 200_000


def run(binary, args, what):
    done = ob.run_measured([binary, "--quiet"] + args)
    if done["rc"] != 0:
        sys.exit(f"{what} failed (rc {done['rc']}): {' '.join(args)}")
    return done


def watertight(binary, mesh):
    done = subprocess.run([binary, "--quiet", "check", "--json", mesh], capture_output=True,
                          text=True)
    report = json.loads(done.stdout)
    closed = report.get("watertight") and report.get("nonmanifold_vertices", 1) == 0
    return ("yes" if closed else "no") + f", genus {report.get('genus')}"


def errors(binary, mesh, distance, diagonal):
    mean, worst = ob.surface_error(mesh, distance, diagonal)
    spread = mesh + ".area.ply"
    run(binary, ["sample", "--mesh", mesh, "-n", str(AREA_SAMPLES), "-o", spread], "sampling")
    by_area = ob.surface_error(spread, distance, diagonal)[0]
    os.remove(spread)
    return mean, worst, by_area


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shape", default="torus")
    p.add_argument("--points", default="1M")
    p.add_argument("--input", help="an existing cloud instead of --shape")
    p.add_argument("--truth", help="with --input: the true surface as a mesh file")
    p.add_argument("--depth", type=int, default=9)
    p.add_argument("--tasks", type=int, default=4)
    p.add_argument("--halo", default="8", help="halos to try, comma-separated")
    p.add_argument("--reps", type=int, default=1)
    p.add_argument("--memory", default="4G")
    p.add_argument("--binary")
    p.add_argument("--results", help="write benches/results/<date>-RESULTS.md")
    args = p.parse_args()
    ob.ensure_venv(["numpy"] + (["open3d==0.20.0"] if args.truth else []))
    binary = ob.find_octosurf(args.binary)
    machine = ob.machine_description()
    work = tempfile.mkdtemp(prefix="slab-agreement-")
    try:
        if args.input:
            cloud = os.path.abspath(args.input)
            field = ob.MeshDistance(os.path.abspath(args.truth))
            distance, diagonal, label = field, field.diagonal, os.path.basename(cloud)
        else:
            cloud = os.path.join(work, "cloud.ply")
            n = ob.parse_count(args.points)
            run(binary, ["sample", args.shape, "-n", str(n), "-o", cloud], "sampling")
            distance = lambda q: ob.shape_sdf(args.shape, 1.0, q)  # noqa: E731
            diagonal, label = ob.shape_diagonal(args.shape, 1.0), f"{args.shape} {args.points}"
        base = os.path.join(work, "base")
        run(binary, ["ingest", cloud, "--job", base, "-d", str(args.depth),
                     "--memory", args.memory], "ingest")
        rows = []
        for rep in range(args.reps):
            plain = os.path.join(work, "plain")
            shutil.rmtree(plain, ignore_errors=True)
            shutil.copytree(base, plain)
            solve = run(binary, ["solve", "--job", plain, "--memory", args.memory], "solve")
            mesh = os.path.join(work, "plain.ply")
            run(binary, ["extract", "--job", plain, "-o", mesh, "--memory", args.memory],
                "extract")
            reference = errors(binary, mesh, distance, diagonal)
            rows.append([label, args.depth, 1, "-", ob.fmt(solve["wall"], 3),
                         ob.fmt(solve["cpu"], 3),
                         f"{ob.mib(solve['max_rss_kib']):.0f}",
                         f"{ob.mib(solve['peak_anon_kib']):.0f}", ob.fmt(reference[0]), ob.fmt(reference[2]),
                         ob.fmt(reference[1]), "1", watertight(binary, mesh)])
            for halo in args.halo.split(","):
                slabs = os.path.join(work, f"slabs-{halo}")
                shutil.rmtree(slabs, ignore_errors=True)
                shutil.copytree(base, slabs)
                tasks = [run(binary, ["solve", "--job", slabs, "--task", str(k), "--tasks",
                                      str(args.tasks), "--slab-halo", halo,
                                      "--memory", args.memory], f"slab task {k}")
                         for k in range(args.tasks)]
                finish = run(binary, ["solve", "--job", slabs, "--memory", args.memory],
                             "finish")
                mesh = os.path.join(work, f"slabs-{halo}.ply")
                run(binary, ["extract", "--job", slabs, "-o", mesh, "--memory", args.memory],
                    "extract")
                got = errors(binary, mesh, distance, diagonal)
                times = "/".join(ob.fmt(t["wall"], 3) for t in tasks)
                cpus = "/".join(ob.fmt(t["cpu"], 3) for t in tasks)
                peaks = "/".join(f"{ob.mib(t['max_rss_kib']):.0f}" for t in tasks)
                rows.append([label, args.depth, args.tasks, halo,
                             f"{times} + {ob.fmt(finish['wall'], 3)}",
                             f"{cpus} + {ob.fmt(finish['cpu'], 3)}",
                             f"{peaks} + {ob.mib(finish['max_rss_kib']):.0f}",
                             "/".join(f"{ob.mib(t['peak_anon_kib']):.0f}" for t in tasks)
                             + f" + {ob.mib(finish['peak_anon_kib']):.0f}",
                             ob.fmt(got[0]), ob.fmt(got[2]), ob.fmt(got[1]),
                             f"{got[0] / reference[0]:.4f} / {got[2] / reference[2]:.4f}",
                             watertight(binary, mesh)])
                ob.log(f"rep {rep} halo {halo}: vertex mean {got[0]:.4e} vs {reference[0]:.4e}"
                       f" ({got[0] / reference[0]:.4f}), by area {got[2]:.4e} vs "
                       f"{reference[2]:.4e} ({got[2] / reference[2]:.4f})")
        header = ["input", "depth", "tasks", "halo", "solve wall s (tasks + finish)",
                  "solve CPU s (tasks + finish)", "peak RSS MiB (tasks + finish)",
                  "peak anonymous MiB (tasks + finish)",
                  "mean |d| vertices", "mean |d| by area", "max |d|",
                  "ratio (vertices / area)", "watertight"]
        table = ob.markdown_table(header, rows)
        print(table)
        if args.results:
            path = ob.write_results(args.results, ob.command_line(), table, machine)
            ob.log(f"wrote {path}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
