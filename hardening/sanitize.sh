#!/usr/bin/env bash
# Sanitizer and valgrind runs of both FMUs (the FMU tests against ASan+UBSan builds, the closed
# loop under ASan+UBSan/LSan, the threads check under TSan, memcheck of the shipped binaries).
#
#   bash hardening/sanitize.sh [--quick] [--work DIR] [--build DIR]
#
#   --quick      fewer cycles/steps and only the hardening misuse suite under ASan
#   --work DIR   scratch directory (default /tmp/hardening-sanitize)
#   --build DIR  where ROVPlant.fmu and ROVController.fmu are (default build/)
#
# The ASan+UBSan FMUs are rebuilt from each FMU's sources/ (hardening/sanbuild.py: clang -O1 -g
# -fsanitize=address,undefined -fno-sanitize-recover=all).  The FMU pytest suites load them into
# Python with LD_PRELOAD of clang's ASan runtime (ROV_FMU_DIR/HARDENING_FMU_DIR point them there).  Any sanitizer report or valgrind error fails the run.  One summary line a check.
set -euo pipefail
shopt -s inherit_errexit
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
py="$root/.venv/bin/python"
work=/tmp/hardening-sanitize build="$root/build" quick=0
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1; shift ;;
    --work) work=$2; shift 2 ;;
    --build) build=$(cd "$2" && pwd); shift 2 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "sanitize.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
cycles=1000 steps=15000
[ $quick = 1 ] && cycles=200
mkdir -p "$work"
status=0
summary() { echo "sanitize: $*"; }
fail() { summary "$* FAILED"; status=1; }

# 1. ASan+UBSan builds and the closed loop with instantiate/free cycles (LSan at exit)
"$py" "$root/hardening/sanbuild.py" "$build/ROVPlant.fmu" "$build/ROVController.fmu" --kind asan --out "$work" \
  2>"$work/build-asan.log" || { cat "$work/build-asan.log" >&2; exit 1; }
args_py='
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import closed_loop
from fmu_info import describe
kind, work, variants = sys.argv[2], Path(sys.argv[3]), sys.argv[4] == "1"
c = describe(work / kind / "ROVController.fmu", work / kind / "ROVController.unpacked")
p = describe(work / kind / "ROVPlant.fmu", work / kind / "ROVPlant.unpacked")
print("\n".join(closed_loop.loop_args(c, p, variants=variants) + ["--dt", repr(closed_loop.default_step(c))]))
'
mapfile -t asan_args < <("$py" -c "$args_py" "$root/hardening" asan "$work" 0)
if ASAN_OPTIONS=detect_leaks=1:halt_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
   "$work/asan/fmu_loop" "${asan_args[@]}" --cycles "$cycles" --steps "$steps" >"$work/asan-loop.log" 2>&1; then
  summary "asan+ubsan closed loop: $cycles instantiate/initialise/free cycles + $steps steps ($(grep -c . "$work/asan-loop.log") lines of output, no sanitizer report)"
else
  grep -E "ERROR|runtime error|SUMMARY|fmu_loop:" "$work/asan-loop.log" | head -20 >&2
  fail "asan+ubsan closed loop"
fi

# 2. FMU test suites against the ASan+UBSan builds (Python with the ASan runtime preloaded; the suites
#    take their FMUs from ROV_FMU_DIR / HARDENING_FMU_DIR)
suites=(tests/test_hardening_misuse.py)
if [ $quick = 0 ]; then
  for t in tests/test_fmi_misuse.py tests/test_fmi_state.py tests/test_fmi_plant.py tests/test_fmi_conformance.py \
           tests/test_plant_state_header.py tests/test_controller_state.py; do
    [ -f "$root/$t" ] && suites+=("$t")
  done
fi
asan_rt=$(clang -print-file-name=libclang_rt.asan-x86_64.so)
# packaging checks of the shipped binary (dependencies, .data/.bss) say nothing about a rebuilt one
not_for_rebuilt="not test_binary_is_self_contained and not test_no_writable_globals"
if (cd "$root" && LD_PRELOAD="$asan_rt" ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:halt_on_error=1 \
    UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 HARDENING_FMU_DIR="$work/asan" ROV_FMU_DIR="$work/asan" \
    "$py" -m pytest -q -p no:cacheprovider "${suites[@]}" -k "$not_for_rebuilt" >"$work/asan-pytest.log" 2>&1); then
  summary "asan+ubsan pytest (${suites[*]}): $(tail -n 1 "$work/asan-pytest.log")"
else
  tail -n 30 "$work/asan-pytest.log" >&2
  fail "asan+ubsan pytest (${suites[*]})"
fi

# 3. ThreadSanitizer: two closed loops in two threads
"$py" "$root/hardening/sanbuild.py" "$build/ROVPlant.fmu" "$build/ROVController.fmu" --kind tsan --out "$work" \
  2>"$work/build-tsan.log" || { cat "$work/build-tsan.log" >&2; exit 1; }
mapfile -t tsan_args < <("$py" -c "$args_py" "$root/hardening" tsan "$work" 1)
if TSAN_OPTIONS=halt_on_error=1 "$work/tsan/fmu_loop" "${tsan_args[@]}" --steps 5000 --copies 2 --threads \
   >"$work/tsan-loop.log" 2>&1 && grep -q "threads identical" "$work/tsan-loop.log"; then
  summary "tsan: two closed loops in two threads, no race reported, results identical to solo runs"
else
  grep -E "WARNING: ThreadSanitizer|SUMMARY|threads|fmu_loop:" "$work/tsan-loop.log" | head -20 >&2
  fail "tsan threads"
fi

# 4. valgrind memcheck of the shipped binaries (gcc-built driver)
if command -v valgrind >/dev/null; then
  "$py" "$root/hardening/sanbuild.py" "$build/ROVPlant.fmu" --kind plain --out "$work" 2>/dev/null  # builds the plain driver
  shipped_py='
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import closed_loop
from fmu_info import describe
build, work = Path(sys.argv[2]), Path(sys.argv[3])
c = describe(build / "ROVController.fmu", work / "shipped" / "ROVController.unpacked")
p = describe(build / "ROVPlant.fmu", work / "shipped" / "ROVPlant.unpacked")
print("\n".join(closed_loop.loop_args(c, p) + ["--dt", repr(closed_loop.default_step(c))]))
'
  mapfile -t vg_args < <("$py" -c "$shipped_py" "$root/hardening" "$build" "$work")
  vg_cycles=$((cycles / 5))
  if valgrind -q --leak-check=full --show-leak-kinds=definite,indirect,possible --errors-for-leak-kinds=definite,indirect,possible \
       --error-exitcode=9 "$work/plain/fmu_loop" "${vg_args[@]}" --cycles "$vg_cycles" --steps 3000 \
       >"$work/valgrind.log" 2>&1; then
    summary "valgrind memcheck (shipped binaries): $vg_cycles cycles + 3000 steps, 0 errors, no leaks"
  else
    grep -E "==[0-9]+==" "$work/valgrind.log" | head -30 >&2
    fail "valgrind memcheck"
  fi
else
  summary "valgrind not installed: memcheck skipped"
fi
exit $status
