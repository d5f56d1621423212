#!/usr/bin/env bash
# Compares every JSON output of two scripts/tool_outputs.sh runs (OLD, NEW) as data with
# scripts/compare_json.py, leaving out only the timing fields of each report (named below).
#   bash scripts/compare_outputs.sh OLD_DIR NEW_DIR
set -uo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
OLD="$1"; NEW="$2"
status=0
compare() {  # compare FILE [IGNORE_REGEX]
  local file="$1" ignore="${2:-}"
  if [ ! -f "$OLD/$file" ] || [ ! -f "$NEW/$file" ]; then
    echo "missing: $file"; status=1; return
  fi
  python3 "$HERE/compare_json.py" "$OLD/$file" "$NEW/$file" ${ignore:+--ignore "$ignore"} | tail -1 || status=1
  python3 "$HERE/compare_json.py" "$OLD/$file" "$NEW/$file" ${ignore:+--ignore "$ignore"} > /dev/null || status=1
}
POLICY_TIMES='^/ms_per_frame/|^/stage_ms/[^/]+/[^/]+/[^/]+/(median|p95)$|^/emloc_loop/by_k/[^/]+/latency_ms/(median|p95)$'
compare map_info.out
compare pdr.json
compare pdr.out
compare ranking.json '/ms_per_scan/(wifi|magnetic|product)$'
compare ranking_calibrate.json '/ms_per_scan/(wifi|magnetic|product)$'
compare colocation.json '^/seconds/(link_search|pose_graph)$'
compare simcal.json
compare simcal.out
compare sidechannel_seed1.json
compare sidechannel_seed2.json
compare visual.json '(/ms(/|$)|ms_per_query$|speedup_)'
compare bowcal.json '(vocab_build_s|sift_ms_per_image_median|assign_ms_per_query_median|score_ms_per_query_median)$'
compare bowcal.out '(vocab_build_s|sift_ms_per_image_median|assign_ms_per_query_median|score_ms_per_query_median)$'
compare mapping.json
compare scale.json '/(ms_per_frame|median_ms|p95_ms|ms_per_frame_after_init|median_ms_after_init|cpu_ms_per_frame|cpu_ms_per_frame_after_init|first_frame_ms|rss_mb|current_rss_mb|sidechannel_ms_per_frame|matching_ransac_ms_per_frame|setup_s)$'
compare policy_synthetic.json "$POLICY_TIMES"
compare policy_real.json "$POLICY_TIMES"
exit $status
