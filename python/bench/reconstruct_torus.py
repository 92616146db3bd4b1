"""Python's octosurf.reconstruct against the command line's reconstruct, same cloud, same
depth, alternating runs: the issue's target is the Python call within 1.1 x the CLI's wall
time on the 1M-point torus at depth 10.

Usage (a release wheel installed in the running Python, the release binary built):
    python python/bench/reconstruct_torus.py --cli target/release/octosurf \
        [--points 1000000] [--depth 10] [--runs 5] [--work DIR]

The cloud is made once with `octosurf sample torus -n N` (exact normals). Every run is a
fresh process, the two sides alternating (CLI, Python, CLI, ...), so that both see the
machine's load alike and neither inherits the other's page cache state or heap:

- CLI: the process `octosurf --quiet reconstruct CLOUD -o cli.ply --depth D --stats S`
  (reading the cloud, the pipeline in a temporary job, writing the mesh): its wall time,
  and its user and system CPU time from `wait4`;
- Python: a process running this script with `--worker`, which reads the cloud into
  NumPy arrays with `octosurf.read` and then times `octosurf.reconstruct(points, normals,
  depth=D, stats=S)` alone (writing the cloud into its temporary job, the pipeline, the
  mesh back as arrays): the call's wall time and its user and system CPU time
  (`getrusage` before and after), and, reported beside it, `octosurf.write` of the mesh.

Both sides write the per-stage measurements of the library (`StageStats`: wall, CPU, peak
anonymous and resident memory, bytes read and written, resident-bound releases) to S, so
that a difference can be placed in a stage. Both use the default memory budget
(`memory::default_budget`: 512M, less on a small machine) and the default threads.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def stages_of(stats):
    """{stage name: StageStats dict} of a stats file (the CLI's `--stats` copy of
    stats.json, whose stages are under "reconstruct", or Python's `stats=`)."""
    entry = stats.get("reconstruct", stats)
    return {s["name"]: s for s in entry["stages"]}


def run_child(argv):
    """Runs argv to completion: (wall seconds, user seconds, system seconds, peak RSS KiB,
    minor faults, major faults)."""
    start = time.perf_counter()
    child = subprocess.Popen(argv)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{argv[0]} failed: status {status}")
    return {
        "wall": wall,
        "user": usage.ru_utime,
        "sys": usage.ru_stime,
        "maxrss_kib": usage.ru_maxrss,
        "minflt": usage.ru_minflt,
        "majflt": usage.ru_majflt,
    }


def worker(args):
    """One Python run: read the cloud, time `reconstruct` alone, then the write."""
    import octosurf

    data = octosurf.read(args.worker)
    points, normals = data["vertices"], data["normals"]
    before = resource.getrusage(resource.RUSAGE_SELF)
    start = time.perf_counter()
    vertices, faces = octosurf.reconstruct(points, normals, depth=args.depth, stats=args.stats)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_SELF)
    octosurf.write(Path(args.out), vertices, faces)
    with_write = time.perf_counter() - start
    result = {
        "wall": wall,
        "wall_with_write": with_write,
        "user": after.ru_utime - before.ru_utime,
        "sys": after.ru_stime - before.ru_stime,
        "minflt": after.ru_minflt - before.ru_minflt,
        "majflt": after.ru_majflt - before.ru_majflt,
        "faces": len(faces),
    }
    Path(args.result).write_text(json.dumps(result))
    return 0


def row(name, values, unit="s"):
    return f"{name}: " + ", ".join(f"{v:.2f}" for v in values) + f" {unit}"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cli", help="the release octosurf binary")
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--depth", type=int, default=10)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--work", help="folder for the cloud and meshes (default: temporary)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--stats", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args)
    if not args.cli:
        parser.error("--cli is required")

    work = Path(args.work or tempfile.mkdtemp(prefix="octosurf-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    cloud = work / f"torus{args.points}.ply"
    if not cloud.exists():
        subprocess.run(
            [args.cli, "sample", "torus", "-n", str(args.points), "-o", str(cloud)], check=True
        )
    print(f"cloud {cloud}; depth {args.depth}; {args.runs} alternating pairs", flush=True)

    pairs = []
    for run in range(args.runs):
        load = os.getloadavg()[0]
        cli_stats, py_stats = work / "cli-stats.json", work / "py-stats.json"
        cli = run_child(
            [args.cli, "--quiet", "reconstruct", str(cloud), "-o", str(work / "cli.ply"),
             "--depth", str(args.depth), "--stats", str(cli_stats)]
        )
        py_child = run_child(
            [sys.executable, __file__, "--worker", str(cloud), "--depth", str(args.depth),
             "--stats", str(py_stats), "--out", str(work / "python.ply"),
             "--result", str(work / "py-result.json")]
        )
        py = json.loads((work / "py-result.json").read_text())
        py["maxrss_kib"] = py_child["maxrss_kib"]
        pair = {
            "load": load,
            "load_after": os.getloadavg()[0],
            "cli": cli,
            "python": py,
            "cli_stages": stages_of(json.loads(cli_stats.read_text())),
            "python_stages": stages_of(json.loads(py_stats.read_text())),
        }
        pairs.append(pair)
        ratio = py["wall"] / cli["wall"]
        cpu_ratio = (py["user"] + py["sys"]) / (cli["user"] + cli["sys"])
        print(
            f"pair {run + 1} (load {load:.2f} -> {pair['load_after']:.2f}): "
            f"cli {cli['wall']:.2f} s wall, {cli['user']:.2f} user + {cli['sys']:.2f} sys, "
            f"peak {cli['maxrss_kib'] / 1024:.0f} MiB; "
            f"python {py['wall']:.2f} s wall (+ write {py['wall_with_write']:.2f}), "
            f"{py['user']:.2f} user + {py['sys']:.2f} sys, "
            f"peak {py['maxrss_kib'] / 1024:.0f} MiB; "
            f"ratio wall {ratio:.3f}, cpu {cpu_ratio:.3f}",
            flush=True,
        )
        for name, c in pair["cli_stages"].items():
            p = pair["python_stages"].get(name, {})
            print(
                f"    {name:8} cli {c['wall_seconds']:7.2f} s wall {c['cpu_seconds']:7.2f} s cpu "
                f"peak {c['peak_resident_bytes'] / 2**20:4.0f} MiB "
                f"(anon {c['peak_anonymous_bytes'] / 2**20:4.0f}) "
                f"releases {c.get('resident_releases', '?')} | "
                f"python {p.get('wall_seconds', 0):7.2f} s wall "
                f"{p.get('cpu_seconds', 0):7.2f} s cpu "
                f"peak {p.get('peak_resident_bytes', 0) / 2**20:4.0f} MiB "
                f"(anon {p.get('peak_anonymous_bytes', 0) / 2**20:4.0f}) "
                f"releases {p.get('resident_releases', '?')}",
                flush=True,
            )
    (work / "pairs.json").write_text(json.dumps(pairs, indent=1))

    walls = [p["python"]["wall"] / p["cli"]["wall"] for p in pairs]
    cpus = [
        (p["python"]["user"] + p["python"]["sys"]) / (p["cli"]["user"] + p["cli"]["sys"])
        for p in pairs
    ]
    faces = {p["python"]["faces"] for p in pairs}
    print(f"python faces: {sorted(faces)}")
    print(row("wall ratios python / cli", walls, ""))
    print(row("cpu ratios python / cli", cpus, ""))
    print(
        f"median wall: cli {statistics.median(p['cli']['wall'] for p in pairs):.2f} s, "
        f"python {statistics.median(p['python']['wall'] for p in pairs):.2f} s; "
        f"median ratio of pairs: wall {statistics.median(walls):.3f}, "
        f"cpu {statistics.median(cpus):.3f}; target <= 1.1"
    )
    print(f"pairs written to {work / 'pairs.json'}")
    return 0 if statistics.median(walls) <= 1.1 else 1


if __name__ == "__main__":
    sys.exit(main())
