#!/usr/bin/env bash
# Install the Cortex-M cross toolchain (gcc-arm-none-eabi + newlib) and qemu-system-arm
# with apt when any of them is missing. Idempotent and quiet: prints one line when it
# installs, nothing when everything is there. Needs root to install; without root and
# with tools missing it exits 1 with a one-line reason (callers fail, never skip).
#   tools/ensure_arm_tools.sh          (used by .ci/run and tests/firmware_ref)
set -euo pipefail
have() {
    command -v arm-none-eabi-gcc >/dev/null 2>&1 &&
        command -v qemu-system-arm >/dev/null 2>&1 &&
        # newlib: the semihosted replay links against libc/librdimon of the toolchain
        [ -n "$(arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -print-file-name=librdimon.a 2>/dev/null | grep /)" ]
}
have && exit 0
if [ "$(id -u)" != 0 ]; then
    echo "ensure_arm_tools: arm-none-eabi-gcc/newlib/qemu-system-arm missing and not root" >&2
    exit 1
fi
echo "installing gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm (apt)" >&2
export DEBIAN_FRONTEND=noninteractive
# one installer at a time (apt's own lock), however many callers race here
exec 9>/tmp/ensure_arm_tools.lock
flock 9
if ! have; then
    { apt-get update -qq &&
        apt-get install -y -qq --no-install-recommends gcc-arm-none-eabi \
            libnewlib-arm-none-eabi qemu-system-arm; } >/tmp/ensure_arm_tools.log 2>&1 || {
        echo "ensure_arm_tools: apt-get failed, see /tmp/ensure_arm_tools.log" >&2
        exit 1
    }
fi
have || { echo "ensure_arm_tools: tools still missing after apt-get install" >&2; exit 1; }
