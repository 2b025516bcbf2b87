#!/usr/bin/env bash
# Installs every Debian package posereg builds, tests and benchmarks with.
# Idempotent: packages already present are skipped, and apt is not touched at all
# when nothing is missing.
#
#   scripts/install_deps.sh            build + test dependencies, and the
#                                      background photos of `--backgrounds=auto`
#   scripts/install_deps.sh --tools    also the Python reference tools (PyTorch, SciPy, h5py, ONNX)
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config
  libceres-dev libeigen3-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  libopencv-calib3d-dev libopencv-dnn-dev
  libgoogle-glog-dev libgflags-dev
  libmatio-dev libhdf5-dev
  nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  # Photographs for render/pretrain backgrounds (--backgrounds=auto,
  # src/render/photo_library.h; docs/render.md has counts and licences):
  # 27 photos, 62 MB to download.
  lomiri-wallpapers-16.04 mate-backgrounds
)
tool_packages=(python3-torch python3-scipy python3-h5py python3-onnx python3-numpy)

if [[ "${1:-}" == "--tools" ]]; then
  packages+=("${tool_packages[@]}")
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
  echo "install_deps: all ${#packages[@]} packages present"
  exit 0
fi

echo "install_deps: installing ${missing[*]}"
SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
