#!/usr/bin/env bash
# make test: ruff, mypy (strict on the pure packages), then pytest over tests/ and every
# package's test/. Extra arguments after `--` go to pytest.
set -uo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
set +u
# shellcheck source=/dev/null
source sbj_ws/setup.bash
set -u

lint_only=0
pytest_args=()
for arg in "$@"; do
    case "$arg" in
        --lint-only) lint_only=1 ;;
        --) ;;
        *) pytest_args+=("$arg") ;;
    esac
done

status=0
echo "[test] ruff"
ruff check . || status=1
echo "[test] mypy"
mypy || status=1
if [ "$lint_only" = 1 ]; then exit "$status"; fi

echo "[test] pytest"
mapfile -t test_dirs < <(ls -d tests sbj_ws/src/*/test tools/*/test 2>/dev/null)
python -m pytest "${test_dirs[@]}" "${pytest_args[@]}"
rc=$?
# pytest's 5 means it collected nothing: that is a failure here, not a pass.
if [ "$rc" -ne 0 ]; then status=1; fi
exit "$status"
