#!/usr/bin/env bash
# Installs Debian's chromium for the dashboard's browser test
# (crates/twin-cli/tests/dashboard.rs drives it headless). Idempotent:
# does nothing when /usr/bin/chromium is there. No browser download:
# the distribution's package only.
set -euo pipefail
if [ ! -x /usr/bin/chromium ]; then
  echo "setup-browser: installing chromium" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
