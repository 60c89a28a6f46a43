#!/usr/bin/env bash
# Builds the libFuzzer harness hardening/fuzz_fmu.c for each FMU (from the FMU's own sources/,
# instrumented with ASan+UBSan) and runs it for a bounded time or number of executions.
#
#   bash hardening/fuzz.sh [--time S | --runs N | --replay] [--merge] [--parallel] [--work DIR] [FMU...]
#
#   --time S     fuzz for S seconds per FMU (default 60)
#   --runs N     stop after N executions per FMU
#   --replay     only run the stored corpus (hardening/corpus/<Model>/) once, no new inputs
#   --merge      afterwards minimise stored + new inputs into hardening/corpus/<Model>/
#   --parallel   fuzz the FMUs at the same time (one core each)
#   --work DIR   build and scratch directory (default /tmp/hardening-fuzz)
#   --campaign   keep going after a finding (libFuzzer fork mode): all reproducers are collected
#   --seed N     libFuzzer's random seed (default: its own choice)
#   --corpus DIR root of the stored corpora (default hardening/corpus; DIR/<Model>/)
#   --cflags F   extra harness flags, e.g. "-DFUZZ_BOUNDED_STEPS=1" (see the knobs in fuzz_fmu.c)
#   FMU...       default: build/ROVPlant.fmu build/ROVController.fmu (those that exist)
#
# Exit status non-zero if a build fails or the fuzzer finds a crash or a broken contract; the
# reproducer is left as DIR/<Model>/crash-* and named in the output. One summary line per FMU:
#   fuzz: <Model> executions=<N> time=<s> coverage=<edges> corpus=<files> result=ok|FAILED
set -euo pipefail
shopt -s inherit_errexit
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
py="$root/.venv/bin/python"
[ -x "$py" ] || py=python3

mode=time time_s=60 runs=0 merge=0 parallel=0 campaign=0 seed= corpus_root= work=/tmp/hardening-fuzz cflags=${FUZZ_CFLAGS:-}
fmus=()
while [ $# -gt 0 ]; do
  case "$1" in
    --time) mode=time time_s=$2; shift 2 ;;
    --runs) mode=runs runs=$2; shift 2 ;;
    --replay) mode=replay; shift ;;
    --merge) merge=1; shift ;;
    --parallel) parallel=1; shift ;;
    --work) work=$2; shift 2 ;;
    --cflags) cflags=$2; shift 2 ;;
    --campaign) campaign=1; shift ;;
    --seed) seed=$2; shift 2 ;;
    --corpus) corpus_root=$2; shift 2 ;;
    -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) fmus+=("$1"); shift ;;
  esac
done
if [ ${#fmus[@]} -eq 0 ]; then
  for m in ROVPlant ROVController; do
    [ -f "$root/build/$m.fmu" ] && fmus+=("$root/build/$m.fmu")
  done
  [ ${#fmus[@]} -gt 0 ] || { echo "fuzz.sh: no FMUs in $root/build (run fmus/build.py --out build)" >&2; exit 2; }
fi
command -v clang >/dev/null || { echo "fuzz.sh: clang not found (apt-get install clang libclang-rt-14-dev)" >&2; exit 2; }
fmi_headers=$("$py" -c 'import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), "c-code"))')

# Builds DIR/<Model>/fuzz_<Model> from FMU; prints the model name.
build_one() {
  local fmu=$1 tmp model dir
  tmp=$(mktemp -d "$work/unpack.XXXXXX")
  "$py" "$root/hardening/fmu_info.py" "$fmu" --unpack "$tmp" --header "$tmp/fuzz_fmu_info.h" >/dev/null
  model=$("$py" "$root/hardening/fmu_info.py" "$fmu" --unpack "$tmp" --print identifier)
  dir="$work/$model"
  rm -rf "$dir.fmu"; mv "$tmp" "$dir.fmu"
  mkdir -p "$dir/objs" "$dir/new"
  rm -f "$dir"/objs/*.o
  local san="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"
  local src i=0
  while IFS= read -r src; do
    src=${src/#"$tmp"/"$dir.fmu"}
    [ -n "$src" ] || continue
    i=$((i + 1))
    clang -std=c99 -g -O1 $san -fsanitize=fuzzer-no-link -I "$dir.fmu/sources" -I "$fmi_headers" \
      -c "$src" -o "$dir/objs/$i.o"
  done < <("$py" "$root/hardening/fmu_info.py" "$fmu" --unpack "$tmp" --print sources)
  rm -rf "$tmp"
  [ "$i" -gt 0 ] || { echo "fuzz.sh: $fmu lists no SourceFiles" >&2; return 1; }
  clang -std=c99 -g -O1 $san -fsanitize=fuzzer -Wall -Wextra -Werror $cflags \
    -I "$dir.fmu" -I "$fmi_headers" "$root/hardening/fuzz_fmu.c" "$dir"/objs/*.o -lm -o "$dir/fuzz_$model"
  echo "$model"
}

# Runs the fuzzer of one model; writes the summary line to DIR/<Model>/summary.
run_one() {
  local model=$1 dir="$work/$1" seeds="${corpus_root:-$root/hardening/corpus}/$1" log rc=0
  mkdir -p "$seeds"
  rm -f "$dir"/crash-* "$dir"/timeout-* "$dir"/oom-* "$dir"/leak-* "$dir"/slow-unit-*
  # typical importer sessions as a head start (hardening/make_seeds.py)
  "$py" "$root/hardening/make_seeds.py" "$dir/new"
  log="$dir/fuzz.log"
  local args=(-timeout=10 -rss_limit_mb=2048 -print_final_stats=1 -artifact_prefix="$dir/" -max_len=4096)
  case $mode in
    time) args+=(-max_total_time="$time_s") ;;
    runs) args+=(-runs="$runs") ;;
    replay) args+=(-runs=0) ;;
  esac
  [ -n "$seed" ] && args+=(-seed="$seed")
  [ $campaign = 1 ] && args+=(-fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1)
  # new inputs go into the first directory; the stored corpus only seeds
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=0 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$dir/fuzz_$model" "${args[@]}" "$dir/new" "$seeds" >"$log" 2>&1 || rc=$?
  local execs cov secs files result=ok
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  # fork mode reports "#<total execs>: cov: ..." instead of the final stats
  [ -n "$execs" ] || execs=$(sed -n 's/^#\([0-9]*\): cov:.*/\1/p' "$log" | tail -1)
  secs=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
  [ -n "$secs" ] || secs=$(sed -n 's/^INFO: exiting: [0-9]* time: \([0-9]*\)s.*/\1/p' "$log" | tail -1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
  files=$(find "$seeds" -type f | wc -l)
  if [ $rc -ne 0 ]; then
    result=FAILED
    grep -E 'contract broken|ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer)|runtime error|SUMMARY|Test unit written' "$log" | head -8 >&2 || true
  fi
  local found
  found=$(find "$dir" -maxdepth 1 \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | wc -l)
  [ "$found" -gt 0 ] && result="$result findings=$found"
  echo "fuzz: $model executions=${execs:-0} time=${secs:-?}s coverage=${cov:-?} corpus=$files result=$result" \
    | tee "$dir/summary"
  if [ $merge = 1 ] && [ $rc -eq 0 ]; then
    rm -rf "$dir/merged"; mkdir -p "$dir/merged"
    "$dir/fuzz_$model" -merge=1 -timeout=10 -max_len=4096 "$dir/merged" "$seeds" "$dir/new" >"$dir/merge.log" 2>&1
    rm -rf "$seeds"; mkdir -p "$seeds"
    cp "$dir/merged"/* "$seeds"/ 2>/dev/null || true
    echo "fuzz: $model corpus minimised to $(find "$seeds" -type f | wc -l) inputs, $(cat "$seeds"/* 2>/dev/null | wc -c) bytes"
  fi
  return $rc
}

mkdir -p "$work"
models=()
for f in "${fmus[@]}"; do
  m=$(build_one "$f") || { echo "fuzz.sh: building the fuzzer for $f failed" >&2; exit 1; }
  models+=("$m")
done

status=0
if [ $parallel = 1 ]; then
  pids=()
  for m in "${models[@]}"; do run_one "$m" & pids+=($!); done
  for p in "${pids[@]}"; do wait "$p" || status=1; done
else
  for m in "${models[@]}"; do run_one "$m" || status=1; done
fi
exit $status
