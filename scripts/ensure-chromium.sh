#!/usr/bin/env bash
# The panel's browser test drives Debian's chromium through Playwright, which never downloads a
# browser. Install it where it is missing (apt, with sudo unless root); NAVREN_CHROMIUM names another.
set -euo pipefail
if [ -n "${NAVREN_CHROMIUM:-}" ] || command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "make test needs chromium for the panel's browser test: install it, or set NAVREN_CHROMIUM to its path" >&2
    exit 1
fi
echo "installing Debian's chromium for the panel's browser test (apt-get, once)"
SUDO=$([ "$(id -u)" -eq 0 ] || echo sudo)
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
