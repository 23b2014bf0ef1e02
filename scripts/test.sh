#!/usr/bin/env bash
# Builds and runs every test (Release), then the engine tests under ASan + UBSan, then a bounded
# libFuzzer run of the spec boundary.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs="${CCMPD_JOBS:-2}"
# Each stage says when it starts, so that a slow CI run shows where its time went.
stage() { echo "== $1 ($(date -u +%H:%M:%S), ${SECONDS} s into the run)"; }
stage "Release build"
bash scripts/build.sh
stage "Release tests"
ctest --test-dir build --output-on-failure -j"$jobs" --timeout 900

if [ "${CCMPD_SKIP_SANITIZE:-0}" != "1" ]; then
  # The engine under ASan + UBSan: every engine test (unit, verification, regression, stability)
  # and the bad-spec CLI suite. The service, browser and Slurm integration tests run in the Release
  # build above (they start servers, browsers and daemons; their C++ is the same code).
  stage "sanitizer build (ASan + UBSan): engine tests"
  # -O1 -g1 (line tables only), the optimisation ASan's authors suggest: the build takes about half
  # the CPU of -O2 -g (20 s against 37 s for server/http/field_routes.cpp), and the reports keep
  # file and line.
  cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
    -DCCMPD_SANITIZE=ON -DCCMPD_BENCH=OFF >/dev/null
  cmake --build build-asan -j"$jobs" --target ccmpd ccmpd_tests ccmpd_stability_tests
  stage "sanitizer tests"
  export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
  # The engine tests in two gtest shards (2 cores), then the stability tests (3 s); each log ends
  # with its own gtest summary.
  # BrokenshireCrackPath (2 min in Release) repeats the code paths of Brokenshire.* on a longer
  # run; under ASan it would add ~6 min, so it runs in the Release stage only, as does
  # BrokenshireCoarseUpdate (two coarse 3D runs, Woodbury against refactorization), and so does
  # AdaptiveSwitchingThroughDepth (52 s in Release, 4.5 min under ASan: the code paths of
  # AdaptiveSwitching.* on the whole through-depth run).
  filter='-BrokenshireCrackPath.*:BrokenshireCoarseUpdate.*:AdaptiveSwitchingThroughDepth.*'
  pids=()
  for shard in 0 1; do
    GTEST_TOTAL_SHARDS=2 GTEST_SHARD_INDEX=$shard OMP_NUM_THREADS=1 \
      ./build-asan/tests/ccmpd_tests --gtest_filter="$filter" > "build-asan/engine-tests-$shard.log" 2>&1 & pids+=($!)
  done
  status=0
  for pid in "${pids[@]}"; do wait "$pid" || status=1; done
  ./build-asan/tests/ccmpd_stability_tests > build-asan/stability-tests.log 2>&1 || status=1
  for log in build-asan/engine-tests-0.log build-asan/engine-tests-1.log build-asan/stability-tests.log; do tail -n 3 "$log"; done
  if [ "$status" -ne 0 ]; then
    grep -E "FAILED|ERROR: AddressSanitizer|runtime error" -A 20 build-asan/*-tests*.log | head -n 200
    exit 1
  fi
  stage "bad specs and hostile requests under the sanitizers"
  bash tests/cli/bad_specs.sh build-asan/cli/ccmpd tests/specs/bad
  # The server under ASan + UBSan against 1,000 hostile requests (tests/hostile/requests.py).
  python3 tests/hostile/requests.py build-asan/cli/ccmpd . 1000
fi

if [ "${CCMPD_SKIP_FUZZ:-0}" != "1" ] && command -v clang++ >/dev/null; then
  stage "libFuzzer: spec parser and expression evaluator (${CCMPD_FUZZ_SECONDS:-60} s)"
  bash scripts/fuzz.sh "${CCMPD_FUZZ_SECONDS:-60}"
fi
stage "done"
