#!/usr/bin/env bash
# Screenshots of the real window under Xvfb, and the frame times while a trial is tracked.
# Needs xvfb, imagemagick (import) and xdotool. Usage:
#   docs/screenshots/take.sh target/debug/sagitta SESSION.sagitta.json [OUT_DIR]
# SESSION should have one trial with its landmarks and patches placed. The frame times (median
# and worst interval between frames while the job runs) are appended to $OUT_DIR/frame-times.txt.
set -euo pipefail
bin=$(realpath "$1")
session=$(realpath "$2")
out=$(realpath -m "${3:-docs/screenshots}")
mkdir -p "$out"
rm -f "$session.autosave.json"   # a recovery question would cover the screens
work=$(mktemp -d)
Xvfb :99 -screen 0 1280x800x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $app $xvfb 2>/dev/null || true; rm -rf "$work"' EXIT
sleep 1
export DISPLAY=:99 XDG_RUNTIME_DIR="$work" XDG_DATA_HOME="$work" HOME="$work"
SAGITTA_SESSION="$session" SAGITTA_FRAME_TIMES="$out/frame-times.txt" "$bin" &
app=$!
sleep 5
win=$(xdotool search --name '^Sagitta$' | head -1)
xdotool windowfocus --sync "$win" || true
shot() { import -display :99 -window root "$out/$1.png"; }
key() { xdotool key "$1"; sleep "${2:-1.5}"; }
click() { xdotool mousemove "$1" "$2" click 1; sleep 1; }
zoom_in() { xdotool mousemove "$1" "$2"; for _ in 1 2 3; do xdotool click 4; sleep 0.3; done; }
shot 02-session
key ctrl+2 3; shot 03-reference-fit
# Positions below are for the 1280x800 window and the demo session's subject.
click 1036 306                      # Suggest patches
zoom_in 795 560; xdotool mousemove 760 600; sleep 1; shot 04-reference-patches
# The frame-time log gets a line when the job ends: count its lines before starting it.
lines=$(wc -l < "$out/frame-times.txt" 2>/dev/null || echo 0)
key ctrl+3; key ctrl+t 4; shot 05-tracking
# Wait for the job's frame-time line.
for _ in $(seq 1 120); do
  now=$(wc -l < "$out/frame-times.txt" 2>/dev/null || echo 0)
  [ "$now" -gt "$lines" ] && break
  sleep 1
done
sleep 1; shot 06-tracking-done
key ctrl+4 2; key Home 1
for _ in 1 2 3 4 5 6; do click 357 58; done   # ">>": 10 frames on, to frame 60
sleep 2; zoom_in 795 560; xdotool mousemove 760 600; sleep 2; shot 07-review
key ctrl+5 3; xdotool mousemove 560 180; sleep 1; shot 08-curves
tail -1 "$out/frame-times.txt"
