"""The octosurf Python package: reconstruction accuracy, array round trips through every
format and through Open3D and trimesh, the Job stages, iso, fuse, normals, progress, errors
and the GIL. Small inputs (depth 5-6), so that the suite runs in seconds on a debug build."""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import octosurf

# ../shared/data beside the checkout (the repository is python/..).
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"

R, r = 1.0, 0.4


def torus(n, seed=1):
    """n points with exact normals on the torus of radii R, r around z (not uniform in
    area, which the reconstruction does not need)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(0, 2 * np.pi, n)
    v = rng.uniform(0, 2 * np.pi, n)
    points = np.stack(
        [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], 1
    )
    normals = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], 1)
    return points, normals


def torus_distance(vertices):
    """Distance of each vertex to the true torus."""
    ring = np.hypot(vertices[:, 0], vertices[:, 1]) - R
    return np.abs(np.hypot(ring, vertices[:, 2]) - r)


def tetrahedron():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    return vertices, faces


def need_data(relative):
    path = DATA / relative
    if not path.exists():
        pytest.skip(f"{path} is absent (the shared data sets are not beside the checkout)")
    return path


# --- reconstruct ---------------------------------------------------------------------


def test_torus_reconstruction_is_watertight_genus_one_and_close_to_the_surface():
    points, normals = torus(20_000)
    vertices, faces = octosurf.reconstruct(points, normals, depth=6)
    assert vertices.dtype == np.float64 and vertices.shape[1] == 3
    assert faces.dtype == np.int64 and faces.shape[1] == 3
    report = octosurf.check(vertices, faces)
    assert report["watertight"] and report["oriented"]
    assert report["genus"] == 1 and report["components"] == 1
    # Depth 6 over the cloud's box: cells of about 0.045; the surface is found far closer.
    error = torus_distance(vertices)
    assert error.mean() < 1e-3, error.mean()
    assert error.max() < 5e-3, error.max()
    # The enclosed volume is the torus's 2 pi^2 R r^2 within 1 %.
    assert report["volume"] == pytest.approx(2 * np.pi**2 * R * r**2, rel=0.01)


def test_reconstruct_estimates_missing_normals_and_takes_float32_lists():
    points, _ = torus(20_000, seed=2)
    vertices, faces = octosurf.reconstruct(points.astype(np.float32), depth=6)
    report = octosurf.check(vertices, faces)
    assert report["watertight"] and report["genus"] == 1
    assert torus_distance(vertices).mean() < 2e-3


def test_reconstruct_reports_progress_through_the_callback_and_its_stages_in_stats(tmp_path):
    points, normals = torus(5_000)
    events = []
    stats = tmp_path / "stats.json"
    _, faces = octosurf.reconstruct(
        points, normals, depth=5, progress=events.append, stats=stats
    )
    stages = json.loads(stats.read_text())["stages"]
    assert [s["name"] for s in stages] == ["normals", "ingest", "solve", "extract"]
    assert stages[1]["counts"]["points"] == len(points)
    assert stages[3]["counts"]["triangles"] == len(faces)
    assert all(s["wall_seconds"] > 0 and s["cpu_seconds"] >= 0 for s in stages)
    started = [e["stage"] for e in events if e["kind"] == "stage_started"]
    finished = [e["stage"] for e in events if e["kind"] == "stage_finished"]
    for stage in ("ingest", "solve", "extract"):
        assert stage in started and stage in finished
    assert started.index("ingest") < started.index("solve") < started.index("extract")
    progress = [e for e in events if e["kind"] == "task_progress"]
    assert progress, "no task reported progress"
    assert all(e["total"] is None or e["done"] <= e["total"] for e in progress)
    names = {e["name"] for e in events if e["kind"] == "task_started"}
    assert "solve" in names


def test_an_exception_in_the_callback_is_raised_after_the_work():
    points, normals = torus(5_000)

    def fail(event):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        octosurf.reconstruct(points, normals, depth=5, progress=fail)


def test_the_gil_is_released_while_the_library_works():
    points, normals = torus(20_000)
    result = {}
    worker = threading.Thread(
        target=lambda: result.update(mesh=octosurf.reconstruct(points, normals, depth=6))
    )
    ticks = 0
    worker.start()
    start = time.perf_counter()
    while worker.is_alive():
        ticks += 1
        time.sleep(0.001)
    seconds = time.perf_counter() - start
    worker.join()
    assert "mesh" in result
    # With the GIL held through the call this thread could not run until it returned.
    assert seconds < 0.05 or ticks > 10 * seconds, (ticks, seconds)


def test_errors_are_octosurf_errors_with_the_library_messages(tmp_path):
    with pytest.raises(octosurf.Error, match="an empty cloud has no surface"):
        octosurf.reconstruct(np.zeros((0, 3)))
    missing = tmp_path / "missing.ply"
    with pytest.raises(octosurf.Error, match="missing.ply"):
        octosurf.read(missing)
    unknown = tmp_path / "cloud.abc"
    unknown.write_text("0 0 0\n")
    with pytest.raises(octosurf.Error, match="unknown extension"):
        octosurf.read(unknown)
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")
    with pytest.raises(octosurf.Error, match="bad.off"):
        octosurf.read(bad)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        octosurf.reconstruct(np.zeros((10, 2)))
    with pytest.raises(octosurf.Error, match="memory size"):
        octosurf.reconstruct(torus(100)[0], memory="lots")
    vertices, faces = tetrahedron()
    with pytest.raises(ValueError, match="face 1 has vertex index 7"):
        octosurf.check(vertices, np.array([[0, 1, 2], [0, 1, 7]]))


# --- read and write ------------------------------------------------------------------


@pytest.mark.parametrize("name", ["mesh.ply", "mesh_ascii.ply", "mesh.off", "mesh.obj"])
def test_meshes_round_trip_through_every_mesh_format(tmp_path, name):
    vertices, faces = tetrahedron()
    vertices = vertices * 0.3 + 0.125
    path = tmp_path / name
    octosurf.write(path, vertices, faces, ascii="ascii" in name)
    mesh = octosurf.read(path)
    np.testing.assert_array_equal(mesh["faces"], faces)
    np.testing.assert_allclose(mesh["vertices"], vertices, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["cloud.ply", "cloud.xyz", "cloud.pcd", "cloud.las", "cloud.laz"])
def test_clouds_round_trip_through_every_point_format(tmp_path, name):
    points, normals = torus(500)
    path = tmp_path / name
    lidar = name.endswith((".las", ".laz"))
    if lidar:
        # LAS stores integer coordinates and no normals.
        octosurf.write(path, points)
    else:
        octosurf.write(path, points, normals=normals)
    cloud = octosurf.read(path)
    assert "faces" not in cloud
    tolerance = 1e-3 if lidar else 1e-9
    np.testing.assert_allclose(cloud["vertices"], points, rtol=0, atol=tolerance)
    if not lidar:
        np.testing.assert_allclose(cloud["normals"], normals, rtol=0, atol=1e-9)


def test_float32_colours_and_properties_round_trip_exactly(tmp_path):
    points, normals = torus(300)
    points32 = points.astype(np.float32)
    colors = np.random.default_rng(3).integers(0, 256, (300, 3), dtype=np.uint8)
    confidence = np.linspace(0, 1, 300)
    path = tmp_path / "cloud.ply"
    octosurf.write(path, points32, normals=normals, colors=colors,
                   properties={"confidence": confidence})
    cloud = octosurf.read(path)
    np.testing.assert_array_equal(cloud["vertices"], points32.astype(np.float64))
    np.testing.assert_array_equal(cloud["colors"], colors)
    np.testing.assert_array_equal(cloud["properties"]["confidence"], confidence)
    # Written again from what was read: the same bytes.
    again = tmp_path / "again.ply"
    octosurf.write(again, cloud["vertices"].astype(np.float32), normals=cloud["normals"],
                   colors=cloud["colors"], properties=cloud["properties"])
    assert again.read_bytes() == path.read_bytes()


def test_quads_come_back_as_quads_and_mixed_polygons_as_a_list(tmp_path):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 2, 0]], float)
    quads = np.array([[0, 1, 2, 3]])
    octosurf.write(tmp_path / "quad.obj", vertices[:4], quads)
    np.testing.assert_array_equal(octosurf.read(tmp_path / "quad.obj")["faces"], quads)
    mixed = tmp_path / "mixed.off"
    mixed.write_text("OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 2 0\n4 0 1 2 3\n3 3 2 4\n")
    faces = octosurf.read(mixed)["faces"]
    assert [list(f) for f in faces] == [[0, 1, 2, 3], [3, 2, 4]]


# --- Open3D and trimesh --------------------------------------------------------------


def test_arrays_round_trip_with_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    points, normals = torus(20_000)
    vertices, faces = octosurf.reconstruct(points, normals, depth=5)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces)
    )
    assert mesh.is_watertight() and mesh.is_edge_manifold() and mesh.is_vertex_manifold()
    # Our file read by Open3D, Open3D's file read by us: the same arrays.
    ours = tmp_path / "ours.ply"
    octosurf.write(ours, vertices, faces)
    theirs = o3d.io.read_triangle_mesh(str(ours))
    np.testing.assert_array_equal(np.asarray(theirs.vertices), vertices)
    np.testing.assert_array_equal(np.asarray(theirs.triangles), faces)
    written = tmp_path / "open3d.ply"
    assert o3d.io.write_triangle_mesh(str(written), mesh, write_ascii=False)
    back = octosurf.read(written)
    np.testing.assert_array_equal(back["vertices"], vertices)
    np.testing.assert_array_equal(back["faces"], faces)
    # A cloud with normals and colours (Open3D holds colours as floats in [0, 1]).
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    rgb = np.random.default_rng(4).integers(0, 256, (len(points), 3)) / 255.0
    cloud.colors = o3d.utility.Vector3dVector(rgb)
    pcd = tmp_path / "cloud.pcd"
    assert o3d.io.write_point_cloud(str(pcd), cloud)
    read = octosurf.read(pcd)
    np.testing.assert_allclose(read["vertices"], points, rtol=0, atol=1e-6)
    np.testing.assert_allclose(read["normals"], normals, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(read["colors"], np.round(rgb * 255).astype(np.uint8))
    out = tmp_path / "octosurf.ply"
    octosurf.write(out, np.asarray(cloud.points), normals=np.asarray(cloud.normals),
                   colors=np.asarray(cloud.colors))
    again = o3d.io.read_point_cloud(str(out))
    np.testing.assert_array_equal(np.asarray(again.points), points)
    np.testing.assert_allclose(np.asarray(again.colors), rgb, rtol=0, atol=1e-9)


def test_arrays_round_trip_with_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    points, normals = torus(20_000)
    vertices, faces = octosurf.reconstruct(points, normals, depth=5)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    report = octosurf.check(vertices, faces)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == report["euler"] == 0
    assert mesh.volume == pytest.approx(report["volume"], rel=1e-9)
    for suffix in ("ply", "off", "obj"):
        path = tmp_path / f"trimesh.{suffix}"
        mesh.export(path)
        back = octosurf.read(path)
        np.testing.assert_allclose(back["vertices"], vertices, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(back["faces"], faces)
        ours = tmp_path / f"ours.{suffix}"
        octosurf.write(ours, vertices, faces)
        loaded = trimesh.load(ours, process=False, force="mesh")
        np.testing.assert_allclose(loaded.vertices, vertices, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(loaded.faces, faces)


# --- Job ------------------------------------------------------------------------------


def test_a_job_runs_stage_by_stage_resumes_and_reports_its_status(tmp_path):
    points, normals = torus(20_000)
    cloud = tmp_path / "torus.ply"
    octosurf.write(cloud, points, normals=normals)
    events = []
    job = octosurf.Job(tmp_path / "job", memory="256M", progress=events.append)
    assert job.status()["current"] is None
    ingest = job.ingest(cloud, depth=6)
    assert ingest["points_kept"] == 20_000
    assert job.ingest(cloud, depth=6) is None, "a second ingest has nothing to do"
    solve = job.solve()
    assert len(solve["levels"]) == 7 and solve["levels_resumed"] == 0
    out = tmp_path / "torus_mesh.ply"
    report = job.extract(out, vertex_normals=True)
    status = job.status()
    states = {s["stage"]: s["state"] for s in status["stages"]}
    assert states["ingest"] == states["solve"] == states["extract"] == "done", states
    mesh = octosurf.read(out)
    assert len(mesh["faces"]) == report["triangles"]
    assert "normals" in mesh
    # In memory, from the same solve: the same surface.
    vertices, faces = job.extract()
    np.testing.assert_allclose(vertices, mesh["vertices"], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(faces, mesh["faces"])
    # A new Job on the same folder loads the finished solve instead of solving again.
    again = octosurf.Job(tmp_path / "job").solve()
    assert again["levels_resumed"] == 7
    assert {"ingest", "solve", "extract"} <= {e.get("stage") for e in events}


def test_a_job_run_as_cluster_tasks_writes_the_bytes_of_one_process(tmp_path):
    """Every stage's tasks, each array out of order, as separate Job objects on the shared
    folder (as separate processes would be): the mesh of the one-process run, byte for byte
    (the solve in one process: slab tasks agree within a bound, not bytes)."""
    points, normals = torus(30_000, seed=3)
    clouds = []
    for i, half in enumerate((slice(0, 15_000), slice(15_000, None))):
        clouds.append(tmp_path / f"half{i}.ply")
        octosurf.write(clouds[-1], points[half], normals=normals[half])
    one = octosurf.Job(tmp_path / "one", memory="256M")
    one.ingest(clouds, depth=7)
    one.solve()
    one.extract(tmp_path / "one.ply", min_component=0.01)

    def job():
        return octosurf.Job(tmp_path / "tasks", memory="256M")

    for phase in ("scan", "spill", "merge", "closure"):
        reports = [job().ingest(clouds, depth=7, task=k, tasks=2, phase=phase) for k in (1, 0)]
        assert all(r["phase"] == phase and r["tasks"] == 2 for r in reports), reports
    job().ingest(clouds, depth=7)
    states = {s["stage"]: s["state"] for s in job().status()["stages"]}
    assert states["ingest"] == "done", states
    job().solve()
    contoured = [job().extract(task=k, tasks=3, min_component=0.01) for k in (2, 0, 1)]
    assert sum(r["contoured"] for r in contoured) > 0
    for k in (1, 0):
        job().extract(task=k, tasks=2, phase="components", min_component=0.01)
    pieces = [job().extract(task=k, tasks=2, phase="assembly", min_component=0.01) for k in (1, 0)]
    job().extract(tmp_path / "tasks.ply", min_component=0.01)
    assert (tmp_path / "tasks.ply").read_bytes() == (tmp_path / "one.ply").read_bytes()
    mesh = octosurf.read(tmp_path / "tasks.ply")
    assert sum(p["triangles"] for p in pieces) == len(mesh["faces"])


def test_slab_tasks_from_python_assemble_a_watertight_torus(tmp_path):
    points, normals = torus(30_000, seed=4)
    cloud = tmp_path / "torus.ply"
    octosurf.write(cloud, points, normals=normals)
    octosurf.Job(tmp_path / "job", memory="256M").ingest(cloud, depth=7)
    coarse = octosurf.Job(tmp_path / "job").solve(coarse_levels=True)
    assert coarse["made"]
    for k in (2, 0, 3, 1):
        report = octosurf.Job(tmp_path / "job").solve(task=k, tasks=4)
        assert report["task"] == k and report["coarse_loaded"]
    octosurf.Job(tmp_path / "job").solve()
    octosurf.Job(tmp_path / "job").extract(tmp_path / "mesh.ply")
    report = octosurf.check(tmp_path / "mesh.ply")
    assert report["watertight"] and report["genus"] == 1, report
    vertices = octosurf.read(tmp_path / "mesh.ply")["vertices"]
    assert np.mean(torus_distance(vertices)) < 0.01


def test_task_arguments_are_checked(tmp_path):
    points, normals = torus(2_000)
    cloud = tmp_path / "torus.ply"
    octosurf.write(cloud, points, normals=normals)
    job = octosurf.Job(tmp_path / "job")
    with pytest.raises(ValueError, match="task and tasks go together"):
        job.ingest(cloud, depth=5, task=0)
    with pytest.raises(ValueError, match="task 2 of 2"):
        job.ingest(cloud, depth=5, task=2, tasks=2)
    with pytest.raises(ValueError, match='ingest phase "sort"'):
        job.ingest(cloud, depth=5, task=0, tasks=2, phase="sort")
    with pytest.raises(ValueError, match="writes no mesh"):
        job.extract(tmp_path / "m.ply", task=0, tasks=2)
    with pytest.raises(ValueError, match='extraction phase "mesh"'):
        job.extract(task=0, tasks=2, phase="mesh")


def test_job_reconstruct_estimates_normals_and_writes_the_mesh(tmp_path):
    points, _ = torus(20_000, seed=5)
    cloud = tmp_path / "torus.xyz"
    octosurf.write(cloud, points)
    job = octosurf.Job(tmp_path / "job")
    stages = job.reconstruct([cloud], tmp_path / "mesh.obj", depth=6)
    assert [s["name"] for s in stages] == ["normals", "ingest", "solve", "extract"]
    report = octosurf.check(tmp_path / "mesh.obj")
    assert report["watertight"] and report["genus"] == 1
    # Files get float coordinates, doubles with double=True; the same triangles either way.
    job.extract(tmp_path / "float.ply")
    job.extract(tmp_path / "double.ply", double=True)
    assert b"property float x" in (tmp_path / "float.ply").read_bytes()[:400]
    assert b"property double x" in (tmp_path / "double.ply").read_bytes()[:400]
    f, d = (octosurf.read(tmp_path / n) for n in ("float.ply", "double.ply"))
    assert np.array_equal(f["faces"], d["faces"])
    assert np.array_equal(f["vertices"], d["vertices"].astype(np.float32).astype(np.float64))
    # A job folder under a file cannot be made: the error names it.
    with pytest.raises(octosurf.Error, match="torus.xyz/job"):
        octosurf.Job(cloud / "job")


# --- iso, fuse, normals ----------------------------------------------------------------


def test_iso_of_a_sphere_distance_volume():
    n = 33
    axis = np.linspace(-1, 1, n)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    # Stretched along x so that a swapped axis order would show.
    distance = np.sqrt((x / 0.9) ** 2 + y**2 + z**2) * 0.9 - 0.6
    spacing = 2 / (n - 1)
    vertices, faces = octosurf.iso(
        distance, 0.0, spacing=(spacing,) * 3, origin=(-1, -1, -1), inside="below"
    )
    report = octosurf.check(vertices, faces)
    assert report["watertight"] and report["genus"] == 0
    ellipsoid = np.sqrt((vertices[:, 0] / 0.9) ** 2 + vertices[:, 1] ** 2 + vertices[:, 2] ** 2)
    np.testing.assert_allclose(ellipsoid, 0.6 / 0.9, rtol=0, atol=0.01)
    assert report["volume"] > 0


def test_iso_of_a_volume_file():
    path = need_data("volumes/HeadMRVolume.mhd")
    vertices, faces = octosurf.iso(path, 100.0)
    report = octosurf.check(vertices, faces)
    assert len(faces) > 1000 and report["watertight"]


def test_fuse_a_few_depth_frames():
    frames = need_data("depth/7scenes")
    vertices, faces = octosurf.fuse(frames, voxel=0.04, max_frames=5)
    assert len(faces) > 1000
    report = octosurf.check(vertices, faces)
    assert report["nonmanifold_edges"] == 0


def test_normals_are_estimated_and_oriented():
    points, true = torus(5_000)
    estimated = octosurf.normals(points, k=12)
    assert estimated.shape == points.shape
    alignment = np.einsum("ij,ij->i", estimated, true)
    # Oriented as one: all outward or all inward.
    assert np.all(alignment > 0.95) or np.all(alignment < -0.95), alignment.min()
    # Facing the torus's centre: every normal points in on the outer half.
    inward = octosurf.normals(points, viewpoint=(0, 0, 0))
    outer = np.hypot(points[:, 0], points[:, 1]) > R + 0.1
    assert np.all(np.einsum("ij,ij->i", inward[outer], true[outer]) < -0.95)


# --- memory --------------------------------------------------------------------------


def test_memory_bounds_the_resident_set_while_the_work_runs_and_not_after(tmp_path):
    """memory= is the resident-set bound (the command line's --memory) while a call works:
    read from the progress callback, which runs during the work."""
    assert octosurf.resident_bound() is None
    points, normals = torus(5_000)
    seen = []

    def note_bound(event):
        seen.append(octosurf.resident_bound())

    octosurf.reconstruct(points, normals, depth=5, memory="300M", progress=note_bound)
    assert seen and set(seen) == {300 << 20}, set(seen)
    assert octosurf.resident_bound() is None
    cloud = tmp_path / "torus.ply"
    octosurf.write(cloud, points, normals=normals)
    seen.clear()
    job = octosurf.Job(tmp_path / "job", memory=200 << 20, progress=note_bound)
    job.ingest(cloud, depth=5)
    job.solve()
    assert seen and set(seen) == {200 << 20}, set(seen)
    assert octosurf.resident_bound() is None
