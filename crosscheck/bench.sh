#!/usr/bin/env bash
# Side-by-side speed of Rust, JAX and Dr.Jit on exactly the same work (issue 7):
#   (a) the default 128 x 128 scene's prediction with its 2-parameter Jacobian (and the f64 image), over
#       the sample set of `sssfit export-samples`; (b) the bare BSSRDF over 10^6 of those samples as queries.
#
#   crosscheck/bench.sh [--radius 10] [--model directional] [--runs 7] [--rounds 3]
#
# Builds the release binary and examples/xc_speed (the Rust timings), then runs sssfit_xc/bench.py, which
# prints a markdown table with the ratios and writes crosscheck/out/bench/bench.json. About 2 min.
# Environment:
#   BENCH_BUILD=0    do not run cargo build (use the existing target/release binaries)
#   BENCH_LANES=1    also run the lane-batching experiment (examples/xc_lanes.rs) on the same scene
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/.." && pwd)"
if [ ! -x "$HERE/.venv/bin/python" ] || [ ! -f "$HERE/env.sh" ]; then
    bash "$HERE/setup.sh"
fi
# shellcheck disable=SC1091
source "$HERE/env.sh"
if [ "${BENCH_BUILD:-1}" != 0 ]; then
    (cd "$ROOT" && cargo build --release 2>&1 | tail -n 2 && cargo build --release --example xc_speed 2>&1 | tail -n 1)
    if [ "${BENCH_LANES:-0}" = 1 ]; then
        (cd "$ROOT" && cargo build --release --example xc_lanes 2>&1 | tail -n 1)
    fi
fi
echo "bench: $(date -u +%Y-%m-%dT%H:%MZ), $(nproc) cores, load average: $(cut -d' ' -f1-3 /proc/loadavg)"
cd "$HERE"
STATUS=0
.venv/bin/python -m sssfit_xc.bench --bin "$ROOT/target/release/sssfit" \
    --speed "$ROOT/target/release/examples/xc_speed" "$@" || STATUS=$?
if [ "${BENCH_LANES:-0}" = 1 ]; then
    echo
    "$ROOT/target/release/examples/xc_lanes" || STATUS=$?
fi
exit "$STATUS"
