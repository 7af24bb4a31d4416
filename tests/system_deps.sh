#!/usr/bin/env bash
# What the tests need from the system, installed where missing: Debian's chromium (browser
# tests drive it at /usr/bin/chromium), cmake and g++ (the firmware's host build). Run by
# `make test` before pytest; installs with apt-get when root, else says in one line what to do.
set -euo pipefail
need=()
[ -x /usr/bin/chromium ] || need+=(chromium)
command -v cmake >/dev/null 2>&1 || need+=(cmake)
command -v g++ >/dev/null 2>&1 || need+=(g++)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ]; then
  apt=(apt-get)
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  apt=(sudo -n apt-get)
else
  echo "make test needs ${need[*]}: run 'sudo apt-get install -y ${need[*]}' (or make test as root) and try again" >&2
  exit 1
fi
echo "installing ${need[*]} for the tests (apt-get)"
export DEBIAN_FRONTEND=noninteractive
"${apt[@]}" update -qq
"${apt[@]}" install -y -qq "${need[@]}" >/dev/null
