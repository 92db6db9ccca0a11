#!/usr/bin/env bash
# The outputs of a fixed set of cheap invocations of every command, one file each, under DIR:
#   examples/command_snapshot.sh DIR [THROWING]
# Run it before and after a change to the command line (issue 29's command moves) and compare the
# two folders with `diff -r BEFORE AFTER`: the run outputs must be byte-identical, timings masked.
# Paths inside the outputs are under DIR/work, so make both with the same DIR and move the first aside:
#   examples/command_snapshot.sh /tmp/snap/run && mv /tmp/snap/run /tmp/snap/before
#   ... change ...; examples/command_snapshot.sh /tmp/snap/run && diff -r /tmp/snap/before /tmp/snap/run
set -u
DIR=${1:?usage: command_snapshot.sh DIR [THROWING]}
T=${2:-.venv/bin/throwing}
W=$DIR/work
rm -rf "$DIR"; mkdir -p "$W"
export MUJOCO_GL=${MUJOCO_GL:-osmesa}
run() {  # run NAME ARGS...: stdout, stderr and the exit status of `throwing ARGS` into DIR/NAME.*
  local name=$1; shift
  "$T" "$@" >"$DIR/$name.out" 2>"$DIR/$name.err"
  echo $? >"$DIR/$name.rc"
}
run config config
run config-json config --json
run situations situations
run situations-json situations --json
run generate generate --target 1.0 --n 4 --seed 0 --out "$W/m.npz"
run generate-range generate --target-range 0.9 1.2 --n 3 --seed 2 --checkpoint default --out "$W/m3.npz"
run generate-text generate --target 1.1 --n 3 --seed 1 --out "$W/m2.npz"
run simulate simulate "$W/m.npz" --out "$W/r.npz" --json
run simulate-text simulate "$W/m.npz" --out "$W/r2.npz"
run simulate-mujoco simulate "$W/m.npz" --backend mujoco --out "$W/r3.npz" --json
run simulate-trials simulate "$W/m.npz" --backend mujoco --trials 2 --out "$W/r4.npz" --json
run search search --situation l1 --target 1.0 --seed 0 --max-updates 3 --json --out "$W/s.npz"
run search-text search --situation l2 --target 1.2 --seed 1 --max-updates 3
run compare compare --n 8 --seed 0 --json
run render render "$W/m.npz" --out "$W/m.png"
run data data --size 64 --seed 0 --out "$W/d.npz" --workers 1 --quiet
run suite-list suite --list
run rooms-list rooms list
run archive-missing archive list --archive "$W/none.sqlite"
run losses-missing losses --run "$W/none" --out "$W/l.png"
run evaluate-missing evaluate --checkpoint "$W/none"
run coverage-missing coverage --data "$W/none.npz"
run battery-bad search-battery --seeds 0
run bad-seed search --situation l1 --target 1.0 --seed -1
run bad-target generate --target abc --n 2 --out "$W/x.npz"
run bad-backend simulate "$W/m.npz" --backend nope --out "$W/y.npz"
# timings vary from run to run: masked
sed -i -E 's/("[a-z_]*(per_s|seconds[a-z_]*)": )[0-9.e+-]+/\1<t>/g; s/[0-9,.]+ candidates\/s, [0-9.]+ s/<t>/g' "$DIR"/*.out
# the outputs' file names only (contents may carry times)
(cd "$W" && ls -1) >"$DIR/files.txt"
