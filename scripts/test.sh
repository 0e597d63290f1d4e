#!/usr/bin/env bash
# Set up (scripts/setup.sh), then run pytest over the whole test/ tree (testpaths in
# setup.cfg). Extra arguments go to pytest, e.g. scripts/test.sh -x -k node, or
# scripts/test.sh test/model. Exits with pytest's exit code (5 = no tests collected).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
scripts/setup.sh
start=$SECONDS
set +e
"$repo/.venv/bin/pytest" "$@"
rc=$?
set -e
echo "test.sh: pytest exited with $rc after $((SECONDS - start)) s"
exit "$rc"
