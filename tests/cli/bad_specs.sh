#!/usr/bin/env bash
# Every malformed spec must exit 2, name its JSON Pointer on stderr, and write nothing into --out.
set -u
ccmpd="$1"; dir="$2"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
pass=0; fail=0
# expected.tsv: file, pointer, and optionally the commands to try (default "run validate"; a field
# that is not finite at some node is only found when the nodes are sampled, i.e. by run).
while IFS=$'\t' read -r file pointer modes; do
  for cmd in ${modes:-run validate}; do
    out="$tmp/out-$file-$cmd"
    if [ "$cmd" = run ]; then "$ccmpd" run "$dir/$file" --out "$out" >"$tmp/stdout" 2>"$tmp/stderr"; rc=$?
    else "$ccmpd" validate "$dir/$file" >"$tmp/stdout" 2>"$tmp/stderr"; rc=$?; fi
    if [ "$rc" -ne 2 ]; then echo "FAIL $cmd $file: exit $rc, expected 2"; fail=$((fail+1)); continue; fi
    if ! grep -qF -- "$pointer:" "$tmp/stderr"; then echo "FAIL $cmd $file: stderr does not name $pointer:"; cat "$tmp/stderr"; fail=$((fail+1)); continue; fi
    if [ -s "$tmp/stdout" ]; then echo "FAIL $cmd $file: printed to stdout"; fail=$((fail+1)); continue; fi
    if [ -e "$out" ]; then echo "FAIL $cmd $file: wrote $out"; fail=$((fail+1)); continue; fi
    pass=$((pass+1))
  done
done < "$dir/expected.tsv"
echo "bad specs: $pass passed, $fail failed"
[ "$fail" -eq 0 ]
