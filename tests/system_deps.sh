#!/usr/bin/env bash
# What the project needs from the system, installed where missing: cmake and g++ (the
# firmware's host build, which the simulation runs in the loop) and, for the tests, Debian's
# chromium (browser tests drive it at /usr/bin/chromium). `tests/system_deps.sh build` checks
# only the build tools (`make serve`); `make test` runs it bare, before pytest. Installs with
# apt-get when root, else says in one line what to do.
set -euo pipefail
what=${1:-test}
need=()
[ "$what" = build ] || [ -x /usr/bin/chromium ] || need+=(chromium)
command -v cmake >/dev/null 2>&1 || need+=(cmake)
command -v g++ >/dev/null 2>&1 || need+=(g++)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ]; then
  apt=(apt-get)
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  apt=(sudo -n apt-get)
else
  echo "make ${what/build/serve} needs ${need[*]}: run 'sudo apt-get install -y ${need[*]}' (or make as root) and try again" >&2
  exit 1
fi
echo "installing ${need[*]} (apt-get)"
export DEBIAN_FRONTEND=noninteractive
"${apt[@]}" update -qq
"${apt[@]}" install -y -qq "${need[@]}" >/dev/null
