#!/usr/bin/env bash
# Runs every emloc_eval / emloc_map command that writes JSON on fixed inputs and keeps the
# outputs, so two builds can be compared (scripts/compare_json.py): the bundled reports'
# commands, `emloc_eval sidechannel` on site1/F3 at seeds 1 and 2, and each other subcommand on
# real data. Needs ../shared/data; the full set takes about an hour on 2 cores.
#
#   bash scripts/tool_outputs.sh BIN_DIR OUT_DIR [quick|full]
#
# quick leaves out the two policy reports and the scale runs (the slow ones).
set -uo pipefail
ROOT="${EMLOC_ROOT:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)}"
BIN="$(cd "$1" && pwd)"
OUT="$(mkdir -p "$2" && cd "$2" && pwd)"
MODE="${3:-full}"
DATA="$ROOT/../shared/data"
cd "$ROOT"
export QT_QPA_PLATFORM=offscreen

run() {  # run NAME COMMAND...: stdout to NAME.out, stderr to NAME.log, seconds to NAME.time
  local name="$1"; shift
  local start=$SECONDS
  "$@" > "$OUT/$name.out" 2> "$OUT/$name.log"
  local rc=$?
  echo "$((SECONDS - start)) s, exit $rc" > "$OUT/$name.time"
  echo "[tool_outputs] $name: exit $rc in $((SECONDS - start)) s"
}

F3="$DATA/ilc/site1/F3"
SAMPLE_MAP=data/sample/corridor_floor1/corridor_map.emloc
run map_info "$BIN/emloc_map" info "$SAMPLE_MAP" --json
run pdr "$BIN/emloc_eval" pdr --floor "$F3" --json "$OUT/pdr.json"
run ranking "$BIN/emloc_eval" ranking --floor "$F3" --json "$OUT/ranking.json"
run ranking_calibrate "$BIN/emloc_eval" ranking --floor "$F3" --json "$OUT/ranking_calibrate.json" --calibrate
run colocation "$BIN/emloc_eval" colocation --floor "$F3" --json "$OUT/colocation.json"
run simcal "$BIN/emloc_eval" simcal --floor "$F3" --json "$OUT/simcal.json"
run sidechannel_seed1 "$BIN/emloc_eval" sidechannel --floor "$F3" --json "$OUT/sidechannel_seed1.json" --seed 1
run sidechannel_seed2 "$BIN/emloc_eval" sidechannel --floor "$F3" --json "$OUT/sidechannel_seed2.json" --seed 2
run visual "$BIN/emloc_eval" visual --map "$SAMPLE_MAP" --queries data/sample/corridor_floor1 \
    --reference data/sample/corridor_floor1/reference --json "$OUT/visual.json"
run bowcal "$BIN/emloc_eval" bowcal --images "$DATA/corridor/floor1" --json "$OUT/bowcal.json" \
    --max-frames 60 --vocab-size 64 --vocab-frames 10 --max-features 200 --image-size 320
# A map of the bundled templeRing views, built once and shared by both runs:
#   emloc_map build --images data/sample/templeRing --workspace OUT/../temple_ws --out OUT/../temple.emap
if [ -f "$OUT/../temple.emap" ]; then
  run mapping "$BIN/emloc_eval" mapping --map "$OUT/../temple.emap" --images data/sample/templeRing \
      --gt-middlebury "$DATA/middlebury/templeRing/templeR_par.txt" --json "$OUT/mapping.json"
fi
if [ "$MODE" = full ]; then
  run scale "$BIN/emloc_eval" scale --nodes 100,1000,10000,100000 --frames 300 --exhaustive-frames 4 \
      --work "$OUT/../scale_work" --json "$OUT/scale.json"
  run policy_synthetic "$BIN/emloc_eval" policy --synthetic 1000 --frames 150 --exhaustive-global \
      --out "$OUT/policy_synthetic" --json "$OUT/policy_synthetic.json"
  run policy_real "$BIN/emloc_eval" policy --images "$DATA/corridor/floor1" --map "$SAMPLE_MAP" \
      --reference "$DATA/corridor/floor1_reference/sparse" --exhaustive-global \
      --out "$OUT/policy_real" --json "$OUT/policy_real.json"
fi
