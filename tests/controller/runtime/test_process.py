"""Node process plumbing (controller/runtime/process.py): the stop signal."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from controller.runtime.process import Stop

# What python-can's udp_multicast receive does around its decoder (a real SIGTERM to this
# child lands inside it): every Exception becomes CanOperationError. CI once saw a drive
# take its SIGTERM for a bad datagram this way, run on and be killed, its record unfinished.
CHILD = textwrap.dedent("""
    import os, signal, time
    import can
    from controller.runtime.process import Stop, install_signal_handlers

    install_signal_handlers(lambda: None)
    try:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        except Exception as exc:
            raise can.CanOperationError("could not unpack received message") from exc
    except Stop as stop:
        print("stopped", stop.args[0])
""")


def test_stop_is_no_exception_a_library_could_swallow() -> None:
    assert not issubclass(Stop, Exception)


def test_sigterm_inside_a_library_call_that_catches_exception_still_stops() -> None:
    got = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True,
                         timeout=60)
    assert got.returncode == 0, got.stderr
    assert got.stdout.split() == ["stopped", "15"]
