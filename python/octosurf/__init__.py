"""octosurf: huge point clouds to watertight meshes, plus the classic geometry toolkit.

The functions take and return NumPy arrays: points, vertices and normals as (N, 3) arrays,
faces as (F, 3) int64 arrays of vertex indices.

- ``reconstruct(points, normals=None, depth=10, ...) -> (vertices, faces)``: screened
  Poisson surface reconstruction of a cloud held in memory;
- ``Job(path)``: the same pipeline, stage by stage and resumable, on point files larger
  than RAM (``normals``, ``ingest``, ``solve``, ``extract``, ``reconstruct``, ``status``);
- ``read(path) -> dict`` and ``write(path, vertices, faces=None, ...)``: every format of the
  command line (.ply .off .obj .xyz .pcd .las .laz);
- ``check(mesh)``: watertightness, manifoldness, genus, area, volume;
- ``iso(volume, level)``: isosurfaces of volumes (arrays or medical image files);
- ``fuse(frames)``: depth frames with poses fused into a mesh (TSDF);
- ``normals(points)``: estimated and oriented normals;
- ``resident_bound()``: the resident-set bound in force (a call's ``memory`` while it works).

The GIL is released while the library works. Errors are raised as ``octosurf.Error`` with
the library's message; the library's notes and warnings go to the ``logging`` logger
``octosurf``.
"""

from ._octosurf import (
    DEFAULT_DEPTH,
    Error,
    Job,
    __version__,
    check,
    fuse,
    iso,
    normals,
    read,
    reconstruct,
    resident_bound,
    write,
)

__all__ = [
    "DEFAULT_DEPTH",
    "Error",
    "Job",
    "__version__",
    "check",
    "fuse",
    "iso",
    "normals",
    "read",
    "reconstruct",
    "resident_bound",
    "write",
]
