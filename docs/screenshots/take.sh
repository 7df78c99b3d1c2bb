#!/usr/bin/env bash
# Screenshots of the real window under Xvfb on the bundled demo (assets/demo, copied to a
# scratch folder first), and the frame times while its trial is tracked. Needs xvfb,
# imagemagick (import) and xdotool. Usage:
#   docs/screenshots/take.sh target/release/sagitta [OUT_DIR]
# OUT_DIR defaults to docs/screenshots/demo. The frame times (median and worst interval
# between frames while the job runs) are appended to $OUT_DIR/frame-times.txt. Last come the
# start screen (01) and the offer to recover an autosave (09).
# The click positions are for the 1280x800 window and the demo's frames 74 and 50.
set -euo pipefail
bin=$(realpath "$1")
here=$(cd "$(dirname "$0")/../.." && pwd)
out=$(realpath -m "${2:-$here/docs/screenshots/demo}")
mkdir -p "$out"
work=$(mktemp -d)
mkdir -p "$work/demo"
cp "$here"/assets/demo/{demo.sagitta.json,walk.mp4,reference.csv} "$work/demo/"
Xvfb :99 -screen 0 1280x800x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $app $xvfb 2>/dev/null || true; rm -rf "$work"' EXIT
sleep 1
export DISPLAY=:99 XDG_RUNTIME_DIR="$work" XDG_DATA_HOME="$work" HOME="$work"
SAGITTA_SESSION="$work/demo/demo.sagitta.json" SAGITTA_FRAME_TIMES="$out/frame-times.txt" "$bin" &
app=$!
sleep 6
win=$(xdotool search --name '^Sagitta$' | head -1)
xdotool windowfocus --sync "$win" || true
shot() { xdotool mousemove "${2:-1270}" "${3:-790}"; sleep 0.5; import -display :99 -window root "$out/$1.png"; }
key() { xdotool key "$1"; sleep "${2:-1.5}"; }
click() { xdotool mousemove "$1" "$2" click 1; sleep "${3:-1}"; }
wheel_in() { xdotool mousemove "$1" "$2"; for _ in $(seq 1 "$3"); do xdotool click 4; sleep 0.3; done; sleep 1; }
drag() { xdotool mousemove "$1" "$2"; sleep 0.3; xdotool mousedown 1
  for k in 1 2 3 4 5 6; do xdotool mousemove $(( $1 + ($3 - $1) * k / 6 )) $(( $2 + ($4 - $2) * k / 6 )); sleep 0.15; done
  xdotool mouseup 1; sleep 1; }

shot 02-session
key ctrl+2 4; shot 03-reference-fit
click 976 177 45                    # Show the segmentation mask (and wait for the job)
shot 10-reference-mask
click 976 177                       # mask off again
wheel_in 530 470 3; shot 04-reference-patches 560 520
# The frame-time log gets a line when the job ends: count its lines before starting it.
lines=$(wc -l < "$out/frame-times.txt" 2>/dev/null || echo 0)
key ctrl+3; xdotool key ctrl+t; sleep 3; shot 05-tracking
for _ in $(seq 1 240); do
  now=$(wc -l < "$out/frame-times.txt" 2>/dev/null || echo 0)
  [ "$now" -gt $((lines + 1)) ] && break
  sleep 0.5
done
sleep 1; shot 06-tracking-done
key ctrl+4 2; click 219 58                          # first frame
for _ in 1 2 3 4 5; do click 357 58 0.5; done       # ">>" five times: frame 50, a flagged one
sleep 3; shot 07-review
# The thigh's distal end (LE) dragged 25 px back: the segment turns about GT, its patches
# become corrections and the corrected angles are listed.
wheel_in 393 384 2; drag 389 425 364 425; shot 11-review-axis-corrected
key ctrl+5 3; shot 08-curves 560 180
tail -1 "$out/frame-times.txt"
# The start screen (no session given), then the recovery offer of an autosave newer than
# its session.
kill $app; wait $app 2>/dev/null || true
"$bin" & app=$!
sleep 5; shot 01-start
kill $app; wait $app 2>/dev/null || true
cp "$work/demo/demo.sagitta.json" "$work/demo/demo.sagitta.json.autosave.json"
touch -d '+1 minute' "$work/demo/demo.sagitta.json.autosave.json"
SAGITTA_SESSION="$work/demo/demo.sagitta.json" "$bin" & app=$!
sleep 5; shot 09-recovery
