#!/usr/bin/env bash
# Installs the Debian 12 packages the build needs, only those missing.
set -euo pipefail
# clang, libclang-rt-14-dev (libFuzzer and clang's sanitizer runtimes) and
# libomp-14-dev (OpenMP for clang) build the fuzz targets (make fuzz); GCC's
# own ASan/UBSan runtimes come with build-essential (make sanitize).
pkgs=(build-essential cmake pkg-config libeigen3-dev libceres-dev libopencv-dev
      catch2 libcli11-dev libbenchmark-dev visp-images-data gnuplot-nox
      clang libclang-rt-14-dev libomp-14-dev)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "install-deps: installing ${missing[*]}"
sudo=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps: need root or sudo to install ${missing[*]}" >&2; exit 1; }
  sudo=sudo
fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -q
$sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
