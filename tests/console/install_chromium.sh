#!/usr/bin/env bash
# Install Debian's Chromium for the console's browser tests (never a downloaded browser).
# Idempotent: does nothing when /usr/bin/chromium is already there. Called from .ci/run.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends chromium
/usr/bin/chromium --version
