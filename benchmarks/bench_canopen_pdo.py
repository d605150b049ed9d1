"""The CiA 402 master's cyclic path at 1 kHz: canopen's PDO callbacks against the direct
path (frames read from the bus, precompiled codecs), in the same run.

    python benchmarks/bench_canopen_pdo.py [--seconds 20] [--rate 1000] [--transport auto]

Each path runs its own session with the emulated drive (`python -m plant_emulator --drive
cia402`) as a process and the master in this process, both with the same set-up and walk
(`controller.drives.cia402.Cia402Master.open`), SYNC timed by the interface, and the same
law (static compensator on the ramp):

- canopen: the library's notifier thread calls back on every TPDO
  (`PdoMap.add_callback`); on TPDO2 the callback steps the law, sets the RPDO's variables
  (`rpdo["Target torque"].raw = ...`) and `transmit()`s it;
- direct: `bus.recv` in the main loop, `Cia402Master.on_frame` / `command`.

It prints the drive's late ticks (no new RPDO before the next SYNC: the deadline the
drive sees), the master's time from the TPDO2's kernel timestamp to the RPDO sent, and
the master's CPU.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import can

from controller.bench.processes import Session
from controller.bus.canopen import eds
from controller.drives.canopen_setup import Cia402Settings
from controller.drives.cia402 import Cia402Master
from controller.fixed.registry import ControlSpec
from controller.node import ControlLaw
from controller.runtime.timing import ClockMap, latency_stats, now_ns

NODE = 5


def _cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def run_path(path: str, seconds: float, rate: float, transport: str, out: Path) -> dict:
    law = ControlLaw(ControlSpec("ramp", "static", rate))
    latencies: list[int] = []
    clock = ClockMap()
    with Session(out, transport) as sess:
        sess.spawn("drive", ["-m", "plant_emulator", "--drive", "cia402", "--node-id",
                             str(NODE), "--log", str(out / "drive.csv"), "--summary",
                             str(out / "drive.json"), "--exit-on-session-end"])
        bus = sess.open_bus()
        settings = Cia402Settings(NODE)
        od = settings.object_dictionary()
        drive = Cia402Master(bus, settings, round(1e9 / rate), settings.axis_scaling(od, 40),
                            od)
        drive.warm_up()
        first = drive.open()
        assert first is not None
        tick = [0]
        cpu0, t0 = _cpu(), time.monotonic()
        if path == "direct":
            drive.command(0, law.step(0, first.x, first.v)[0])
            while time.monotonic() - t0 < seconds:
                msg = bus.recv(0.1)
                if msg is None:
                    continue
                sample = drive.on_frame(msg, now_ns())
                if sample is not None:
                    u = law.step(sample.tick, sample.x, sample.v)[0]
                    drive.command(sample.tick, u)
                    latencies.append(now_ns() - sample.kernel_ns)
        else:
            import canopen

            network = drive.network
            node = network[NODE]
            rpdo, tpdo1 = node.rpdo[1], node.tpdo[1]
            scaling = drive.scaling

            def on_tpdo2(pdo_map: canopen.pdo.PdoMap) -> None:
                kernel = clock.to_mono_ns(pdo_map.timestamp or time.time())
                tick[0] += 1
                x = scaling.metres(tpdo1["Position actual value"].raw)
                v = scaling.metres(pdo_map["Velocity actual value"].raw)
                u = law.step(tick[0], x, v)[0]
                rpdo["Controlword"].raw = 0x0F
                rpdo["Target torque"].raw = scaling.torque_permille(u)
                rpdo.transmit()
                latencies.append(now_ns() - kernel)

            rpdo["Controlword"].raw = 0x0F
            rpdo["Target torque"].raw = 0
            node.tpdo[2].add_callback(on_tpdo2)
            network.notifier = can.Notifier(bus, network.listeners, 0.1)
            time.sleep(seconds)
            network.notifier.stop(2.0)
            network.notifier = None
        cpu = _cpu() - cpu0
        wall = time.monotonic() - t0
        drive.close(None)  # type: ignore[arg-type]
        bus.shutdown()
        sess.children[-1].proc.wait(30)
    summary = json.loads((out / "drive.json").read_text())
    return {"ticks": summary["ticks"], "late": summary["deadline_misses"],
            "latency": latency_stats(latencies), "cpu": cpu / wall}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--transport", default="auto",
                    choices=("auto", "socketcan", "udp-loopback"))
    args = ap.parse_args()
    eds.load_od(node_id=NODE)  # fail early on a broken EDS
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for path in ("canopen", "direct"):
            results[path] = run_path(path, args.seconds, args.rate, args.transport,
                                     Path(tmp) / path)
    print(f"CiA 402 master cyclic path, {args.seconds:g} s at {args.rate:g} Hz each "
          f"(emulated drive, SYNC timed by the interface, static compensator)")
    print(f"  {'path':<9}{'ticks':>7}{'late':>7}{'late %':>8}  TPDO2 -> RPDO us "
          f"{'p50':>6}{'p99':>7}{'p99.9':>7}{'max':>8}  CPU")
    for path, r in results.items():
        st = r["latency"]
        share = 100 * r["late"] / max(1, r["ticks"])
        print(f"  {path:<9}{r['ticks']:>7}{r['late']:>7}{share:>7.2f}%  {'':<15}"
              f"{st.p50:>6.0f}{st.p99:>7.0f}{st.p99_9:>7.0f}{st.max:>8.0f}  "
              f"{100 * r['cpu']:.0f} %")
    c, d = results["canopen"], results["direct"]
    print(f"  direct / canopen: p99 {d['latency'].p99 / c['latency'].p99:.2f}x, late ticks "
          f"{d['late']} vs {c['late']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
