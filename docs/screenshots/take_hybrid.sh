#!/usr/bin/env bash
# The review screen of a hybrid trial with its "Garments and skeleton" overlay, under Xvfb:
# a walker in white underwear and ankle socks rendered by synth_trial (near arm over the
# underwear, sensor noise σ 2), tracked, shown on frame 50 (swing). Needs xvfb, imagemagick
# (import) and xdotool. Usage:
#   docs/screenshots/take_hybrid.sh target/debug/sagitta target/debug/examples/synth_trial [OUT_DIR]
# OUT_DIR defaults to docs/screenshots/demo. The click positions are for the 1280x800 window.
set -euo pipefail
bin=$(realpath "$1")
synth=$(realpath "$2")
here=$(cd "$(dirname "$0")/../.." && pwd)
out=$(realpath -m "${3:-$here/docs/screenshots/demo}")
mkdir -p "$out"
work=$(mktemp -d)
"$synth" "$work/hybrid" --protocol hybrid --arm --noise 2
Xvfb :98 -screen 0 1280x800x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $app $xvfb 2>/dev/null || true; rm -rf "$work"' EXIT
sleep 1
export DISPLAY=:98 XDG_RUNTIME_DIR="$work" XDG_DATA_HOME="$work" HOME="$work"
SAGITTA_SESSION="$work/hybrid/synth.sagitta.json" "$bin" &
app=$!
sleep 6
win=$(xdotool search --name '^Sagitta$' | head -1)
xdotool windowfocus --sync "$win" || true
click() { xdotool mousemove "$1" "$2" click 1; sleep "${3:-1}"; }
xdotool key ctrl+3; sleep 1.5
xdotool key ctrl+t; sleep 10                       # track the trial (90 frames)
xdotool key ctrl+4; sleep 2
click 219 58                                       # first frame
for _ in 1 2 3 4 5; do click 357 58 0.5; done      # ">>" five times: frame 50
click 968 140 6                                    # Garments and skeleton (and wait for the job)
xdotool mousemove 1270 790; sleep 0.5
import -display :98 -window root "$out/12-review-hybrid.png"
