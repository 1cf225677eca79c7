#!/usr/bin/env bash
# What the tests need beyond the build (run by .ci/run after setup.sh): Chromium and
# chromium-driver for the browser tests of `rap serve`. Safe to run again.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
# shellcheck source=detect.sh
. "$here/detect.sh"

fail() {
  echo "test-deps: $*" >&2
  exit 1
}

if ! has_browser; then
  command -v apt-get >/dev/null 2>&1 ||
    fail "the browser tests need Chromium and chromedriver and there is no apt-get: install them, or set CHROMIUM and CHROMEDRIVER to their paths, and run this again."
  sudo="$(apt_runner)" ||
    fail "the browser tests need chromium and chromium-driver: run this as root or install sudo, or install them yourself (apt-get install chromium chromium-driver)."
  echo "test-deps: installing chromium and chromium-driver" >&2
  $sudo apt-get update -qq ||
    fail "apt-get update failed (no network?): install chromium and chromium-driver yourself and run this again."
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends chromium chromium-driver >/dev/null ||
    fail "apt-get install chromium chromium-driver failed: install them yourself and run this again."
  has_browser || fail "chromium and chromium-driver are installed but chromium or chromedriver is not on PATH: set CHROMIUM and CHROMEDRIVER."
fi
