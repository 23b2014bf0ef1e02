# Benchmarks (not tests): bench/README in docs/benchmarks.md.
