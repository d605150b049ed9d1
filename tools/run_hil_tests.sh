#!/usr/bin/env bash
# Run the HIL suite (tests/hil) where a CAN socket opens:
#   - natively on vcan0 when this host's kernel has SocketCAN (the suite creates vcan0 as root);
#   - otherwise twice: the whole suite natively on python-can's udp_multicast confined to
#     lo in a private network namespace (FRICTION_HIL_TRANSPORT=udp-loopback, 250 Hz), then
#     the tests marked `vcan` (the ones about the SocketCAN path: real-time timing, lockstep
#     bit-exactness, the README's demo, CiA 402 with the kernel-timed SYNC) inside the QEMU
#     guest of tools/vcan_vm.py, which boots with vcan0 up. The guest runs Python about
#     16-30x slower (TCG, one vCPU) and its vCPU stalls when the host is busy, so its
#     real-time tests run at FRICTION_HIL_RATE=25 Hz (native default: 250 Hz); running
#     everything there would take over 15 minutes.
# Extra arguments go to pytest.
# Environment: PY (python, default .venv/bin/python), HIL_GUEST_TIMEOUT (s, default 900).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
[[ $PY = /* ]] || PY="$PWD/$PY"

if "$PY" -c 'import sys; sys.path.insert(0, "tools"); import vcan_vm
sys.exit(0 if vcan_vm.host_has_socketcan() else 1)'; then
    echo "run_hil_tests: SocketCAN on this host: running tests/hil natively" >&2
    exec "$PY" -m pytest tests/hil "$@"
fi

echo "run_hil_tests: no SocketCAN on this host: tests/hil natively on udp-loopback" >&2
FRICTION_HIL_TRANSPORT=udp-loopback "$PY" -m pytest tests/hil -p no:cacheprovider "$@"
echo "run_hil_tests: and the vcan tests in the vcan0 guest" >&2
env_args=(-e "FRICTION_HIL_RATE=${FRICTION_HIL_RATE:-25}")
[[ -n ${FRICTION_HIL_RT_PRIORITY:-} ]] && env_args+=(-e "FRICTION_HIL_RT_PRIORITY=$FRICTION_HIL_RT_PRIORITY")
exec "$PY" tools/vcan_vm.py --timeout "${HIL_GUEST_TIMEOUT:-900}" "${env_args[@]}" -- \
    "$PY" -m pytest tests/hil -m vcan -p no:cacheprovider "$@"
