"""Shared helpers of octosurf's measuring tools (`tools/scale`, `tools/compare`, `tools/ooc_proof`).

Owns: finding the octosurf binary, the private virtual environment (numpy, and Open3D when a
tool needs it), running one command while measuring wall time, CPU time (user + system, from
`wait4`), peak resident memory (`ru_maxrss`, i.e. VmHWM) and the sampled peak of RssAnon,
reading PLY headers and vertex positions (streamed through a memory map, so a 50M-vertex
output costs no more memory than a 1M one), exact signed distances of the analytic shapes
`octosurf sample` draws (their definitions are in `src/sample/shapes.rs` and
`src/sample/double_torus.rs`), distances to a mesh (Open3D's `RaycastingScene`), log-log
growth fits, Markdown/CSV tables and the dated result files under `benches/results/`.

Does not own: what is measured (each tool decides) or the reconstruction itself.
"""

import csv
import datetime
import io
import math
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.join(tempfile.gettempdir(), "octosurf-bench-venv")
OPEN3D_VERSION = "0.20.0"


# --------------------------------------------------------------------------- environment


def venv_python():
    return os.path.join(VENV, "bin", "python")


def ensure_venv(packages):
    """Re-executes the calling script under the private venv, creating it and installing
    `packages` (pip requirement strings) first when missing. Returns only when running
    inside the venv with every package importable."""
    if os.path.realpath(sys.prefix) != os.path.realpath(VENV):
        if not os.path.exists(venv_python()):
            log(f"creating the virtual environment {VENV}")
            subprocess.run([sys.executable, "-m", "venv", VENV], check=True)
        os.execv(venv_python(), [venv_python()] + sys.argv)
    missing = [p for p in packages if not importable(p)]
    if missing:
        log(f"installing {' '.join(missing)} into {VENV}")
        subprocess.run([venv_python(), "-m", "pip", "install", "-q"] + missing, check=True)


def importable(requirement):
    name = re.split(r"[=<>!\[]", requirement, maxsplit=1)[0].replace("-", "_")
    try:
        __import__(name)
        return True
    except ImportError:
        return False
    except OSError:
        # Open3D's wheel imports but fails to load a shared library (libusb) when the
        # system package is missing; the caller installs it and retries.
        return False


def ensure_libusb():
    """Open3D 0.20's wheel links libusb-1.0; installs Debian's package when it is missing."""
    found = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    if "libusb-1.0.so" in found:
        return True
    if shutil.which("apt-get") is None or os.geteuid() != 0:
        log("libusb-1.0 is missing and cannot be installed here (need root and apt-get)")
        return False
    log("installing libusb-1.0-0 (needed by the Open3D wheel)")
    subprocess.run(["apt-get", "install", "-y", "-q", "libusb-1.0-0"],
                   stdout=subprocess.DEVNULL, check=False)
    return "libusb-1.0.so" in subprocess.run(["ldconfig", "-p"], capture_output=True,
                                             text=True).stdout


def open3d_or_none():
    """Imports Open3D, installing it (and libusb) on first use; None when that fails."""
    ensure_libusb()
    if not importable("open3d"):
        log(f"installing open3d=={OPEN3D_VERSION} into {VENV}")
        done = subprocess.run([venv_python(), "-m", "pip", "install", "-q",
                               f"open3d=={OPEN3D_VERSION}"])
        if done.returncode != 0:
            return None
    try:
        import open3d
        open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
        return open3d
    except (ImportError, OSError) as err:
        log(f"open3d does not load: {err}")
        return None


def find_octosurf(explicit=None):
    """The octosurf binary: `explicit`, else `$OCTOSURF`, else the release build in
    `$CARGO_TARGET_DIR` (default `target/`)."""
    candidates = [explicit, os.environ.get("OCTOSURF")]
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target"))
    candidates.append(os.path.join(target, "release", "octosurf"))
    for c in candidates:
        if c and os.access(c, os.X_OK):
            return os.path.abspath(c)
    sys.exit("octosurf binary not found: build it with `cargo build --release` "
             "(with CARGO_TARGET_DIR set as when building) or pass --octosurf PATH")


def log(message):
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- measuring


def tree_rss_anon_kib(pid):
    """RssAnon in KiB summed over a live process and its descendants (so that wrappers such
    as `xvfb-run` are measured by what they run), or None when the process is gone."""
    own = rss_anon_kib(pid)
    if own is None:
        return None
    total = own
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            children = [int(c) for c in f.read().split()]
    except OSError:
        children = []
    for child in children:
        total += tree_rss_anon_kib(child) or 0
    return total


def rss_anon_kib(pid):
    """RssAnon of a live process in KiB, or None when it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("RssAnon:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def run_measured(command, log_path=None, env=None, preexec=None, poll=0.05, on_sample=None):
    """Runs `command` (a list) to completion, measuring it.

    Returns a dict: `rc`, `wall` (s), `cpu` (user + system s of the process and the
    children it waited for), `max_rss_kib` (ru_maxrss: peak resident set, file-backed
    pages included, of the largest process in the tree), `peak_anon_kib` (the largest
    RssAnon of the process tree seen, sampled every `poll` s).
    Output goes to `log_path` (or is discarded). `preexec` runs in the child before exec
    (e.g. to join a cgroup); `on_sample` is called at every poll while the command runs."""
    out = open(log_path, "wb") if log_path else subprocess.DEVNULL
    start = time.perf_counter()
    proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=env,
                            preexec_fn=preexec)
    peak = [0]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            kib = tree_rss_anon_kib(proc.pid)
            if kib is not None:
                peak[0] = max(peak[0], kib)
            if on_sample is not None:
                on_sample()
            stop.wait(poll)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    stop.set()
    sampler.join()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if log_path:
        out.close()
    return {
        "rc": proc.returncode,
        "wall": wall,
        "cpu": usage.ru_utime + usage.ru_stime,
        "max_rss_kib": usage.ru_maxrss,
        "peak_anon_kib": peak[0],
    }


def tail(path, lines=15):
    try:
        with open(path, errors="replace") as f:
            return "".join(f.readlines()[-lines:])
    except OSError:
        return ""


# --------------------------------------------------------------------------- PLY


PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def ply_header(path):
    """Parses a PLY header: {'format', 'elements': [(name, count, [(type, name)|('list',..)])],
    'header_bytes'}. Raises ValueError naming the file when it is not a PLY."""
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        fmt, elements = None, []
        while True:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: header has no end_header")
            words = line.decode("ascii", "replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property":
                elements[-1][2].append(tuple(words[1:]))
            elif words[0] == "end_header":
                return {"format": fmt, "elements": elements, "header_bytes": f.tell()}


def ply_counts(path):
    """(vertices, faces) from a PLY header."""
    counts = {name: count for name, count, _ in ply_header(path)["elements"]}
    return counts.get("vertex", 0), counts.get("face", 0)


def ply_vertex_blocks(path, block=1 << 20):
    """Yields the vertex positions of a PLY as float64 (k, 3) numpy arrays of at most `block`
    rows. Binary files with the vertex element first are memory-mapped (constant memory);
    anything else is parsed whole."""
    import numpy as np

    head = ply_header(path)
    name, count, props = head["elements"][0] if head["elements"] else ("", 0, [])
    fixed = name == "vertex" and all(p[0] != "list" for p in props)
    if head["format"] in ("binary_little_endian", "binary_big_endian") and fixed:
        order = "<" if head["format"] == "binary_little_endian" else ">"
        dtype = np.dtype([(p[1], order + PLY_TYPES[p[0]]) for p in props])
        rows = np.memmap(path, dtype=dtype, mode="r", offset=head["header_bytes"],
                         shape=(count,))
        for start in range(0, count, block):
            part = rows[start:start + block]
            yield np.stack([part["x"], part["y"], part["z"]], axis=1).astype(np.float64)
        return
    o3d = open3d_or_none()
    if o3d is None:
        raise ValueError(f"{path}: only binary PLY with vertices first is read without open3d")
    mesh = o3d.io.read_triangle_mesh(path)
    yield np.asarray(mesh.vertices, dtype=np.float64)


# --------------------------------------------------------------------------- true surfaces


def shape_sdf(shape, scale, p):
    """Exact signed distance of `octosurf sample SHAPE --scale SCALE` at rows of `p`."""
    import numpy as np

    s = scale
    if shape == "sphere":
        return np.linalg.norm(p, axis=1) - s
    if shape == "torus":
        ring = np.hypot(p[:, 0], p[:, 1]) - s
        return np.hypot(ring, p[:, 2]) - 0.3 * s
    if shape == "cube":
        q = np.abs(p) - s
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)
    if shape == "double-torus":
        c, a, b, r = 0.8 * s, 0.8 * s, 0.5 * s, 0.2 * s
        x, y = p[:, 0], p[:, 1]
        segment = np.hypot(x - np.clip(x, -c, c), y)
        planar = np.where(segment > a, segment - a, 0.0)
        for hole in (c, -c):
            centre = np.hypot(x - hole, y)
            planar = np.where((segment <= a) & (centre < b), b - centre, planar)
        return np.hypot(planar, p[:, 2]) - r
    raise ValueError(f"no signed distance for shape {shape!r}")


def shape_diagonal(shape, scale):
    """Diagonal of the analytic shape's bounding box."""
    half = {
        "sphere": (1.0, 1.0, 1.0),
        "cube": (1.0, 1.0, 1.0),
        "torus": (1.3, 1.3, 0.3),
        "double-torus": (1.8, 1.0, 0.2),
    }[shape]
    return 2.0 * scale * math.sqrt(sum(h * h for h in half))


class MeshDistance:
    """Unsigned distance to a triangle mesh (Open3D's RaycastingScene, exact)."""

    def __init__(self, mesh_path):
        import numpy as np

        o3d = open3d_or_none()
        if o3d is None:
            raise RuntimeError("distances to a mesh need open3d, which did not install")
        mesh = o3d.io.read_triangle_mesh(mesh_path)
        if len(mesh.triangles) == 0:
            raise RuntimeError(f"{mesh_path}: no triangles")
        v = np.asarray(mesh.vertices)
        self.diagonal = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        self.o3d = o3d

    def __call__(self, p):
        import numpy as np

        query = self.o3d.core.Tensor(p.astype(np.float32))
        return self.scene.compute_distance(query).numpy().astype(np.float64)


def surface_error(mesh_path, distance, diagonal):
    """(mean, max) of |distance(v)| over the vertices of `mesh_path`, over `diagonal`;
    (nan, nan) for a mesh without vertices."""
    total, worst, count = 0.0, 0.0, 0
    for block in ply_vertex_blocks(mesh_path):
        if len(block) == 0:
            continue
        d = abs(distance(block))
        total += float(d.sum())
        worst = max(worst, float(d.max()))
        count += len(block)
    if count == 0:
        return float("nan"), float("nan")
    return total / count / diagonal, worst / diagonal


# --------------------------------------------------------------------------- fits and tables


def loglog_slope(xs, ys):
    """Least-squares slope of log y against log x; None with fewer than two distinct x."""
    pairs = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y > 0]
    if len({p[0] for p in pairs}) < 2:
        return None
    mx = statistics.fmean(p[0] for p in pairs)
    my = statistics.fmean(p[1] for p in pairs)
    sxx = sum((p[0] - mx) ** 2 for p in pairs)
    return sum((p[0] - mx) * (p[1] - my) for p in pairs) / sxx


def per_step_factor(xs, ys):
    """exp of the least-squares slope of log y against x (growth per unit of x)."""
    pairs = [(x, math.log(y)) for x, y in zip(xs, ys) if y > 0]
    if len({p[0] for p in pairs}) < 2:
        return None
    mx = statistics.fmean(p[0] for p in pairs)
    my = statistics.fmean(p[1] for p in pairs)
    sxx = sum((p[0] - mx) ** 2 for p in pairs)
    return math.exp(sum((p[0] - mx) * (p[1] - my) for p in pairs) / sxx)


def markdown_table(header, rows):
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join("---:" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def csv_text(header, rows):
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if c is None else f"{c:.6g}" if isinstance(c, float) else c
                         for c in row])
    return buffer.getvalue()


def fmt(value, digits=3):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if abs(value) < 1e-2 else f"{value:.{digits}f}"
    return str(value)


def mib(kib):
    return kib / 1024.0


def human_count(n):
    for unit, size in (("G", 10**9), ("M", 10**6), ("k", 10**3)):
        if n >= size and n % (size // 1000 or 1) == 0:
            return f"{n / size:g}{unit}"
    return str(n)


def parse_count(text):
    """'4M' -> 4000000, '500k' -> 500000, '1e6' -> 1000000."""
    text = text.strip()
    factor = {"k": 10**3, "K": 10**3, "m": 10**6, "M": 10**6, "g": 10**9, "G": 10**9}
    if text and text[-1] in factor:
        return int(float(text[:-1]) * factor[text[-1]])
    return int(float(text))


def median_of(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


# --------------------------------------------------------------------------- result files


def machine_description():
    cores = os.cpu_count()
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
        with open("/proc/meminfo") as f:
            total_kib = int(f.readline().split()[1])
        ram = f"{total_kib / 2**20:.1f} GiB RAM"
    except OSError:
        ram = "RAM unknown"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cores} cores ({model or platform.processor()}), {ram}, "
            f"{platform.system()} {platform.release()}, load average {load:.2f} at start")


def commit_description():
    try:
        short = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"],
                               capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", REPO, "status", "--porcelain", "--", "src"],
                               capture_output=True, text=True).stdout.strip()
        return short + (" (src/ modified)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_results(name, command_line, body, machine, directory=None):
    """Writes `benches/results/<date>-<name>.md` (date, `machine` as described by
    `machine_description()` when the run started, commit, command, body); returns its path.
    A `name` with a directory in it (`--results /tmp/run`) writes `/tmp/<date>-run.md`.
    Written to a temporary name and renamed."""
    directory = directory or os.path.join(REPO, "benches", "results")
    if os.sep in name:
        # A path, not a name (`--results /tmp/run`): write there, as `<path>.md`.
        directory, name = os.path.split(os.path.abspath(name))
    os.makedirs(directory, exist_ok=True)
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
    path = os.path.join(directory, f"{date}-{name}.md")
    text = (f"# {name} ({date})\n\n"
            f"- machine: {machine}\n"
            f"- commit: {commit_description()}\n"
            f"- command: `{command_line}`\n\n{body.rstrip()}\n")
    temporary = path + ".tmp"
    with open(temporary, "w") as f:
        f.write(text)
    os.replace(temporary, path)
    return path


def command_line():
    return " ".join([os.path.relpath(sys.argv[0], REPO)] + [quote(a) for a in sys.argv[1:]])


def quote(arg):
    return arg if re.fullmatch(r"[\w./:=,+-]+", arg) else "'" + arg.replace("'", "'\\''") + "'"
