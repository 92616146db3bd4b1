#!/usr/bin/env bash
# Kept for its old command line; the comparison now lives in tools/compare, which also runs
# Open3D (and MeshLab with MESHLAB=1), alternates tools over repetitions and reports medians.
#
#   tools/compare_poissonrecon.sh INPUT.ply DEPTH [POISSON_RECON_BINARY] [OUT.csv]
#
# is `POISSONRECON=BINARY tools/compare --input INPUT.ply --depths DEPTH [--csv OUT.csv]`.
set -euo pipefail
input=${1:?usage: $0 INPUT.ply DEPTH [PoissonRecon] [OUT.csv]}
depth=${2:?depth}
recon=${3:-${POISSONRECON:-$(command -v PoissonRecon || true)}}
csv=${4:-}
here=$(dirname "$0")
args=(--input "$input" --depths "$depth")
[[ -n "$csv" ]] && args+=(--csv "$csv")
POISSONRECON=$recon exec "$here/compare" "${args[@]}"
