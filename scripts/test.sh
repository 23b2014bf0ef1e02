#!/usr/bin/env bash
# Builds and runs every test: the Release build, then an ASan+UBSan build of the same suite.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs="${CCMPD_JOBS:-2}"
bash scripts/build.sh
ctest --test-dir build --output-on-failure -j"$jobs" --timeout 900

if [ "${CCMPD_SKIP_SANITIZE:-0}" != "1" ]; then
  echo "== sanitizer build (ASan + UBSan) =="
  cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCCMPD_SANITIZE=ON -DCCMPD_BENCH=OFF >/dev/null
  cmake --build build-asan -j"$jobs"
  # Leak checking stays on; the heavy benchmark-sized cases are labelled and skipped here.
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir build-asan --output-on-failure -j"$jobs" --timeout 1800 -LE heavy
fi

if [ "${CCMPD_SKIP_FUZZ:-0}" != "1" ] && command -v clang++ >/dev/null; then
  echo "== libFuzzer: spec parser and expression evaluator (${CCMPD_FUZZ_SECONDS:-60} s) =="
  bash scripts/fuzz.sh "${CCMPD_FUZZ_SECONDS:-60}"
fi
