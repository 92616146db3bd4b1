#!/usr/bin/env bash
# The real-cluster test, run by .ci/run: a one-node Slurm cluster on this machine
# (tools/slurm/cluster.sh: munged, slurmctld, slurmd), the plan of a 1M-point torus at depth 9
# with 4 tasks per stage written by `octosurf plan --slurm` and submitted with the one sbatch
# command it prints (the ingest as scan, spill, merge and closure tasks); while the chain runs,
# one running slab task of the solve and one running assembly task are cancelled (scancel
# JOBID_K): each requeues itself and the chain goes on. Compared with one
# `octosurf reconstruct` of the same options: the octree store is the same bytes (the ingest
# tasks run the single process's algorithm), the mesh the assembly tasks' pieces make is the
# bytes of one process's assembly of the same job, and the mesh of the 4 slab tasks of the
# solve is watertight with a mean vertex distance to the torus within 1.02 x the single
# process's (tools/surface_error.py).
# Skips, with a message, only when slurm-wlm and munge cannot be installed.
#
# usage: tools/slurm/ci.sh [OCTOSURF_BINARY]   (default target/debug/octosurf, which
#        `cargo test` builds; a release binary is about four times faster)
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
bin=${1:-target/debug/octosurf}
if [ ! -x "$bin" ]; then
    cargo build --locked --quiet
fi
bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
started=$(date +%s)
work=$(mktemp -d /tmp/octosurf-slurm-ci.XXXXXX)
state=$work/cluster
ok=0
finish() {
    "$root/tools/slurm/cluster.sh" stop "$state" || true
    if [ "$ok" = 1 ]; then
        rm -rf "$work"
    else
        echo "slurm ci: failed; logs kept in $work (cluster logs in $state/log, task logs in $work/job/slurm/logs)" >&2
        tail -n 20 "$work"/job/slurm/logs/* 2>/dev/null >&2 || true
    fi
}
trap finish EXIT

status=0
"$root/tools/slurm/cluster.sh" start "$state" || status=$?
if [ "$status" = 2 ]; then
    echo "slurm ci: skipped: slurm-wlm and munge cannot be installed here (see $state/apt.log)"
    ok=1
    exit 0
elif [ "$status" != 0 ]; then
    echo "slurm ci: the one-node cluster did not come up" >&2
    exit 1
fi
export SLURM_CONF=$state/slurm.conf
echo "slurm ci: cluster up in $(($(date +%s) - started)) s: $(sinfo -h -o '%P %D %T %c CPUs')"

cloud=$work/torus.ply
"$bin" -q sample torus -n 1000000 -o "$cloud"
# The single process, meanwhile, for the comparison.
"$bin" -q reconstruct "$cloud" --depth 9 --memory 1G --job "$work/single" -o "$work/single.ply" &
single=$!

job=$work/job
submit=$("$bin" -q plan "$cloud" --job "$job" -o "$work/planned.ply" --depth 9 --tasks 4 \
    --slurm --memory 1G --time 00:30:00)
echo "slurm ci: $submit"
$submit >/dev/null
jobs_file=$job/slurm/jobs.txt
for _ in $(seq 600); do
    [ -s "$jobs_file" ] && break
    sleep 0.1
done
[ -s "$jobs_file" ] || { echo "slurm ci: the submit job wrote no $jobs_file" >&2; exit 1; }
ids=$(awk '{ print $2 }' "$jobs_file" | paste -sd,)
# The task cancelled is a slab task of the solve: the longest tasks of the chain (about 12 s
# each here), so it is still running when the cancel arrives (an extraction task of this
# torus takes about a second on a quiet machine and may finish first).
cancel_id=$(awk '$1 ~ /-solve-slabs\.sbatch$/ { print $2 }' "$jobs_file")
# An assembly task takes a second or two in a debug build: it is cancelled as soon as its log
# says it started (after its script set the trap that requeues it).
pieces_id=$(awk '$1 ~ /-assemble-pieces\.sbatch$/ { print $2 }' "$jobs_file")
echo "slurm ci: chain submitted: $(tr '\n' ' ' <"$jobs_file")"

# Release a cancelled task early (Slurm holds a requeued job back for a while), but not
# within 3 s of its cancel ($2, epoch seconds): slurmd refuses a launch whose credential is
# not newer than the revocation of the cancelled run's ("Job credential revoked"), at
# one-second granularity, and the task would then fail instead of running again.
release() {
    local reason
    [ "$(date +%s)" -ge $(($2 + 3)) ] || return 0
    reason=$(squeue -h -j "$1" -o %r 2>/dev/null || true)
    if [ "$reason" = BeginTime ]; then
        scontrol update JobId="$1" StartTime=now
    fi
}
# Cancel one slab task of the solve and one assembly task once they are running; each
# requeues itself.
cancelled=""
cancelled_piece=""
deadline=$(($(date +%s) + 1200))
while [ -n "$(squeue -h -j "$ids" -o %i 2>/dev/null)" ]; do
    if [ "$(date +%s)" -gt "$deadline" ]; then
        echo "slurm ci: the chain did not finish in 20 minutes" >&2
        squeue -j "$ids" >&2 || true
        exit 1
    fi
    if [ -z "$cancelled" ]; then
        running=$(squeue -h -j "$cancel_id" -t R -o %i 2>/dev/null | head -n 1)
        if [ -n "$running" ]; then
            sleep 1
            echo "slurm ci: scancel $running (running)"
            scancel "$running"
            cancelled=$running
            cancelled_at=$(date +%s)
        fi
    else
        release "$cancelled" "$cancelled_at"
    fi
    if [ -z "$cancelled_piece" ]; then
        for running in $(squeue -h -j "$pieces_id" -t R -o %i 2>/dev/null); do
            if grep -qs "assemble-pieces task" "$job"/slurm/logs/assemble-pieces-*_"${running#*_}".out; then
                echo "slurm ci: scancel $running (a running assembly task)"
                scancel "$running"
                cancelled_piece=$running
                cancelled_piece_at=$(date +%s)
                break
            fi
        done
    else
        release "$cancelled_piece" "$cancelled_piece_at"
    fi
    if squeue -h -j "$ids" -o %r 2>/dev/null | grep -q DependencyNeverSatisfied; then
        echo "slurm ci: a stage's dependency can no longer be satisfied:" >&2
        squeue -j "$ids" >&2
        exit 1
    fi
    sleep 0.1
done
wait "$single"
echo "slurm ci: the chain's jobs (sacct -c, from the job completion log):"
sacct -c -j "$ids" -o JobID,JobName%22,State,ExitCode 2>/dev/null || true
[ -n "$cancelled" ] || { echo "slurm ci: no slab task was seen running to cancel" >&2; exit 1; }
[ -n "$cancelled_piece" ] || { echo "slurm ci: no assembly task was seen running to cancel" >&2; exit 1; }
for stage_id in "solve-slabs $cancelled" "assemble-pieces $cancelled_piece"; do
    id=${stage_id#* }
    log=$(ls "$job"/slurm/logs/"${stage_id% *}"-*_"${id#*_}".out)
    grep -q "requeueing $id" "$log" || { echo "slurm ci: $id did not requeue itself ($log)" >&2; exit 1; }
    grep -q "restart 1" "$log" || { echo "slurm ci: $id was not run again ($log)" >&2; exit 1; }
done
[ -s "$work/planned.ply" ] || { echo "slurm ci: the chain wrote no mesh" >&2; exit 1; }
for file in "$work"/single/octree/points.* "$work"/single/octree/level-*; do
    cmp "$file" "$job/octree/$(basename "$file")" ||
        { echo "slurm ci: the ingest tasks' store differs from the single process's" >&2; exit 1; }
done
# The chain's mesh came from the assembly tasks' pieces; one process's assembly of the same
# chunk files (the pieces are gone: a plain extract) must give the same bytes.
"$bin" -q extract --job "$job" -o "$work/assembled.ply" --memory 1G
cmp "$work/planned.ply" "$work/assembled.ply" ||
    { echo "slurm ci: the assembly tasks' mesh differs from one process's assembly" >&2; exit 1; }
"$bin" -q check --require watertight "$work/planned.ply" >/dev/null ||
    { echo "slurm ci: the cluster's mesh is not watertight" >&2; exit 1; }
python3 tools/surface_error.py "$work/planned.ply" torus >"$work/planned.err" &
python3 tools/surface_error.py "$work/single.ply" torus >"$work/single.err"
wait $!
mean() { sed -n 's/^vertices: .*mean|d|=\([^ ]*\) .*/\1/p' "$1"; }
planned_error=$(mean "$work/planned.err")
single_error=$(mean "$work/single.err")
[ -n "$planned_error" ] && [ -n "$single_error" ] ||
    { echo "slurm ci: tools/surface_error.py gave no mean error" >&2; exit 1; }
if ! awk -v a="$planned_error" -v b="$single_error" 'BEGIN { exit !(a <= 1.02 * b) }'; then
    echo "slurm ci: mean error $planned_error with 4 slab tasks, over 1.02 x $single_error" >&2
    exit 1
fi
echo "slurm ci: passed in $(($(date +%s) - started)) s: 4 tasks per stage (slab task $cancelled and assembly task $cancelled_piece cancelled and requeued): the store is reconstruct's, the assembly tasks' mesh one process's assembly, the mesh watertight with mean error $planned_error (one process: $single_error, of the bounding box's diagonal)"
ok=1
