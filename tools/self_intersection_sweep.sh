#!/usr/bin/env bash
# Self-intersection sweep of the whole pipeline: torus and double torus, noise 0 / 0.002 /
# 0.004 of the diagonal, seeds 1-3, depths 7 (100k points) and 8 (300k points). Each mesh is
# checked by `octosurf check --self-intersections` (exact predicates over all pairs) and, at
# depth 7, independently by tools/self_intersections_open3d.py (Open3D's test, then an exact
# rational recheck of every pair it reports; its all-pairs test is too slow at depth 8).
#
#   tools/self_intersection_sweep.sh            # uses target/release/octosurf
#   OCTOSURF=/path/to/octosurf PYTHON=python3 tools/self_intersection_sweep.sh
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${OCTOSURF:-$here/../target/release/octosurf}
python=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for shape in torus double-torus; do for noise in 0 0.002 0.004; do for seed in 1 2 3; do for depth in 7 8; do
  n=$((depth == 7 ? 100000 : 300000))
  mesh=$work/mesh.ply
  "$bin" -q sample "$shape" -n "$n" --noise "$noise" --seed "$seed" -o "$work/cloud.ply" >/dev/null
  rm -rf "$work/job"
  "$bin" -q reconstruct "$work/cloud.ply" --job "$work/job" --depth "$depth" -o "$mesh" >/dev/null 2>&1
  ours=$("$bin" check "$mesh" --self-intersections --json | "$python" -c 'import json,sys; r=json.load(sys.stdin); print("pairs", r["self_intersections"]["pairs"], "watertight", r["watertight"], "genus", r["genus"], "components", r["components"])')
  other="(Open3D skipped at depth 8)"
  if [ "$depth" = 7 ]; then
    other=$("$python" "$here/self_intersections_open3d.py" "$mesh" 2>/dev/null | tail -1 | sed 's/.*triangles; //')
  fi
  echo "$shape noise=$noise seed=$seed depth=$depth: $ours | $other"
done; done; done; done
