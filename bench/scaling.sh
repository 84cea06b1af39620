#!/usr/bin/env bash
# Time and peak resident memory of `wristemg train` (GR, deployable model, --cv none) and of
# `wristemg study` (GR, shuffled5) against training-set size and channel count, on simulated
# subjects (`wristemg simulate`; about 28 000 GR instances per subject, both forearms).
# Sizes below one subject use --instance-stride. Prints a Markdown table on stdout.
#
# Usage: bench/scaling.sh            (from the checkout, after `cargo build --release`)
# Environment: W (binary, default target/release/wristemg), SUBJECTS (space-separated
# subject counts, default "1 4 8 36"), STRIDES (strides run on one subject, default "3"),
# CHANNELS (default "3 8"), STUDY_MAX (largest GR instance count that also runs a study,
# default 30000: a study trains every channel subset size, minutes per subject), TMP (scratch folder, default a new one under /tmp, removed at the end).
set -euo pipefail
W=${W:-target/release/wristemg}
SUBJECTS=${SUBJECTS:-"1 4 8 36"}
STRIDES=${STRIDES:-"3"}
CHANNELS=${CHANNELS:-"3 8"}
STUDY_MAX=${STUDY_MAX:-30000}
[ -x "$W" ] || { echo "scaling.sh: $W is not an executable (build with cargo build --release)" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "scaling.sh: needs GNU time at /usr/bin/time (apt-get install time)" >&2; exit 1; }
TMP=${TMP:-$(mktemp -d /tmp/wristemg-scaling.XXXXXX)}
trap 'rm -rf "$TMP"' EXIT
max=1
for s in $SUBJECTS; do [ "$s" -gt "$max" ] && max=$s; done
"$W" simulate --subjects "$max" --out "$TMP/sim" >/dev/null

# Runs "$@" under /usr/bin/time; prints "seconds peak_MB instances".
measure() {
    local log=$TMP/log
    /usr/bin/time -f '%e %M' -o "$TMP/time" "$@" >"$log" 2>&1 || { cat "$log" >&2; exit 1; }
    local inst
    inst=$(grep -oE '[0-9]+ instances' "$log" | head -1 | grep -oE '[0-9]+' || echo "-")
    read -r secs kb <"$TMP/time"
    echo "$secs $((kb / 1024)) $inst"
}

ids() { seq -f 'S%02g' 1 "$1" | paste -sd, -; }
# A folder holding (as links) only the first $1 subjects' recordings: `train` and `study`
# read the whole folder they are given before selecting subjects, so one folder of all
# subjects would charge every row with reading the largest set.
subset() {
    local dir=$TMP/sub$1
    if [ ! -d "$dir" ]; then
        mkdir -p "$dir"
        for id in $(seq -f 'S%02g' 1 "$1"); do ln -s "$TMP/sim/$id"_* "$dir/"; done
    fi
    echo "$dir"
}
channel_list() { seq 1 "$1" | paste -sd, -; }

echo "| subjects | stride | channels | GR instances | train s | train peak MB | study s | study peak MB |"
echo "|---|---|---|---|---|---|---|---|"
run() { # subjects stride channels
    local s=$1 st=$2 ch=$3
    read -r ts tm inst < <(measure "$W" train --task gr "$(subset "$s")" --subjects "$(ids "$s")" \
        --instance-stride "$st" --channels "$(channel_list "$ch")" --cv none --out "$TMP/m.json")
    local ss="-" sm="-"
    if [ "$inst" != "-" ] && [ "$inst" -le "$STUDY_MAX" ]; then
        read -r ss sm _ < <(measure "$W" study --task gr "$(subset "$s")" --subjects "$(ids "$s")" \
            --instance-stride "$st" --cv shuffled5)
    fi
    echo "| $s | $st | $ch | $inst | $ts | $tm | $ss | $sm |"
}
for ch in $CHANNELS; do
    for st in $STRIDES; do run 1 "$st" "$ch"; done
    for s in $SUBJECTS; do run "$s" 1 "$ch"; done
done
