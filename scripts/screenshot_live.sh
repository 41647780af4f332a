#!/usr/bin/env bash
# Mid-run screenshot of a live session: docs/img/view_live.png (the last step of
# `make screenshots`; on its own after that has installed chromium and playwright-core).
#
# Starts `kflog record --live serve` (the web viewer served on localhost while the
# demonstrations are recorded), points headless chromium at the printed address while the
# recording is still running (scripts/screenshots.mjs: the picture is taken once every panel
# shows data; there is no final state to wait for, so it does not wait for the page to stop
# changing), checks that the recording had not finished when the picture was taken, and
# stops the recording (more demonstrations than it needs, so that a slow viewer still sees
# it running; the scratch demonstrations are thrown away).
#
# Environment: DEMOS (default 100), WIDTH x HEIGHT of the camera (default 160 x 120: a
# software-rendered viewer on a loaded machine falls minutes behind 320 x 240), TIMEOUT_S
# (how long the panels may take to show data, default 600), PY, SCRATCH and OUT as in
# scripts/screenshots.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${PY:-$ROOT/.venv/bin/python}
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"  # this checkout's kflog, also for scripts/*.py
SCRATCH=${SCRATCH:-$ROOT/.cache/screenshots}
OUT=${OUT:-$ROOT/docs/img}
TIMEOUT_S=${TIMEOUT_S:-600}
DEMOS=${DEMOS:-100}
WIDTH=${WIDTH:-160}
HEIGHT=${HEIGHT:-120}
[ -d "$SCRATCH/node_modules/playwright-core" ] || { echo "run scripts/screenshots.sh once first" >&2; exit 1; }
cp scripts/screenshots.mjs "$SCRATCH/screenshots.mjs"
rm -rf "$SCRATCH/live_demos" "$SCRATCH/view_live.failed.png"
log=$SCRATCH/live_record.log
start=$SECONDS
# at the lowest priority: the software-rendered viewer gets the CPU first, so that it sees the
# first demonstrations before the recording has gone far (a viewer that falls minutes behind
# ingests one 3D tab per log, and Rerun 0.41's web viewer has crashed doing so)
nice -n 19 "$PY" -m kflog record --task close-box-1 --demos "$DEMOS" --seed 0 --width "$WIDTH" \
    --height "$HEIGHT" --out "$SCRATCH/live_demos" --live serve --live-linger 5 >"$log" 2>&1 &
pid=$!
trap 'kill "$pid" 2>/dev/null || true' EXIT
url=""
for _ in $(seq 300); do
    url=$(sed -n 's/^live: web viewer at \(http[^ ]*\).*/\1/p' "$log")
    [ -n "$url" ] && break
    kill -0 "$pid" 2>/dev/null || { cat "$log" >&2; exit 1; }
    sleep 0.2
done
[ -n "$url" ] || { echo "screenshot_live: no address printed" >&2; cat "$log" >&2; exit 1; }
if ! node "$SCRATCH/screenshots.mjs" "$url" "$SCRATCH/view_live.png" --timeout "$TIMEOUT_S" \
        --settle 0; then
    echo "screenshot_live: view_live.png not taken: a panel had no data (see above)" >&2
    exit 1
fi
if grep -q "run done" "$log"; then
    echo "screenshot_live: the recording had finished before the screenshot; raise DEMOS" >&2
    exit 1
fi
n=$(find "$SCRATCH/live_demos" -name '*.mcap' 2>/dev/null | wc -l)
mv "$SCRATCH/view_live.png" "$OUT/view_live.png"
echo "screenshot_live: wrote $OUT/view_live.png with $n of $DEMOS demonstrations recorded" \
    "in $((SECONDS - start)) s"
kill "$pid" 2>/dev/null || true
wait "$pid" 2>/dev/null || true
