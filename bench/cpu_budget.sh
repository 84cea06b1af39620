#!/usr/bin/env bash
# CPU budget of the per-sample chain (issue 11): instructions per sample on x86-64 (valgrind
# callgrind) and on aarch64 (qemu-user with the counting plugin bench/qemu_insn.c), for 3
# and 8 channels, and the estimated share of one Raspberry Pi 4 core (Cortex-A72) at 100 Hz.
#
#   bash bench/cpu_budget.sh            (after .ci/aarch64, which builds both binaries)
#
# Method. `wristemg bench latency` replays P1's `dynamic` pilot recording through
# Engine::process_sample on one thread: one warm-up pass, then --repeat timed passes. The
# whole program is counted twice, with --repeat 1 and --repeat 2; the difference is one pass
# over the recording, so loading the models, reading the file and printing cancel out, and
# the difference divided by the pass's samples is the cost of one sample: the input checks,
# both models' envelope, features, standardiser, PCA, KNN and tree, the controller, and the
# engine's two clock reads and latency record per sample. The watchdog is raised to 10 min:
# under valgrind or qemu on a busy machine a sample can arrive more than 100 ms late. Models: GR from P1's static holds
# (pilot), FE from grip-force v2, trained with the x86 binary, channels {2,5,8} or all 8.
# The pilot file is logged at about 100 Hz, so the chain computes on every sample: the
# figure is the cost of one 100 Hz chain step. (From a 200 Hz Myo stream the chain computes
# on every second sample and holds its estimate on the other; those cost far less.)
#
# PIPELINE=best bash bench/cpu_budget.sh counts the project's best pipelines instead (issue
# 15): GR `--pipeline best` (raw-signal features at 200 Hz, LDA) trained on the Myo data set's
# Female0, FE `--pipeline best` (rest/95th-percentile envelope, quadratic ridge) trained on
# grip-force v2, replayed on the Myo recording Male0/training0/classe_9.dat (996 samples at
# 200 Hz). The GR chain computes on every 200 Hz sample there, so the share below is for 200
# chain steps per second.
set -euo pipefail
cd "$(dirname "$0")/.."

TARGET=aarch64-unknown-linux-gnu
SYSROOT=/usr/aarch64-linux-gnu
X86=${X86:-target/release/wristemg}
ARM=${ARM:-target/aarch64/$TARGET/release/wristemg}
DATA=../shared/data
OUT=target/cpu-budget
mkdir -p "$OUT"

for b in "$X86" "$ARM"; do
  [ -x "$b" ] || { echo "error: $b missing: run .ci/aarch64 first (it builds both)" >&2; exit 1; }
done
command -v valgrind >/dev/null || { echo "error: valgrind missing (apt-get install valgrind)" >&2; exit 1; }
gcc -O2 -shared -fPIC -fvisibility=hidden -Wall -Wextra -Werror \
  -o "$OUT/libqemu_insn.so" bench/qemu_insn.c

PIPELINE=${PIPELINE:-paper}
case $PIPELINE in
  paper)
    replay=$(ls "$DATA"/wrist-effort-pilot/P1/*dynamic*.csv)
    steps_per_s=100
    gr_train=("$DATA/wrist-effort-pilot" --subjects P1 --train-tasks neutral,flexion,extension)
    ;;
  best)
    replay="$DATA/myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_9.dat"
    steps_per_s=200
    gr_train=("$DATA/myo-armband-dataset" --subjects Female0)
    ;;
  *) echo "error: PIPELINE=$PIPELINE: expected paper or best" >&2; exit 2 ;;
esac
for ch in 3 8; do
  sel=()
  [ $ch = 8 ] && sel=(--channels 1,2,3,4,5,6,7,8)
  "$X86" train --task gr "${gr_train[@]}" --pipeline "$PIPELINE" --cv none "${sel[@]}" \
    --out "$OUT/gr$ch.json" >/dev/null
  "$X86" train --task fe "$DATA/grip-force" --subjects v2 --pipeline "$PIPELINE" --cv none \
    "${sel[@]}" --out "$OUT/fe$ch.json" >/dev/null
done

# count ARCH CHANNELS REPEAT: instructions of one whole `bench latency` run.
count() {
  local args=(bench latency --gr-model "$OUT/gr$2.json" --fe-model "$OUT/fe$2.json"
    --recording "$replay" --repeat "$3" --watchdog-ms 600000)
  if [ "$1" = x86 ]; then
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$X86" "${args[@]}" \
      >"$OUT/bench.out" 2>"$OUT/count.err"
    sed -n 's/.*Collected : \([0-9]*\).*/\1/p' "$OUT/count.err"
  else
    qemu-aarch64 -L "$SYSROOT" -plugin "$OUT/libqemu_insn.so" "$ARM" "${args[@]}" \
      >"$OUT/bench.out" 2>"$OUT/count.err"
    sed -n 's/^insns: \([0-9]*\)$/\1/p' "$OUT/count.err"
  fi
}

per_sample=()
echo "instructions per sample of the chain (GR + FE + controller), pipeline $PIPELINE, $(basename "$replay") replayed:"
for arch in x86 aarch64; do
  for ch in 3 8; do
    one=$(count $arch $ch 1)
    n=$(sed -n 's/^recording .*: \([0-9]*\) samples at.*/\1/p' "$OUT/bench.out")
    two=$(count $arch $ch 2)
    [ -n "$one" ] && [ -n "$two" ] && [ -n "$n" ] && [ "$two" -gt "$one" ] ||
      { echo "error: no count for $arch, $ch channels (see $OUT/count.err)" >&2; exit 1; }
    ps=$(((two - one) / n))
    per_sample+=("$ps")
    printf '  %-8s %d channels: %9d per sample (runs of %d and %d instructions, %d samples a pass)\n' \
      "$arch" "$ch" "$ps" "$one" "$two" "$n"
  done
done

# The estimate for one Cortex-A72 core at 100 Hz chain steps: instructions per second over
# (clock x instructions per cycle), for the Pi 4's 1.5 GHz (boards before 2020 firmware) and
# 1.8 GHz (current boards and firmware), and an IPC between 0.5 and 1.5 (see the README).
echo "estimated share of one Cortex-A72 core at $steps_per_s chain steps per second (aarch64 counts):"
for i in 0 1; do
  ch=$((i == 0 ? 3 : 8))
  ins=${per_sample[$((2 + i))]}
  awk -v ins="$ins" -v ch="$ch" -v r="$steps_per_s" 'BEGIN {
    worst = ins * r / (1.5e9 * 0.5) * 100
    best = ins * r / (1.8e9 * 1.5) * 100
    printf "  %d channels: %.3f %% (1.8 GHz, IPC 1.5) to %.3f %% (1.5 GHz, IPC 0.5)\n", ch, best, worst
  }'
done
