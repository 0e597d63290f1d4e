#!/usr/bin/env bash
# Regenerate requirements.txt (the lock) from requirements.in: install it into a scratch
# venv inside the repo (build/lock-venv) and pin exactly what pip reports as
# "Successfully installed" (not `pip freeze`: the ROS wheels also leave egg-info
# folders under names that do not exist on PyPI). Maintainers only; setup.sh never
# calls this.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
scratch="build/lock-venv"
rm -rf "$scratch"
python3 -m venv "$scratch"
log="build/lock-pip.log"
"$scratch/bin/pip" install -r requirements.in 2>&1 | tee "$log"
installed="$(grep '^Successfully installed ' "$log" | sed 's/^Successfully installed //')"
{
  echo "# Lock of requirements.in, made by scripts/lock_requirements.sh on $(date -u +%F)"
  echo "# ($(python3 --version), $(uname -m)). Do not edit by hand: edit requirements.in"
  echo "# and rerun that script."
  for nv in $installed; do
    name="${nv%-*}"; version="${nv##*-}"
    # keep the extras the direct requirements ask for
    extra="$(grep -i -E "^${name}\[[^]]*\]==" requirements.in | sed -E 's/^[^[]*(\[[^]]*\]).*/\1/' || true)"
    echo "${name}${extra}==${version}"
  done | sort -f
} > requirements.txt
rm -rf "$scratch"
echo "wrote requirements.txt ($(grep -vc '^#' requirements.txt) pins)"
