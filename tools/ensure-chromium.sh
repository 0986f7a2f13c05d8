#!/usr/bin/env bash
# Headless Chromium and its driver for the report viewer's browser test (tests/eval/test_report_html.py).
# As root on Debian/Ubuntu it installs chromium and chromium-driver with apt-get; elsewhere it
# says what to install, and the browser test skips, saying why.
set -uo pipefail
if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then
    echo "chromium: $(command -v chromium), chromedriver: $(command -v chromedriver)"
    exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "no chromium/chromedriver found: installing chromium and chromium-driver with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    if apt-get install -y -qq chromium chromium-driver >/dev/null 2>&1 || \
       { apt-get update -qq && apt-get install -y -qq chromium chromium-driver >/dev/null; }; then
        echo "chromium: $(command -v chromium), chromedriver: $(command -v chromedriver)"
        exit 0
    fi
fi
echo "note: no chromium and chromedriver (Debian/Ubuntu: sudo apt-get install chromium chromium-driver);" \
     "the report viewer's browser test will be skipped" >&2
exit 0
