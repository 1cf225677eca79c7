#!/usr/bin/env bash
# What the tests need beyond the build (run by .ci/run after setup.sh): Chromium and
# chromium-driver for the browser tests of `rap serve`, and the PDDL plan validator
# (pddl-pyvalidator from PyPI) for the PDDL export's tests, in the cache folder. Safe to
# run again.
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

# The same cache folder as setup.sh; the tests look for the validator there.
cache="${RAP_CACHE_DIR:-${XDG_CACHE_HOME:+$XDG_CACHE_HOME/rap}}"
cache="${cache:-$HOME/.cache/rap}"
pyval="$cache/pyval"
if ! has_pyval "$pyval"; then
  echo "test-deps: installing the PDDL validator pddl-pyvalidator==0.1.5 into $pyval" >&2
  rm -rf "$pyval.part"
  mkdir -p "$cache" || fail "cannot write to $cache: set RAP_CACHE_DIR to a writable folder."
  python3 -m pip install --quiet --disable-pip-version-check --no-warn-script-location --root-user-action=ignore \
    --target "$pyval.part" "pddl-pyvalidator==0.1.5" ||
    fail "could not install pddl-pyvalidator==0.1.5 from PyPI (no network?): connect and run this again."
  rm -rf "$pyval" && mv "$pyval.part" "$pyval"
  has_pyval "$pyval" || fail "pddl-pyvalidator is installed in $pyval but does not import."
fi
