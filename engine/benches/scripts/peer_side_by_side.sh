#!/usr/bin/env bash
# Side-by-side: the peer (OpenCV/skimage) and Sagitta on the same rendered frames, same patches,
# 2 threads, alternating, 3 rounds. Usage: peer_side_by_side.sh DIR... (each from synth_trial)
# ENGINE_ARGS=--as-run: the patches sagitta run tracks (with the program's backups), given to
# the peer too.
set -euo pipefail
P=${PY:-/tmp/peer-venv/bin/python}
PEER=${PEER:-../shared/peer/peer_bench.py}
ENGINE=${ENGINE:-target/release/examples/peer_compare}
ENGINE_ARGS=${ENGINE_ARGS:-}
for dir in "$@"; do
  first=$(python3 -c "import json;t=json.load(open('$dir/synth.sagitta.json'))['trials'][0];print(t['frame_range'][0])")
  last=$(python3 -c "import json;t=json.load(open('$dir/synth.sagitta.json'))['trials'][0];print(t['frame_range'][1])")
  n=$((last - first + 1))
  ours=$($ENGINE $dir/synth.sagitta.json --repeats 1 $ENGINE_ARGS)
  patches=$(echo "$ours" | python3 -c "import json,sys;print(json.load(sys.stdin)['peer_patches'])")
  for round in 1 2 3; do
    ours=$($ENGINE $dir/synth.sagitta.json --repeats 1 $ENGINE_ARGS)
    echo "ours  $dir round $round: $ours"
    $P $PEER $dir/frames --start $first --frames $n --threads 2 --patches "$patches" --quiet \
      --no-skimage-extras --json-out /tmp/peer_$(basename $dir)_$round.json > /dev/null 2>&1
    python3 - "$dir" "$round" <<'PY'
import json, sys, os
d, r = sys.argv[1], sys.argv[2]
j = json.load(open('/tmp/peer_%s_%s.json' % (os.path.basename(d), r)))
st, pl = j['stages'], j['pipelines']
print('peer  %s round %s: mog %.3f ms, mog2 %.3f ms, ncc_track %.3f ms, markerless_mog %.3f ms (%.1f fps), markerless_mog2 %.3f ms (%.1f fps), n %d' % (
    d, r, st['mog']['ms_median'], st['mog2']['ms_median'], st['ncc_track']['ms_median'],
    pl['markerless_mog']['ms_median'], pl['markerless_mog']['fps'],
    pl['markerless_mog2']['ms_median'], pl['markerless_mog2']['fps'], st['ncc_track']['n']))
PY
  done
done
