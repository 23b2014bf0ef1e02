#!/usr/bin/env bash
# Builds the libFuzzer target with clang and fuzzes the spec parser and expression evaluator for a
# bounded time (default 60 s), seeded with every spec in jobs/ and tests/specs/bad/.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCCMPD_FUZZ=ON -DCCMPD_TESTS=OFF -DCCMPD_BENCH=OFF >/dev/null
cmake --build build-fuzz -j"${CCMPD_JOBS:-2}" --target ccmpd_fuzz_spec
corpus=$(mktemp -d); trap 'rm -rf "$corpus"' EXIT
find jobs tests/specs -name '*.json' -exec cp {} "$corpus"/ \;
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/fuzz/ccmpd_fuzz_spec -max_total_time="$seconds" -timeout=10 \
  -rss_limit_mb=2048 -print_final_stats=1 "$corpus"
