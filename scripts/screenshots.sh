#!/usr/bin/env bash
# `make screenshots`: regenerate docs/img/view_{demo,repair,compare}.png and view_live.png.
#
# 1. installs Debian's chromium and npm playwright-core when missing (scratch dir
#    .cache/screenshots, not committed);
# 2. writes the logs (kflog record / kflog improve when they exist, else synthetic
#    sessions written with LogWriter) and, per view, what the viewer must hold
#    (scripts/screenshot_logs.py --expect: every entity, each timeline's range);
# 3. serves each view with `kflog view --web` (Rerun's web viewer from the pip package, on
#    localhost, no network) and drives headless /usr/bin/chromium with playwright-core
#    (scripts/screenshots.mjs): the picture is taken once the viewer holds all of the data,
#    every panel shows some and the page has stopped changing; otherwise the script names
#    the panels that are not ready, leaves docs/img/view_VIEW.png as it was, writes what the
#    page showed to .cache/screenshots/view_VIEW.failed.png and exits 1;
# 4. takes view_live.png from a running `kflog record --live serve`
#    (scripts/screenshot_live.sh).
#
# Environment: SYNTHETIC=1 uses the synthetic sessions (quick); KEEP_LOGS=1 reuses the logs
# already in the scratch dir; VIEWS (default "demo repair compare") picks the views;
# SKIP_LIVE=1 skips view_live.png; TIMEOUT_S (default 600) is how
# long each view may take to be ready; SCRATCH and OUT move the scratch dir and the images.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${PY:-$ROOT/.venv/bin/python}
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"  # this checkout's kflog, also for scripts/*.py
SCRATCH=${SCRATCH:-$ROOT/.cache/screenshots}
OUT=${OUT:-$ROOT/docs/img}
TIMEOUT_S=${TIMEOUT_S:-600}
mkdir -p "$SCRATCH" "$OUT"

if [ ! -x /usr/bin/chromium ]; then
    echo "screenshots: installing Debian's chromium"
    if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO=sudo; fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
if [ ! -d "$SCRATCH/node_modules/playwright-core" ]; then
    echo "screenshots: installing playwright-core into $SCRATCH"
    (cd "$SCRATCH" && { [ -f package.json ] || npm init -y >/dev/null; } \
        && npm install --silent --no-audit --no-fund playwright-core >/dev/null)
fi

if [ -n "${KEEP_LOGS:-}" ] && [ -f "$SCRATCH/demo.mcap" ] && [ -f "$SCRATCH/bo_pi2.mcap" ] \
        && [ -f "$SCRATCH/pi2_es_cov.mcap" ]; then
    echo "screenshots: reusing the logs in $SCRATCH"
else
    echo "screenshots: writing the logs"
    "$PY" scripts/screenshot_logs.py "$SCRATCH" ${SYNTHETIC:+--synthetic}
fi
declare -A LOGS=(
    [demo]="$SCRATCH/demo.mcap"
    [repair]="$SCRATCH/bo_pi2.mcap"
    [compare]="$SCRATCH/bo_pi2.mcap $SCRATCH/pi2_es_cov.mcap"
)

# ES modules resolve packages next to the script, so run a copy from the scratch dir.
cp scripts/screenshots.mjs "$SCRATCH/screenshots.mjs"
pid=""
trap '[ -n "$pid" ] && kill "$pid" 2>/dev/null || true' EXIT
for view in ${VIEWS:-demo repair compare}; do
    start=$SECONDS
    # shellcheck disable=SC2086  # LOGS holds several paths
    "$PY" scripts/screenshot_logs.py --expect "$SCRATCH/expect_$view.json" ${LOGS[$view]}
    web=$((9190 + RANDOM % 400)); grpc=$((web + 400))
    log=$SCRATCH/view_$view.log
    : >"$log"  # before the server starts, so no address of an earlier run is read
    # shellcheck disable=SC2086
    "$PY" -m kflog view ${LOGS[$view]} --web --web-port "$web" --grpc-port "$grpc" \
        --serve-seconds $((TIMEOUT_S + 300)) >"$log" 2>&1 &
    pid=$!
    url=""
    for _ in $(seq 300); do
        url=$(sed -n 's/^web viewer: \(http[^ ]*\).*/\1/p' "$log")
        [ -n "$url" ] && break
        kill -0 "$pid" 2>/dev/null || { cat "$log" >&2; exit 1; }
        sleep 0.2
    done
    [ -n "$url" ] || { echo "screenshots: kflog view printed no address" >&2; cat "$log" >&2; exit 1; }
    rm -f "$SCRATCH/view_$view.failed.png"
    if ! node "$SCRATCH/screenshots.mjs" "$url" "$SCRATCH/view_$view.png" \
            --timeout "$TIMEOUT_S" --expect "$SCRATCH/expect_$view.json"; then
        echo "screenshots: view_$view.png not taken: a panel of the $view view had no data" \
            "after $TIMEOUT_S s (see above; raise TIMEOUT_S on a loaded machine)" >&2
        exit 1
    fi
    mv "$SCRATCH/view_$view.png" "$OUT/view_$view.png"
    kill "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
    pid=""
    echo "screenshots: wrote $OUT/view_$view.png in $((SECONDS - start)) s"
done
if [ -z "${SKIP_LIVE:-}" ]; then
    PY=$PY SCRATCH=$SCRATCH OUT=$OUT TIMEOUT_S=$TIMEOUT_S bash scripts/screenshot_live.sh
fi
echo "screenshots: done"
