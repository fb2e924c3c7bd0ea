#!/usr/bin/env bash
# System needs of the project (Debian). Mitsuba's llvm_ad_rgb variant needs LLVM >= 19: with Debian 12's
# system LLVM 14/15 it crashes ("Cannot select: fminimum"). We install Debian's libllvm19 when we can
# (root + apt-get); otherwise rigsim falls back to the slower scalar_rgb variant and says so.
set -u
if ls /usr/lib/*/libLLVM.so.19* /usr/lib/*/libLLVM-19.so* >/dev/null 2>&1; then
  exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "[sysdeps] installing libllvm19 for Mitsuba's llvm_ad_rgb variant"
  export DEBIAN_FRONTEND=noninteractive
  if ! apt-get install -y -qq libllvm19 >/dev/null 2>&1; then
    apt-get update -qq >/dev/null 2>&1 || true
    apt-get install -y -qq libllvm19 >/dev/null 2>&1 || \
      echo "[sysdeps] WARNING: could not install libllvm19; rendering will use Mitsuba's scalar_rgb (about 3x slower)"
  fi
else
  echo "[sysdeps] WARNING: libllvm19 is missing and we are not root: rendering will use Mitsuba's scalar_rgb" \
       "variant (about 3x slower). As root: apt-get install libllvm19"
fi
exit 0
