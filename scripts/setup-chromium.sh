#!/usr/bin/env bash
# Chromium for the studio's browser test (studio/tests/browser.rs drives it headless through
# the DevTools protocol). Debian's `chromium` package when none is installed; CHROME names
# another binary.
set -euo pipefail
if [ -n "${CHROME:-}" ] && [ -x "$CHROME" ]; then exit 0; fi
for b in chromium chromium-browser google-chrome google-chrome-stable; do
  if command -v "$b" >/dev/null; then exit 0; fi
done
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
  echo "no Chromium found: install Debian's chromium package (or set CHROME to a Chrome/Chromium binary) for the studio's browser test" >&2
  exit 1
fi
echo "installing Chromium (Debian's chromium package) for the studio's browser test"
export DEBIAN_FRONTEND=noninteractive
apt-get install -y --no-install-recommends chromium >/dev/null || { apt-get update -q >/dev/null && apt-get install -y --no-install-recommends chromium >/dev/null; }
# The downloaded .debs are not needed once installed (a CI disk can be short: .ci/run).
apt-get clean
command -v chromium >/dev/null
