#!/usr/bin/env bash
# Ingest scaling run at several sizes, from scratch each time, printing a table and
# optionally CSV. Two sources:
#   SOURCE=ply (default)   a binary little-endian PLY with float normals, written first by
#                          `octosurf sample sphere -n N` into the work folder and read once
#                          (`cat > /dev/null`) so the ingest starts from a warm page cache;
#   SOURCE=synthetic       `synthetic:sphere:N`, generated in memory (no file parsing).
#
#   tools/bench_ingest.sh [SIZES...]            default sizes: 1000000 10000000
#   DEPTH=8 MEMORY=3G SYNC=now CSV=out.csv tools/bench_ingest.sh 1000000 50000000
#   REPS=5 tools/bench_ingest.sh 10000000      # five runs per size and their median
#
# BIN=PATH runs another build (e.g. main's, for an interleaved A/B on the same load and the
# same inputs: KEEP_INPUT=1 WORK=DIR). SYNC=now|later|never passes --sync (default later: the
# store is renamed into place unflushed and the solve flushes it; now: fsync before the ingest
# returns; SYNC=0 is never, for older binaries' --no-sync). Needs a release build
# (CARGO_TARGET_DIR honoured); TMPDIR picks the work folder (a 50M-point PLY is 1.2 GB, the
# job as much again; both are removed after each size). Columns: points, wall s, CPU s,
# M points/s (wall), M points/s per CPU second, peak RssAnon (sampled), VmHWM, runs, nodes
# at the finest depth, then user and system CPU seconds (from /usr/bin/time), the wall
# seconds of the passes (scan, spill = read + sort + in-memory merge, merge, levels; for an
# in-memory spill its read + sort part follows in brackets) and
# sync = wall - passes (mostly the final fsync), and the store's size on disk (MB, `du -sm
# JOB/octree`). KEEP_INPUT=1 keeps the generated PLY files
# in the work folder for a next run (WORK=DIR names it). Note the machine's load average
# with the figures: wall times on a shared machine stretch with it, CPU seconds much less.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
bin="${BIN:-$target/release/octosurf}"
[ -x "$bin" ] || { echo "build first: cargo build --release (or name a binary with BIN=)" >&2; exit 1; }
depth="${DEPTH:-10}"
source_kind="${SOURCE:-ply}"
extra=()
[ -n "${MEMORY:-}" ] && extra+=(--memory "$MEMORY")
case "${SYNC:-}" in
  '') ;;
  0) extra+=(--no-sync) ;;
  *) extra+=(--sync "$SYNC") ;;
esac
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(1000000 10000000)
if [ -n "${WORK:-}" ]; then
  work="$WORK"; mkdir -p "$work"
else
  work="$(mktemp -d "${TMPDIR:-/tmp}/bench-ingest.XXXXXX")"
  [ "${KEEP_INPUT:-0}" = 1 ] || trap 'rm -rf "$work"' EXIT
fi
echo "# $bin: source $source_kind, depth $depth, ${extra[*]:-default budget}, load average: $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%12s %8s %8s %10s %10s %10s %10s %6s %12s %6s %6s  %-30s %s\n' points wall_s cpu_s Mpts_per_s Mpts_cpu_s peak_anon vm_hwm runs finest_nodes user sys 'scan/spill/merge/levels/sync' store_mb
[ -n "${CSV:-}" ] && echo "points,source,depth,wall_s,cpu_s,mpts_per_s,peak_rss_anon,vm_hwm,runs,finest_nodes" > "$CSV"
for n in "${sizes[@]}"; do
  job="$work/job-$n"
  if [ "$source_kind" = ply ]; then
    input="$work/sphere-$n.ply"
    [ -s "$input" ] || "$bin" sample sphere -n "$n" -o "$input" > /dev/null 2>&1
    cat "$input" > /dev/null
  else
    input="synthetic:sphere:$n"
  fi
  : > "$work/walls-$n"
  for rep in $(seq "${REPS:-1}"); do
  rm -rf "$job"
  /usr/bin/time -f '%U %S' -o "$work/time-$n" "$bin" ingest "$input" --job "$job" --depth "$depth" --normals keep "${extra[@]}" --quiet 2>/dev/null
  store_mb="$(du -sm "$job/octree" | cut -f1)"
  python3 - "$job/stats.json" "$n" "$source_kind" "$depth" "${CSV:-}" "$work/time-$n" "$store_mb" "$work/walls-$n" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))["ingest"]
n, kind, depth, csv = int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5]
user, system = (float(x) for x in open(sys.argv[6]).read().split()[-2:])
p = s["pass_seconds"]
passes = [p["scan"], p["spill"], p["merge"], p["levels"]]
passes.append(max(0.0, s["wall_seconds"] - sum(passes)))
split = "/".join(f"{x:.2f}" for x in passes)
if p.get("spill_sort"):
    split += f' (sort {p["spill_sort"]:.2f})'
rate = n / s["wall_seconds"] / 1e6
cpu_rate = n / s["cpu_seconds"] / 1e6
mib = lambda b: f"{b / 2**20:.1f}M"
print(f'{n:12d} {s["wall_seconds"]:8.2f} {s["cpu_seconds"]:8.2f} {rate:10.2f} {cpu_rate:10.2f} {mib(s["peak_rss_anon"]):>10} {mib(s["vm_hwm"]):>10} {s["runs"]:6d} {s["nodes_per_level"][-1]:12d} {user:6.2f} {system:6.2f}  {split:30s} {sys.argv[7]}')
with open(sys.argv[8], "a") as f:
    f.write(f'{s["wall_seconds"]}\n')
if csv:
    with open(csv, "a") as f:
        f.write(f'{n},{kind},{depth},{s["wall_seconds"]},{s["cpu_seconds"]},{rate},{s["peak_rss_anon"]},{s["vm_hwm"]},{s["runs"]},{s["nodes_per_level"][-1]}\n')
PY
  rm -rf "$job"
  done
  if [ "${REPS:-1}" -gt 1 ]; then
    python3 - "$n" "$work/walls-$n" <<'PY'
import statistics, sys
n, walls = int(sys.argv[1]), [float(x) for x in open(sys.argv[2]).read().split()]
m = statistics.median(walls)
print(f'{n:12d} median of {len(walls)}: {m:.2f} s wall, {n / m / 1e6:.2f} M points/s (runs {", ".join(f"{w:.2f}" for w in walls)})')
PY
  fi
  if [ "$source_kind" = ply ] && [ "${KEEP_INPUT:-0}" != 1 ]; then rm -f "$input"; fi
done
