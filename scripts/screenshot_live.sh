#!/usr/bin/env bash
# Mid-run screenshot of a live session: docs/img/view_live.png.
#
# Starts `kflog record --live serve` (the web viewer served on localhost while the
# demonstrations are recorded), points headless chromium at the printed address while the
# recording is still running (scripts/screenshots.mjs; see scripts/screenshots.sh for the
# chromium + playwright-core set-up), and checks that the recording had not finished when
# the picture was taken.
#
# Environment: DEMOS (default 12), WAIT_S (seconds the viewer gets to render, default 25),
# SCRATCH and OUT as in scripts/screenshots.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
SCRATCH=${SCRATCH:-$ROOT/.cache/screenshots}
OUT=${OUT:-$ROOT/docs/img}
WAIT_S=${WAIT_S:-25}
DEMOS=${DEMOS:-12}
[ -d "$SCRATCH/node_modules/playwright-core" ] || { echo "run scripts/screenshots.sh once first" >&2; exit 1; }
cp scripts/screenshots.mjs "$SCRATCH/screenshots.mjs"
rm -rf "$SCRATCH/live_demos"
log=$SCRATCH/live_record.log
"$ROOT/.venv/bin/kflog" record --task close-box-1 --demos "$DEMOS" --seed 0 --width 320 \
    --height 240 --out "$SCRATCH/live_demos" --live serve --live-linger 5 >"$log" 2>&1 &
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
node "$SCRATCH/screenshots.mjs" "$url" "$OUT/view_live.png" "$WAIT_S"
if grep -q "run done" "$log"; then
    echo "screenshot_live: the recording had finished before the screenshot; raise DEMOS" >&2
    exit 1
fi
n=$(find "$SCRATCH/live_demos" -name '*.mcap' 2>/dev/null | wc -l)
echo "screenshot_live: wrote $OUT/view_live.png with $n of $DEMOS demonstrations recorded"
wait "$pid"
