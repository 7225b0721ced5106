#!/usr/bin/env bash
# The Debian 12 packages `make firmware-check` needs (hardware/check_firmware.py): avr-gcc and avr-libc,
# the Arduino AVR core, libsimavr for the harness, a host C compiler. Installs the missing ones and does
# nothing when all are there (no apt-get update either); quiet unless it installs. Root or sudo.
set -euo pipefail
PACKAGES=(gcc-avr binutils-avr avr-libc arduino-core-avr libsimavr-dev gcc libc6-dev)
missing=()
for p in "${PACKAGES[@]}"; do
  [ "$(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null)" = installed ] || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
sudo=()
[ "$(id -u)" -eq 0 ] || sudo=(sudo)
echo "install_firmware_deps: installing ${missing[*]}"
"${sudo[@]}" apt-get update -qq
DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
