#!/usr/bin/env bash
# Score one synthetic capture as each delivery a user brings (docs/studio.md): the render as
# PNG, and delivered again as JPEG q80 and H.264 at 3 Mbit/s (clothcap.synth.delivery.redeliver);
# each measured by `clothcap pattern measure`, then acquired on fresh copies per frame
# (--tracking off), tracked (--tracking on) and by the paper's method (--method paper), and
# scored by benchmarks/real_camera_figures.py; one line per run with its acquire user CPU s.
#
#   benchmarks/score_deliveries.sh SRC OUT      (run from the repository, .venv made)
set -euo pipefail
SRC=$1
OUT=$2
BIN=${BIN:-.venv/bin}
mkdir -p "$OUT"
"$BIN/python" - "$SRC" "$OUT" <<'PY'
import sys
from pathlib import Path
from clothcap.synth.delivery import redeliver
src, out = Path(sys.argv[1]), Path(sys.argv[2])
for name, kw in (("jpeg", {"jpeg_quality": 80}), ("mp4", {"video_bitrate": 3_000_000})):
    if not (out / name / "capture.toml").exists():
        redeliver(src, out / name, **kw)
PY
[ -e "$OUT/png" ] || cp -r "$SRC" "$OUT/png"
INPUTS="calibration.toml capture.toml flat footage pattern.json truth"
for d in png jpeg mp4; do
  "$BIN/clothcap" pattern measure "$OUT/$d" > "$OUT/$d.measure.log" 2>&1
  for run in perframe tracked paper; do
    R=$OUT/$d-$run
    rm -rf "$R" && mkdir -p "$R"
    for x in $INPUTS; do cp -r "$OUT/$d/$x" "$R/"; done
    case $run in
      perframe) A=(--tracking off) ;;
      tracked) A=(--tracking on) ;;
      paper) A=(--method paper) ;;
    esac
    /usr/bin/time -f "%U" -o "$R.cpu" "$BIN/clothcap" acquire "$R" "${A[@]}" --workers 1 > "$R.log" 2>&1 \
      || echo "FAIL $R (see $R.log)"
    echo "$d $run $("$BIN/python" benchmarks/real_camera_figures.py "$R" | tail -1) cpu $(cat "$R.cpu")"
  done
done
