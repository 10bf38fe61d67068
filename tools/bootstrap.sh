#!/usr/bin/env bash
# Bring this machine to what raess needs, idempotently and quickly when already done:
#   1. Debian packages from tools/debian-packages.txt (apt, when root; otherwise name them and stop);
#   2. Python packages into .venv from the pinned requirements.txt, plus raess (host/) and raess_sim (sim/)
#      installed editable.
# Called by `make bootstrap` (and so by `make run` and `make test`).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

log() { printf 'bootstrap: %s\n' "$*"; }

# ---- 1. Debian packages -------------------------------------------------------------------------
mapfile -t wanted < <(sed 's/#.*//' tools/debian-packages.txt | xargs -n1 | sort -u)
missing=()
while read -r pkg status; do
  [[ $status == "installed" ]] || missing+=("$pkg")
done < <(dpkg-query -W -f='${Package} ${db:Status-Status}\n' "${wanted[@]}" 2>/dev/null || true)
# dpkg-query prints nothing for packages it has never heard of
for p in "${wanted[@]}"; do
  dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null | grep -qx installed || { [[ " ${missing[*]-} " == *" $p "* ]] || missing+=("$p"); }
done
if ((${#missing[@]})); then
  if [[ $(id -u) -ne 0 ]]; then
    log "missing Debian packages: ${missing[*]}"
    log "install them with: sudo apt-get install -y ${missing[*]}"
    exit 1
  fi
  log "installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  # refresh the package lists once if they are missing or older than a day
  if [[ -z $(find /var/lib/apt/lists -maxdepth 1 -name '*Packages*' -mmin -1440 2>/dev/null | head -1) ]]; then
    apt-get update -qq
  fi
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/tmp/raess-apt.log 2>&1 || {
    tail -30 /tmp/raess-apt.log; log "apt-get install failed (full log: /tmp/raess-apt.log)"; exit 1; }
fi

# ---- 2. Python virtual environment -------------------------------------------------------------
py=${PYTHON:-python3}
"$py" -c 'import sys; sys.exit(0 if sys.version_info[:2] >= (3, 11) else 1)' \
  || { log "Python >= 3.11 needed, $py is $("$py" --version 2>&1)"; exit 1; }
# the stamp covers the pins, both packages' build files and the C++ sources of host/ (its compiled planning
# core); after the first build, `editable.rebuild` also rebuilds that core on import when its sources change
stamp_src=$( { cat requirements.txt host/pyproject.toml host/CMakeLists.txt sim/pyproject.toml;
  find host/cpp -type f \( -name '*.cpp' -o -name '*.hpp' -o -name '*.h' \) -print0 | sort -z | xargs -0 cat; } \
  | sha256sum | cut -c1-16)
stamp=.venv/.raess-stamp-$stamp_src
if [[ ! -f $stamp ]]; then
  log "setting up .venv (pinned requirements.txt)"
  [[ -x .venv/bin/python ]] || "$py" -m venv .venv
  .venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip==24.3.1
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.txt
  # host/ builds a C++ extension with scikit-build-core: non-isolated (its build tools are pinned in
  # requirements.txt and so already in .venv) so that the editable install can rebuild it on import
  CMAKE_BUILD_PARALLEL_LEVEL=2 .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps \
    --no-build-isolation -e host
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps -e sim
  rm -f .venv/.raess-stamp-*
  touch "$stamp"
fi
log "ok ($root/.venv)"
