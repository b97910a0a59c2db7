#!/usr/bin/env bash
# Cross-check the Rust BSSRDF models against independent JAX and Dr.Jit reimplementations.
#
#   crosscheck/run.sh            every comparison (about 3 min once the venv exists)
#
# Steps: (1) setup.sh if the venv is missing; (2) check_tables (the reference values of
# shared/docs/bssrdf-model.md, for both Python models); (3) generate the query file; (4) compare JAX and
# Dr.Jit on it; (5) if `target/release/sssfit bssrdf` exists: run it for --model directional and
# --model dipole and compare its output with both Python models; (6) f64 precision against mpmath;
# (7) forward-model images and Jacobians against JAX and Dr.Jit; (8) the renderer against Mitsuba 3;
# (9) path-model fits of Mitsuba 3 observations; (10) the same made into photographs; (11) a camera
# image located and fitted.
#
# Environment:
#   CROSSCHECK_OUT=DIR     scratch/output folder (default crosscheck/out, git-ignored)
#   CROSSCHECK_BUILD=0     do not run `cargo build --release` (use target/release/sssfit if present)
#   CROSSCHECK_SLOW=1      also the end-to-end sphere radiance checks (adds ~1-2 min)
#   CROSSCHECK_PHOTOGRAPHS=0  skip the photograph fits (step 10)
#   CROSSCHECK_LOCATED=0      skip the located fit (step 11)
#   CROSSCHECK_LOCATED_BASELINE=1  the located fits also with the fixtures' own scenes (about 85 s)
#   CROSSCHECK_SEED=N      seed of the query generator (default 20240601)
#   CROSSCHECK_ETA1_BRANCH=reference|high|low
#                          moment-fit branch rule at eta == 1 exactly (default reference = the authors'
#                          reference code; see sssfit_xc/config.py and README.md)
# Exit status: non-zero if any check or comparison fails (a missing `bssrdf` subcommand is a skip).
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/.." && pwd)"
OUT="${CROSSCHECK_OUT:-$HERE/out}"
SEED="${CROSSCHECK_SEED:-20240601}"
PY="$HERE/.venv/bin/python"
T0=$SECONDS

if [ ! -x "$PY" ] || [ ! -f "$HERE/env.sh" ]; then
    bash "$HERE/setup.sh"
fi
# shellcheck disable=SC1091
source "$HERE/env.sh"
if [ ! -e "$DRJIT_LIBLLVM_PATH" ]; then
    bash "$HERE/setup.sh"
    # shellcheck disable=SC1091
    source "$HERE/env.sh"
fi
export SSSFIT_XC_ETA1_BRANCH="${CROSSCHECK_ETA1_BRANCH:-${SSSFIT_XC_ETA1_BRANCH:-reference}}"
mkdir -p "$OUT"
cd "$HERE"

FAILED=()
step() { echo; echo "=== $* ==="; }

step "reference tables (bssrdf-model.md sections 2, 3, 9)"
SLOWARG=()
if [ "${CROSSCHECK_SLOW:-0}" = 1 ]; then SLOWARG=(--slow); fi
"$PY" -m sssfit_xc.check_tables "${SLOWARG[@]}" || FAILED+=("check_tables")

step "query file"
Q="$OUT/queries.json"
"$PY" -m sssfit_xc.gen_queries --out "$Q" --seed "$SEED" || FAILED+=("gen_queries")

BIN="$ROOT/target/release/sssfit"
HAVE_RUST=0
if [ "${CROSSCHECK_BUILD:-1}" != 0 ] && [ -f "$ROOT/Cargo.toml" ]; then
    step "cargo build --release"
    if (cd "$ROOT" && cargo build --release 2>&1 | tail -n 5; exit "${PIPESTATUS[0]}"); then
        :
    else
        echo "cargo build --release failed"
        FAILED+=("cargo build")
    fi
fi
if [ -x "$BIN" ] && "$BIN" bssrdf --help >/dev/null 2>&1; then
    HAVE_RUST=1
else
    echo
    echo "SKIP: Rust comparison: '$BIN bssrdf --help' failed (binary missing or no 'bssrdf' subcommand yet)."
    echo "      Only the JAX/Dr.Jit comparison runs."
fi

for MODEL in directional dipole; do
    if [ "$HAVE_RUST" = 1 ]; then
        step "sssfit bssrdf --model $MODEL"
        RO="$OUT/rust_$MODEL.json"
        rm -f "$RO"
        if "$BIN" bssrdf --model "$MODEL" --queries "$Q" --output "$RO"; then
            step "compare ($MODEL): rust, jax, drjit"
            "$PY" -m sssfit_xc.compare_bssrdf --model "$MODEL" --queries "$Q" --rust "$RO" \
                --write-ref "$OUT/jax_$MODEL.json" || FAILED+=("compare $MODEL")
        else
            echo "sssfit bssrdf --model $MODEL failed"
            FAILED+=("sssfit bssrdf $MODEL")
        fi
    else
        step "compare ($MODEL): jax, drjit"
        "$PY" -m sssfit_xc.compare_bssrdf --model "$MODEL" --queries "$Q" \
            --write-ref "$OUT/jax_$MODEL.json" || FAILED+=("compare $MODEL")
    fi
done

# ---- f64 precision where cancellation is worst, against mpmath at 50 digits (issue 8) -----------------
# sssfit_xc/precision.py: both models on queries chosen where the directional dipole's two ray-source
# terms nearly cancel and where the 3C2 fit sums large terms; fails if a relative error exceeds 1e-9
# where S_d >= 1e-3 of its real-source term. A few seconds.
if [ "$HAVE_RUST" = 1 ]; then
    step "f64 precision vs mpmath"
    "$PY" -m sssfit_xc.precision --sssfit "$BIN" --out "$OUT/precision" || FAILED+=("precision")
fi

# ---- Forward-model images against JAX and Dr.Jit (issue 7) ----------------------------------------
# `sssfit export-samples` for the default 128 x 128 scene at R = 1 and 10 mm, both models (the paper's
# material); the same image integral over the same samples in JAX (jacfwd, jacrev) and Dr.Jit (forward,
# reverse, hand-written duals); per pixel |a - b| <= 1e-10 max(|a|,|b|) + 1e-11 F_p
# (sssfit_xc/compare_images.py). About 40 s; the exports take about 300 MB in $OUT/images.
#   CROSSCHECK_IMAGES=0         skip it
if [ "${CROSSCHECK_IMAGES:-1}" != 0 ]; then
    if [ -x "$BIN" ] && "$BIN" export-samples --help >/dev/null 2>&1; then
        step "forward-model images vs JAX and Dr.Jit"
        "$PY" -m sssfit_xc.compare_images --bin "$BIN" --out "$OUT/images" || FAILED+=("compare_images")
    else
        echo
        echo "SKIP: images vs JAX and Dr.Jit: '$BIN export-samples --help' failed (binary missing or no 'export-samples' subcommand)."
    fi
fi
# ---- end of the forward-model image section -------------------------------------------------------

# ---- Reference renderer against Mitsuba 3 (issue 4) -----------------------------------------------
# `sssfit render` vs Mitsuba 3's volpath: index-matched spheres under the directional light, and eta = 1.33
# under a constant environment (scattered vs full - unscattered, Mitsuba's unscattered vs the analytic
# one); and a turned ellipsoid mesh (eta = 1, directional); statistic: per-pixel z, max |z| < 5, rms z in
# [0.8, 1.25], sums within 4 standard errors (sssfit_xc/mitsuba_compare.py). About 70 s on 2 cores.
#   CROSSCHECK_MITSUBA=0        skip it
#   CROSSCHECK_MITSUBA_FULL=1   full precision (16x the samples, about 10 min)
if [ "${CROSSCHECK_MITSUBA:-1}" != 0 ]; then
    if [ -x "$BIN" ] && "$BIN" render --help >/dev/null 2>&1; then
        step "sssfit render vs Mitsuba 3"
        MITSUBA_ARGS=()
        if [ "${CROSSCHECK_MITSUBA_FULL:-0}" = 1 ]; then MITSUBA_ARGS=(--full); fi
        "$PY" -m sssfit_xc.mitsuba_compare --bin "$BIN" --out "$OUT/mitsuba" "${MITSUBA_ARGS[@]}" \
            || FAILED+=("mitsuba_compare")
    else
        echo
        echo "SKIP: renderer vs Mitsuba 3: '$BIN render --help' failed (binary missing or no 'render' subcommand)."
    fi
fi
# ---- end of the reference renderer section --------------------------------------------------------

# ---- Fits of Mitsuba 3 observations with the path model (issue 12) --------------------------------
# `sssfit fit --model path` on the fixtures of crosscheck/fixtures (Mitsuba 3 renders at 65536 spp, made
# by sssfit_xc/mitsuba_fixtures.py; m6 a turned ellipsoid mesh): the true coefficients within 3 standard
# errors and 3%, the dipole fits of the sphere images beside them (sssfit_xc/fit_fixtures.py). About
# 3 to 6 minutes on 2 cores.
#   CROSSCHECK_FIXTURES=0       skip it
if [ "${CROSSCHECK_FIXTURES:-1}" != 0 ]; then
    if [ -x "$BIN" ] && "$BIN" fit --help 2>/dev/null | grep -q -- "--spp"; then
        step "path-model fits of the Mitsuba 3 fixtures"
        "$PY" -m sssfit_xc.fit_fixtures --bin "$BIN" --out "$OUT/fixtures" || FAILED+=("fit_fixtures")
    else
        echo
        echo "SKIP: fixture fits: '$BIN fit' has no path model."
    fi
fi
# ---- end of the fixture fits ----------------------------------------------------------------------

# ---- Photographs of the Mitsuba 3 observations (issue 29) -----------------------------------------
# `sssfit photograph` makes each fixture a photograph (exposures 1/30, 2.5 and 30, a black level, shot and
# read noise, clipping, 14 bits; no stderr); `sssfit fit --model path --exposure free --offset free
# --saturation` measures it: sigma_a, sigma_s within 3% or 2.5 standard errors and the exposure within 2%
# under the lamp, honest intervals under the constant environment (sssfit_xc/fit_photographs.py). One
# noise seed, about 40 s on 2 cores; `python -m sssfit_xc.fit_photographs --seeds 8` is the coverage table
# of docs/photographs.md (about 4 min).
#   CROSSCHECK_PHOTOGRAPHS=0    skip it
if [ "${CROSSCHECK_PHOTOGRAPHS:-1}" != 0 ]; then
    if [ -x "$BIN" ] && "$BIN" photograph --help >/dev/null 2>&1; then
        step "path-model fits of photographs of the Mitsuba 3 fixtures"
        "$PY" -m sssfit_xc.fit_photographs --bin "$BIN" --out "$OUT/photographs" || FAILED+=("fit_photographs")
    else
        echo
        echo "SKIP: photograph fits: '$BIN photograph --help' failed (no 'photograph' subcommand)."
    fi
fi
# ---- end of the photograph fits -------------------------------------------------------------------

# ---- A camera image located and measured (issue 30) ------------------------------------------------
# The fixtures m4 and m5 (Mitsuba 3: a sphere off-centre in a larger frame, orthographic and through a
# pinhole aimed past it): `sssfit locate` finds it (centre within 0.2 px, extent or distance within 0.3%),
# crops it and writes the scene and the fit mask; the path model measures sigma_a and sigma_s within 3%
# (sssfit_xc/fit_located.py). About 80 s on 2 cores.
#   CROSSCHECK_LOCATED=0        skip it
#   CROSSCHECK_LOCATED_BASELINE=1  also fit with the fixtures' own scenes, for comparison (about 85 s)
if [ "${CROSSCHECK_LOCATED:-1}" != 0 ]; then
    if [ -x "$BIN" ] && "$BIN" locate --help >/dev/null 2>&1; then
        step "camera images located and fitted (Mitsuba 3 fixtures m4, m5)"
        LOCATED_ARGS=()
        if [ "${CROSSCHECK_LOCATED_BASELINE:-0}" = 1 ]; then LOCATED_ARGS=(--baseline); fi
        "$PY" -m sssfit_xc.fit_located --bin "$BIN" --out "$OUT/located" "${LOCATED_ARGS[@]}" \
            || FAILED+=("fit_located")
    else
        echo
        echo "SKIP: located fit: '$BIN locate --help' failed (no 'locate' subcommand)."
    fi
fi
# ---- end of the located fit -----------------------------------------------------------------------

echo
echo "crosscheck: $((SECONDS - T0)) s; outputs in $OUT"
if [ "${#FAILED[@]}" -gt 0 ]; then
    echo "crosscheck: FAILED: ${FAILED[*]}"
    exit 1
fi
if [ "$HAVE_RUST" = 1 ]; then
    echo "crosscheck: OK (Rust, JAX and Dr.Jit agree)"
else
    echo "crosscheck: OK (JAX and Dr.Jit; Rust comparison skipped)"
fi
