#!/usr/bin/env bash
# Installs what the workspace needs beyond the Rust toolchain: the HDF5 C
# library (Debian's libhdf5-dev, found by hdf5-metno through pkg-config).
# Idempotent: does nothing when everything is there. Pass --peers to also
# set up the Python peers of the benchmark (benches/peers/setup.sh).
set -euo pipefail
need=()
dpkg -s libhdf5-dev >/dev/null 2>&1 || need+=(libhdf5-dev)
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing ${need[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
if [ "${1:-}" = "--peers" ]; then
  bash "$(dirname "$0")/../benches/peers/setup.sh"
fi
