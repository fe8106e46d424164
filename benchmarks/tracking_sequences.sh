#!/usr/bin/env bash
# Per-frame against tracked identification over a sequence at 24 and 12 fps
# (docs/reliability.md, "Tracking through time"): SRC measured, acquired on fresh copies with
# --tracking off|on [--frames 0:N:2], every frame scored against the ground truth
# (benchmarks/sequence_scores.py: recovered of visible, median / worst frame, mislabelled
# with the first and last quarter's counts); the acquire user CPU s of each run.
#
#   benchmarks/tracking_sequences.sh SRC OUT    (run from the repository, .venv made)
set -euo pipefail
SRC=$1
OUT=$2
BIN=${BIN:-.venv/bin}
N=$("$BIN/python" -c "import sys; from clothcap.store.capture import open_capture; print(len(open_capture(sys.argv[1]).info.frames))" "$SRC")
mkdir -p "$OUT"
"$BIN/clothcap" pattern measure "$SRC" > "$OUT/measure.log" 2>&1
for run in pf24 tr24 pf12 tr12; do
  R=$OUT/$run
  rm -rf "$R" && mkdir -p "$R"
  for x in calibration.toml capture.toml flat footage pattern.json truth; do cp -r "$SRC/$x" "$R/"; done
  case $run in
    pf24) A=(--tracking off) ;;
    tr24) A=(--tracking on) ;;
    pf12) A=(--tracking off --frames "0:$N:2") ;;
    tr12) A=(--tracking on --frames "0:$N:2") ;;
  esac
  /usr/bin/time -f "%U" -o "$R.cpu" "$BIN/clothcap" acquire "$R" "${A[@]}" --workers 1 > "$R.log" 2>&1
  echo "$run cpu $(cat "$R.cpu")"
done
"$BIN/python" benchmarks/sequence_scores.py "$OUT/pf24" "$OUT/tr24" "$OUT/pf12" "$OUT/tr12"
