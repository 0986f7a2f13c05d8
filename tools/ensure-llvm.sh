#!/usr/bin/env bash
# Make sure a libLLVM newer than 15 is present for Mitsuba's llvm_* variants (DESIGN.md section 10).
# As root on Debian/Ubuntu it installs libllvm19 with apt-get; elsewhere it says what to install.
set -euo pipefail
find_llvm() {
    local d f v
    for d in /usr/lib/x86_64-linux-gnu /usr/lib/aarch64-linux-gnu /usr/lib64 /usr/lib /usr/local/lib \
             /usr/lib/llvm-*/lib /opt/homebrew/opt/llvm/lib /usr/local/opt/llvm/lib; do
        for f in "$d"/libLLVM-[0-9]*.so "$d"/libLLVM.so.[0-9]* "$d"/libLLVM.dylib; do
            [ -e "$f" ] || continue
            v=$(basename "$f" | sed -E 's/^libLLVM[-.]?(so\.)?([0-9]+).*/\2/')
            case "$v" in ''|*[!0-9]*) [ "${f##*.}" = dylib ] && { echo "$f"; return 0; }; continue;; esac
            if [ "$v" -gt 15 ]; then echo "$f"; return 0; fi
        done
    done
    return 1
}
if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -e "$DRJIT_LIBLLVM_PATH" ]; then
    echo "libLLVM: $DRJIT_LIBLLVM_PATH (DRJIT_LIBLLVM_PATH)"
    exit 0
fi
if lib=$(find_llvm); then
    echo "libLLVM: $lib"
    exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "no libLLVM > 15 found: installing libllvm19 with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    if ! apt-get install -y -qq libllvm19 >/dev/null; then
        apt-get install -y -qq libllvm17 >/dev/null || apt-get install -y -qq libllvm16 >/dev/null
    fi
    lib=$(find_llvm) || { echo "error: apt-get ran but no libLLVM > 15 was found" >&2; exit 1; }
    echo "libLLVM: $lib"
    exit 0
fi
cat >&2 <<MSG
error: Mitsuba's llvm_* variants need libLLVM 16 or newer (LLVM 15 aborts), and none was found.
  Debian/Ubuntu:  sudo apt-get install libllvm19
  Fedora:         sudo dnf install llvm-libs
  macOS:          brew install llvm
Or point DRJIT_LIBLLVM_PATH at an existing libLLVM.so of version 16 or newer.
MSG
exit 1
