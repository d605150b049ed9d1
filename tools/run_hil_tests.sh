#!/usr/bin/env bash
# Run the HIL suite (tests/hil) where a CAN socket opens, and with `--beside CMD` the host
# suite CMD too:
#   - natively on vcan0 when this host's kernel has SocketCAN (the suite creates vcan0 as
#     root), after CMD;
#   - otherwise twice: the whole suite natively on python-can's udp_multicast confined to lo
#     in a private network namespace (FRICTION_HIL_TRANSPORT=udp-loopback, 250 Hz), and the
#     tests marked `vcan` (the ones about the SocketCAN path: real-time timing on the
#     kernel's timestamps, lockstep on raw sockets, the broadcast manager's SYNC, the
#     README's demo and node commands; each file says why its marked tests must run there)
#     inside the QEMU guest of tools/vcan_vm.py, which boots with vcan0 up. The guest runs
#     Python about 16-30x slower (TCG) and its vCPU stalls when the host is busy; it
#     measures its pace against the host's (tests/hil/pace.py) and runs its real-time tests
#     at 10 Hz, or lower on a slower guest, saying so (tests/hil/conftest.py).
# The guest has one vCPU: it boots first and runs beside CMD, which (at nice 0) stalls a
# QEMU at nice -10 no more than any other host load does (the guest's timing tests judge
# the loop against the stalls its sentinels see); the native run comes after both, as its
# nodes run at SCHED_FIFO ahead of QEMU (side by side, the guest's CiA 402 real-time test
# missed its loop budget in one run of two, also at 10 Hz). The guest's output is printed
# when it ends. Before the guest boots, the project and the virtualenv are byte-compiled
# here (the environment may set PYTHONDONTWRITEBYTECODE; under TCG compiling is 20x
# dearer), and the guest's nodes fork from a preloaded server (controller/bench/launcher.py).
# Extra arguments go to the HIL suite's pytest.
# Environment: PY (python, default .venv/bin/python), HIL_GUEST_TIMEOUT (s, default 1500),
# HIL_GUEST_SMP (guest vCPUs, default 1: with two, a host preemption of one vCPU stalls a
# node but not the stall sentinel on the other, and counts as the loop's miss: 23 and 47
# loop misses of 1000 at 25 Hz were measured with two on a loaded host), HIL_GUEST_NICE
# (QEMU's niceness, default -10 as root: unrelated host load does not stall the vCPUs the
# guest's real-time tests run on, as a HIL machine is not shared with a compile job),
# HIL_GUEST_CPU_PERCENT (at most that share of one host CPU for QEMU, a cgroup quota as
# root: 50 makes the guest twice as slow, to check that the suite holds on a slower one).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
[[ $PY = /* ]] || PY="$PWD/$PY"

beside=""
if [[ ${1:-} = --beside ]]; then
    beside=$2
    shift 2
fi
host_rc=0
run_beside() {
    [[ -z $beside ]] || bash -c "$beside" || host_rc=$?
}

if "$PY" -c 'import sys; sys.path.insert(0, "tools"); import vcan_vm
sys.exit(0 if vcan_vm.host_has_socketcan() else 1)'; then
    run_beside
    echo "run_hil_tests: SocketCAN on this host: running tests/hil natively" >&2
    hil_rc=0
    "$PY" -m pytest tests/hil "$@" || hil_rc=$?
    echo "run_hil_tests: the host suite exits $host_rc, the HIL suite $hil_rc" >&2
    [[ $host_rc = 0 && $hil_rc = 0 ]]
    exit
fi

echo "run_hil_tests: no SocketCAN on this host: the vcan tests in the vcan0 guest" \
     "${beside:+"beside the host suite "}then tests/hil natively on udp-loopback" >&2
t0=$SECONDS
# qemu (apt) and the kernel kit first: the host suite's tests of tools/vcan_vm.py use them too
"$PY" tools/vcan_vm.py --prepare-only >/dev/null
"$PY" - <<'EOF'
import compileall, pathlib, sys, sysconfig
roots = ["controller", "plant_emulator", "tests", "tools", sysconfig.get_paths()["purelib"]]
ok = all(compileall.compile_dir(r, quiet=2, workers=0) for r in roots if pathlib.Path(r).is_dir())
sys.exit(0 if ok else 1)
EOF
# at QEMU's niceness, before anything else loads the host, so a loaded host does not make
# the guest look fast beside it
nice_pace=()
[[ $(id -u) = 0 ]] && nice_pace=(nice -n "${HIL_GUEST_NICE:--10}")
pace=$("${nice_pace[@]}" "$PY" tests/hil/pace.py)
echo "run_hil_tests: guest kit ready and byte-compiled in $((SECONDS - t0)) s; host pace ${pace} s" >&2

timeout=${HIL_GUEST_TIMEOUT:-1500}
env_args=(-e "FRICTION_HIL_HOST_PACE_S=$pace")
[[ -n ${FRICTION_HIL_RATE:-} ]] && env_args+=(-e "FRICTION_HIL_RATE=$FRICTION_HIL_RATE")
[[ -n ${FRICTION_HIL_RT_PRIORITY:-} ]] && env_args+=(-e "FRICTION_HIL_RT_PRIORITY=$FRICTION_HIL_RT_PRIORITY")
# only the files that hold vcan tests: the guest need not import (under TCG) the others
mapfile -t files < <(grep -l "pytest.mark.vcan" tests/hil/test_*.py)
guest_log=$(mktemp -t vcan-guest.XXXXXX.log)
quota=()
[[ -n ${HIL_GUEST_CPU_PERCENT:-} ]] && quota=(--cpu-percent "$HIL_GUEST_CPU_PERCENT")
"$PY" tools/vcan_vm.py --timeout "$timeout" --smp "${HIL_GUEST_SMP:-1}" \
    --nice "${HIL_GUEST_NICE:--10}" "${quota[@]}" "${env_args[@]}" -- \
    "$PY" -m pytest "${files[@]}" -m vcan -p no:cacheprovider "$@" >"$guest_log" 2>&1 &
guest_pid=$!
trap 'kill "$guest_pid" 2>/dev/null || true' EXIT
echo "run_hil_tests: the vcan tests run in the vcan0 guest (8-12 min on a 2-core host;" \
     "stopped after ${timeout} s); its output ($guest_log) follows when it ends" >&2
run_beside
guest_rc=0
wait "$guest_pid" || guest_rc=$?
trap - EXIT
echo "run_hil_tests: ---- the vcan0 guest ($guest_log) ----" >&2
cat "$guest_log"
echo "run_hil_tests: ---- the vcan0 guest exits $guest_rc; tests/hil natively on udp-loopback" >&2

native_rc=0
FRICTION_HIL_TRANSPORT=udp-loopback "$PY" -m pytest tests/hil -p no:cacheprovider "$@" \
    || native_rc=$?
echo "run_hil_tests: ${beside:+"the host suite exits $host_rc, "}the guest's vcan tests" \
     "$guest_rc, the native run's $native_rc" >&2
[[ $host_rc = 0 && $guest_rc = 0 && $native_rc = 0 ]]
