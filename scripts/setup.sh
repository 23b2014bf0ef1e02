#!/usr/bin/env bash
# Installs every Debian package ccmpd needs (Debian 12). Idempotent; run as root or with sudo.
set -euo pipefail
PKGS=(
  g++ cmake ninja-build pkg-config git
  libeigen3-dev libsuitesparse-dev libopenblas-dev libmetis-dev
  libhdf5-dev nlohmann-json3-dev libcpp-httplib-dev libsqlite3-dev sqlite3
  libvalijson-dev libmuparser-dev libcli11-dev libssl-dev
  libgtest-dev libgmock-dev
  petsc-dev openmpi-bin  # solver.type "petsc": PETSc 3.18 with OpenMPI, hypre, MUMPS (mpirun -n N ccmpd run)
  clang libclang-rt-14-dev
  curl python3 python3-h5py  # python3-h5py: tests/slurm/run.sh reads a result file
  hdf5-tools python3-meshio  # tests/cli/result_readers.sh: h5dump and an XDMF reader open result.h5 / result.xdmf
  slurm-wlm munge  # tests/slurm/run.sh: a one-node Slurm cluster on localhost (about 80 s to install)
  chromium
  nginx openssl  # tests/service/nginx_proxy.py: docs/nginx/ccmpd.conf in front of ccmpd serve
)
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
# node + npm: the dashboard's plotly.js (web-static/vendor, npm ci at configure time) and the
# browser test (tests/web). Debian's packages only where no node/npm is on the PATH already (a
# NodeSource nodejs, which brings its own npm, conflicts with Debian's npm package).
if ! command -v npm >/dev/null 2>&1; then PKGS+=(nodejs npm); fi
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "setup: installing ${missing[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update
  $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
else
  echo "setup: all Debian packages present" >&2
fi
