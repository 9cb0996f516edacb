#!/usr/bin/env bash
# Render the example tasks' recordings in the real Rerun viewer, headless, at their
# default view, and save screenshots into docs/screenshots/ (not run by CI: it needs
# Debian packages and takes about a minute per recording).
#
#   apt-get install -y xvfb mesa-vulkan-drivers x11-utils xdotool imagemagick
#   scripts/screenshots.sh [TASK.yaml | RUN/recording.rrd ...]   # default: bolt_pulling, insertion_3d
#
# A task is run with `gcss optimize` into a temporary folder first; a .rrd is shown as is
# (its screenshot is named after its folder).
#
# Environment: PYTHON (default .venv/bin/python), WAIT (seconds the viewer gets to load
# and draw, default 40), OUT (default docs/screenshots), KEEP=1 keeps the run folders.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-.venv/bin/python}
WAIT=${WAIT:-40}
OUT=${OUT:-docs/screenshots}
TASKS=("$@")
[ ${#TASKS[@]} -gt 0 ] || TASKS=(tasks/bolt_pulling.yaml tasks/insertion_3d.yaml)
for tool in Xvfb xdotool import; do
  command -v "$tool" >/dev/null || { echo "missing $tool: apt-get install -y xvfb mesa-vulkan-drivers x11-utils xdotool imagemagick" >&2; exit 2; }
done
RERUN=$("$PYTHON" -c 'import rerun_cli, pathlib; print(pathlib.Path(rerun_cli.__file__).parent / "rerun")')
mkdir -p "$OUT"
WORK=$(mktemp -d)
DISPLAY_NUM=:$((90 + RANDOM % 9))
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  [ "${KEEP:-0}" = 1 ] && echo "run folders kept in $WORK" || rm -rf "$WORK"
}
trap cleanup EXIT
# Composite off: with it on, every capture of the root window is black
Xvfb "$DISPLAY_NUM" -screen 0 1920x1080x24 -extension Composite >/dev/null 2>&1 &
PIDS+=($!)
sleep 2
for task in "${TASKS[@]}"; do
  if [[ "$task" == *.rrd ]]; then
    rrd=$task
    stem=$(basename "$(dirname "$task")")
  else
    stem=$(basename "$task" .yaml)
    rrd="$WORK/$stem/recording.rrd"
    PYTHONPATH=$PWD "$PYTHON" -m gcss_cli.cli optimize "$task" -o "$WORK/$stem" -q --no-plots || [ $? -eq 1 ]
  fi
  # the viewer binary itself (one process to stop); software Vulkan (the GL backend cannot draw here)
  DISPLAY=$DISPLAY_NUM WGPU_BACKEND=vulkan VK_ICD_FILENAMES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json \
    XDG_RUNTIME_DIR=$(mktemp -d) "$RERUN" "$rrd" >"$WORK/$stem.viewer.log" 2>&1 &
  viewer=$!
  PIDS+=($viewer)
  for _ in $(seq 30); do
    win=$(DISPLAY=$DISPLAY_NUM xdotool search --name rerun 2>/dev/null | head -1 || true)
    [ -n "$win" ] && break
    sleep 1
  done
  [ -n "$win" ] || { echo "no viewer window for $rrd (see $WORK/$stem.viewer.log)" >&2; exit 1; }
  DISPLAY=$DISPLAY_NUM xdotool windowmove "$win" 0 0 windowsize "$win" 1920 1080
  sleep "$WAIT"
  DISPLAY=$DISPLAY_NUM import -window root "$OUT/$stem.png"
  echo "wrote $OUT/$stem.png"
  kill "$viewer" 2>/dev/null || true
  wait "$viewer" 2>/dev/null || true
done
