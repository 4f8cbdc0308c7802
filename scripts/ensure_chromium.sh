#!/usr/bin/env bash
# Make sure a headless Chromium is on this machine for the report's browser test
# (tests/campaign/test_browser.py). Uses Debian's chromium package: installed with apt when
# missing and we are root; otherwise says what to do. Never fails the build: without a
# browser the browser test skips with the reason.
set -u
for b in chromium chromium-browser google-chrome; do
    if command -v "$b" >/dev/null 2>&1; then
        exit 0
    fi
done
if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure_chromium: no chromium found; install it (Debian: apt-get install chromium)" \
         "to run the report's browser test, which is skipped without it" >&2
    exit 0
fi
echo "ensure_chromium: installing Debian's chromium package (for the report's browser test)" >&2
export DEBIAN_FRONTEND=noninteractive
if ! { apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium fonts-liberation >/dev/null; }; then
    echo "ensure_chromium: apt-get could not install chromium; the browser test will skip" >&2
fi
exit 0
