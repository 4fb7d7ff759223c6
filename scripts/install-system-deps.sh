#!/usr/bin/env bash
# Installs the C toolchains and emulators the firmware tests use, from Debian's packages.
# Runs only as root (CI and the project's machines); elsewhere it says what is missing.
set -eu
need=()
have() { command -v "$1" >/dev/null 2>&1; }
have clang-14 || need+=(clang-14 libclang-rt-14-dev)
have arm-linux-gnueabi-gcc || need+=(gcc-arm-linux-gnueabi libc6-dev-armel-cross)
have arm-none-eabi-gcc || need+=(gcc-arm-none-eabi libnewlib-arm-none-eabi)
have qemu-arm || need+=(qemu-user)
have qemu-system-arm || need+=(qemu-system-arm)
have cppcheck || need+=(cppcheck)
have valgrind || need+=(valgrind)
have frama-c || need+=(frama-c-base)
# WP's provers (make prove, firmware_tests/test_prove.py): Why3 with Z3.
have why3 || need+=(why3)
have z3 || need+=(z3)
have cmake || need+=(cmake)
detect_provers() {
  # WP finds its provers through Why3's configuration.
  if have why3 && [ ! -f "${WHY3CONFIG:-$HOME/.why3.conf}" ]; then why3 config detect >/dev/null; fi
}
[ ${#need[@]} -eq 0 ] && { detect_provers; exit 0; }
if [ "$(id -u)" != 0 ]; then
  echo "install-system-deps: not root; missing Debian packages: ${need[*]}" >&2
  echo "install-system-deps: tests that need them will be skipped" >&2
  exit 0
fi
echo "install-system-deps: installing ${need[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
detect_provers
