#!/usr/bin/env bash
# Frame times of the real window under Xvfb while tracking runs: the bundled demo's trial
# copied COPIES times into one session (so the job lasts long enough to measure), tracked
# with "Track all trials" (Ctrl+Shift+T). Needs xvfb and xdotool. Usage:
#   docs/screenshots/frame_times.sh target/release/sagitta [COPIES] [OUT_FILE]
# Appends two lines to OUT_FILE (default: frame-times.txt here): the idle baseline and the
# intervals while the job ran, each with the time spent building the UI (logic + ui).
# SCREEN (default 1280x800x24) sets the virtual screen. Xvfb has no GPU: eframe's glow backend renders with Mesa's llvmpipe (software GL).
set -euo pipefail
bin=$(realpath "$1")
copies=${2:-8}
out=$(realpath -m "${3:-frame-times.txt}")
here=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
mkdir -p "$work/demo"
cp "$here"/assets/demo/{walk.mp4,reference.csv} "$work/demo/"
python3 - "$here/assets/demo/demo.sagitta.json" "$work/demo/demo.sagitta.json" "$copies" <<'PY'
import json, sys
src, dst, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
s = json.load(open(src))
t = s["trials"][0]
s["trials"] = [dict(t, name=f"{t['name']}_{k + 1}") for k in range(n)]
json.dump(s, open(dst, "w"), indent=1)
PY
Xvfb :98 -screen 0 "${SCREEN:-1280x800x24}" >/dev/null 2>&1 &
xvfb=$!
trap 'kill $app $xvfb 2>/dev/null || true; rm -rf "$work"' EXIT
sleep 1
export DISPLAY=:98 XDG_RUNTIME_DIR="$work" XDG_DATA_HOME="$work" HOME="$work"
log="$work/frame-times.txt"
SAGITTA_SESSION="$work/demo/demo.sagitta.json" SAGITTA_FRAME_TIMES="$log" "$bin" &
app=$!
sleep 6
win=$(xdotool search --name '^Sagitta$' | head -1)
xdotool windowfocus --sync "$win" || true
xdotool key ctrl+3
sleep 3
xdotool key ctrl+shift+t
for _ in $(seq 1 600); do
  grep -q "while tracking" "$log" 2>/dev/null && break
  sleep 0.5
done
glxinfo -B 2>/dev/null | grep -i "renderer string" || echo "renderer: (glxinfo not installed)"
echo "$copies trials of the demo (110 frames each, 1152x540)"
cat "$log"
cat "$log" >> "$out"
