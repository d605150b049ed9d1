#!/usr/bin/env python3
"""Run a command inside a throw-away QEMU guest that has a real SocketCAN ``vcan0``.

For hosts whose kernel lacks SocketCAN. The guest boots Debian's stock kernel
(``linux-image-amd64``) under TCG with a busybox initramfs, mounts the host's root
read-only over virtio-9p (with a tmpfs overlay) and the work folder read-write at its
host path, loads can/can_raw/can_bcm/vcan, brings up ``vcan0`` and runs the command chrooted
into the host's root, so the host's virtualenv works unchanged. The command's stdout
and stderr stream to the host's and its exit code is returned. The guest has no
network interface (``-nic none``). The guest kernel boots with ``preempt=full`` (Debian's
kernel is PREEMPT_DYNAMIC, default voluntary), so a SCHED_FIFO task is not held off by
long kernel paths of other tasks (process exit, 9p): the longest stall a FIFO 99 task saw
around a HIL run fell from 47 to 23 ms (one 40 s run each).

The kernel kit (vmlinux, modules, initramfs) is cached under
``${XDG_CACHE_HOME:-~/.cache}/friction-hil/vcan-kit/<kernel-version>/``; missing host
tools (qemu-system-x86) are installed with apt.

Usage: ``python tools/vcan_vm.py [--workdir DIR] [--timeout S] [--mem MB]
[--prepare-only] [--verbose] [-e NAME=VALUE] -- CMD [ARGS...]``
"""

from __future__ import annotations

import argparse
import codecs
import contextlib
import gzip
import hashlib
import io
import json
import lzma
import os
import re
import shlex
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO

QEMU = "qemu-system-x86_64"
KERNEL_META_PACKAGE = "linux-image-amd64"
INIT_SCRIPT = Path(__file__).with_name("vcan_vm_init.sh")
# Modules the guest needs; their dependencies are added from each .ko's modinfo.
#: can_bcm: python-can's socketcan send_periodic (the CiA 402 master's kernel-timed SYNC
#: and heartbeat) goes through the broadcast manager.
GUEST_MODULES = ("virtio_pci", "9pnet_virtio", "9p", "overlay", "can", "can_raw", "can_bcm",
                 "vcan")
ENV_PASSTHROUGH = ("PATH", "HOME", "PYTHONPATH")
KERNEL_ARGS = "console=ttyS0 panic=-1 mitigations=off preempt=full"
#: With more than one vCPU the guest's kernel distrusts the TSC (its sync check fails
#: under TCG) and falls back to the HPET, whose every read is an emulated MMIO access
#: (5.4 against 3.5 us per clock read, measured); TCG's TSCs all follow the host clock.
SMP_KERNEL_ARGS = " tsc=reliable clocksource=tsc"
KERNEL_QUIET = " quiet loglevel=0"
EXIT_TIMEOUT = 124
EXIT_GUEST_ERROR = 125


class GuestError(RuntimeError):
    """The guest failed to boot or to report the command's exit code."""


class GuestTimeout(GuestError):
    """The guest did not finish within the timeout and was killed."""


def _step(msg: str) -> None:
    print(f"vcan_vm: {msg}", file=sys.stderr, flush=True)


def host_has_socketcan() -> bool:
    """True if this host's kernel can open an AF_CAN raw socket."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError:
        return False
    return True


# --- host setup (apt) -------------------------------------------------------------

_apt_updated = False


def _run(cmd: Sequence[str], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive", LC_ALL="C")
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, check=False)


def _apt_update() -> None:
    global _apt_updated
    if _apt_updated:
        return
    _step("apt-get update")
    res = _run(["apt-get", "update", "-q"])
    if res.returncode:
        raise GuestError(f"apt-get update failed:\n{res.stdout}{res.stderr}")
    _apt_updated = True


def _apt_retry(cmd: Sequence[str], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run an apt command; on failure refresh the package lists once and retry."""
    res = _run(cmd, cwd)
    if res.returncode and not _apt_updated:
        _apt_update()
        res = _run(cmd, cwd)
    if res.returncode:
        raise GuestError(f"{' '.join(cmd)} failed:\n{res.stdout}{res.stderr}")
    return res


def _ensure_qemu() -> str:
    """Path of qemu-system-x86_64, installing qemu-system-x86 with apt when missing."""
    path = shutil.which(QEMU)
    if path:
        return path
    if os.geteuid() != 0:
        raise GuestError(f"{QEMU} is missing; run: apt-get install qemu-system-x86")
    _step("installing qemu-system-x86 (apt)")
    _apt_retry(["apt-get", "install", "-y", "-q", "--no-install-recommends", "qemu-system-x86"])
    path = shutil.which(QEMU)
    if not path:
        raise GuestError(f"{QEMU} still missing after installing qemu-system-x86")
    return path


def _kernel_package(allow_update: bool) -> str | None:
    """The package linux-image-amd64 depends on, e.g. linux-image-6.1.0-58-amd64.

    The answer is memoised in the cache against the mtime of apt's package lists,
    since apt-cache takes about half a second.
    """
    lists = Path("/var/lib/apt/lists")
    memo = cache_root() / "kernel-package.json"
    key = lists.stat().st_mtime_ns if lists.is_dir() else 0
    try:
        saved = json.loads(memo.read_text())
        if saved["lists_mtime_ns"] == key:
            return str(saved["package"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    for attempt in range(2):
        res = _run(["apt-cache", "depends", KERNEL_META_PACKAGE])
        found = re.search(r"Depends:\s*(linux-image-\S+)", res.stdout)
        if found:
            package = found.group(1)
            key = lists.stat().st_mtime_ns if lists.is_dir() else 0
            memo.parent.mkdir(parents=True, exist_ok=True)
            tmp = memo.with_suffix(f".tmp{os.getpid()}")
            tmp.write_text(json.dumps({"lists_mtime_ns": key, "package": package}) + "\n")
            os.replace(tmp, memo)
            return package
        if attempt == 0 and allow_update and not _apt_updated and os.geteuid() == 0:
            _apt_update()
    return None


def _apt_download(package: str, dest: Path) -> Path:
    _step(f"downloading {package} (apt-get download)")
    _apt_retry(["apt-get", "download", "-q", package], cwd=dest)
    debs = sorted(dest.glob(f"{package}_*.deb"))
    if not debs:
        raise GuestError(f"apt-get download {package} produced no .deb")
    return debs[-1]


def _deb_extract(deb: Path, dest: Path) -> None:
    res = _run(["dpkg-deb", "-x", str(deb), str(dest)])
    if res.returncode:
        raise GuestError(f"dpkg-deb -x {deb.name} failed:\n{res.stderr}")


# --- ELF, bzImage and module helpers ----------------------------------------------


def _elf_phdrs(data: bytes) -> list[tuple[int, int, int]]:
    """(type, offset, filesz) of each program header of a 64-bit little-endian ELF."""
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise ValueError("not a 64-bit little-endian ELF file")
    (phoff,) = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    out = []
    for i in range(phnum):
        p_type, _flags, p_offset, _va, _pa, p_filesz = struct.unpack_from(
            "<IIQQQQ", data, phoff + i * phentsize
        )
        out.append((p_type, p_offset, p_filesz))
    return out


def _elf_section(data: bytes, name: str) -> bytes | None:
    """Contents of the named section of a 64-bit little-endian ELF file."""
    (shoff,) = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    heads = [struct.unpack_from("<IIQQQQ", data, shoff + i * shentsize) for i in range(shnum)]
    str_off, str_size = heads[shstrndx][4], heads[shstrndx][5]
    names = data[str_off : str_off + str_size]
    for sh_name, _type, _flags, _addr, offset, size in heads:
        if names[sh_name : names.index(b"\0", sh_name)].decode() == name:
            return data[offset : offset + size]
    return None


def _has_pvh_note(vmlinux: bytes) -> bool:
    """True if the ELF has XEN_ELFNOTE_PHYS32_ENTRY, which QEMU needs to boot it."""
    for p_type, offset, size in _elf_phdrs(vmlinux):
        if p_type != 4:  # PT_NOTE
            continue
        pos, end = offset, offset + size
        while pos + 12 <= end:
            namesz, descsz, n_type = struct.unpack_from("<III", vmlinux, pos)
            name = vmlinux[pos + 12 : pos + 12 + namesz]
            if name.rstrip(b"\0") == b"Xen" and n_type == 18:
                return True
            pos += 12 + (namesz + 3) // 4 * 4 + (descsz + 3) // 4 * 4
    return False


def _is_static_elf(data: bytes) -> bool:
    return all(p_type != 3 for p_type, _o, _s in _elf_phdrs(data))  # no PT_INTERP


def _extract_vmlinux(bzimage: bytes) -> bytes | None:
    """The uncompressed ELF vmlinux inside a bzImage (xz, gzip or zstd payload)."""
    if bzimage[0x202:0x206] != b"HdrS":
        return None
    setup_sects = bzimage[0x1F1] or 4
    payload_offset, payload_length = struct.unpack_from("<II", bzimage, 0x248)
    start = (setup_sects + 1) * 512 + payload_offset
    payload = bzimage[start : start + payload_length]
    if payload.startswith(b"\xfd7zXZ\x00"):
        data = lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(payload)
    elif payload.startswith(b"\x1f\x8b"):
        data = zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(payload)
    elif payload.startswith(b"\x28\xb5\x2f\xfd") and shutil.which("zstd"):
        res = subprocess.run(["zstd", "-dc"], input=payload, capture_output=True, check=False)
        data = res.stdout
    else:
        return None
    return data if data.startswith(b"\x7fELF") else None


def _modinfo(ko: bytes) -> dict[str, str]:
    section = _elf_section(ko, ".modinfo") or b""
    info: dict[str, str] = {}
    for item in section.split(b"\0"):
        key, sep, value = item.decode(errors="replace").partition("=")
        if sep and key not in info:
            info[key] = value
    return info


def _read_module(path: Path) -> bytes:
    """Module bytes, decompressing .ko.xz / .ko.gz / .ko.zst."""
    raw = path.read_bytes()
    if path.suffix == ".xz":
        return lzma.decompress(raw)
    if path.suffix == ".gz":
        return gzip.decompress(raw)
    if path.suffix == ".zst":
        res = subprocess.run(["zstd", "-dc"], input=raw, capture_output=True, check=False)
        if res.returncode:
            raise GuestError(f"cannot decompress {path} (is zstd installed?)")
        return res.stdout
    return raw


def _mod_name(path: Path) -> str:
    return path.name.split(".ko")[0].replace("-", "_")


def _resolve_modules(moddir: Path, wanted: Iterable[str]) -> list[tuple[str, bytes]]:
    """(file name, bytes) of the wanted modules and their deps, in load order."""
    index = {_mod_name(p): p for p in moddir.rglob("*.ko*")}
    builtin_file = moddir / "modules.builtin"
    builtin = set()
    if builtin_file.exists():
        builtin = {_mod_name(Path(line)) for line in builtin_file.read_text().split()}
    order: list[tuple[str, bytes]] = []
    done: set[str] = set()

    def visit(name: str, chain: tuple[str, ...]) -> None:
        name = name.replace("-", "_")
        if name in done or name in builtin:
            return
        if name in chain:
            raise GuestError(f"module dependency cycle: {' -> '.join((*chain, name))}")
        if name not in index:
            raise GuestError(f"kernel module {name} not found in {moddir}")
        data = _read_module(index[name])
        for dep in filter(None, _modinfo(data).get("depends", "").split(",")):
            visit(dep, (*chain, name))
        done.add(name)
        order.append((f"{name}.ko", data))

    for name in wanted:
        visit(name, ())
    return order


def _cpio(entries: Iterable[tuple[str, int, bytes, int]]) -> bytes:
    """A cpio 'newc' archive of (name, mode, data, rdev) entries (rdev = major<<8|minor)."""
    out = bytearray()

    def add(ino: int, name: str, mode: int, data: bytes, rdev: int) -> None:
        raw = name.encode() + b"\0"
        fields = (ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev >> 8, rdev & 0xFF, len(raw), 0)
        out.extend(b"070701" + b"".join(b"%08X" % f for f in fields) + raw)
        out.extend(b"\0" * (-len(out) % 4) + data)
        out.extend(b"\0" * (-len(out) % 4))

    for ino, (name, mode, data, rdev) in enumerate(entries, start=1):
        add(ino, name, mode, data, rdev)
    add(0, "TRAILER!!!", 0, b"", 0)
    return bytes(out)


# --- the kit ----------------------------------------------------------------------


def cache_root() -> Path:
    """``${XDG_CACHE_HOME:-~/.cache}/friction-hil/vcan-kit``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "friction-hil" / "vcan-kit"


def _kit_complete(kit: Path) -> bool:
    """A finished kit that has every module of GUEST_MODULES (an older kit lacks some)."""
    try:
        meta = json.loads((kit / "kit.json").read_text())
    except (OSError, ValueError):
        return False
    return {f"{m}.ko" for m in GUEST_MODULES} <= set(meta.get("modules", ()))


def _build_kit(package: str, kit: Path) -> None:
    """Download the kernel and busybox-static debs and build the kit into ``kit``."""
    t0 = time.monotonic()
    kit.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="vcan-kit-", dir=kit.parent) as tmp_s:
        tmp = Path(tmp_s)
        (tmp / "deb").mkdir()
        (tmp / "x").mkdir()
        stage = tmp / "kit"
        (stage / "modules").mkdir(parents=True)
        deb = _apt_download(package, tmp / "deb")
        bbdeb = _apt_download("busybox-static", tmp / "deb")
        _step(f"extracting {deb.name}")
        _deb_extract(deb, tmp / "x")
        _deb_extract(bbdeb, tmp / "x")

        vmlinuz = next(iter(sorted((tmp / "x" / "boot").glob("vmlinuz-*"))), None)
        moddirs = [d for d in (tmp / "x").glob("*lib/modules/*") if (d / "kernel").is_dir()]
        moddirs += [d for d in (tmp / "x").glob("usr/lib/modules/*") if (d / "kernel").is_dir()]
        if vmlinuz is None or not moddirs:
            raise GuestError(f"{deb.name} has no /boot/vmlinuz-* or lib/modules")
        # QEMU boots an ELF vmlinux with a PVH note about twice as fast as the bzImage
        # under TCG (no in-guest decompression).
        _step("extracting vmlinux from the bzImage")
        vmlinux = _extract_vmlinux(vmlinuz.read_bytes())
        if vmlinux is not None and _has_pvh_note(vmlinux):
            kernel = "vmlinux"
            (stage / kernel).write_bytes(vmlinux)
        else:
            _step("no PVH-bootable vmlinux inside; the guest boots the bzImage")
            kernel = "vmlinuz"
            shutil.copy2(vmlinuz, stage / kernel)

        _step("resolving kernel modules")
        modules = _resolve_modules(moddirs[0], GUEST_MODULES)
        for name, data in modules:
            (stage / "modules" / name).write_bytes(data)
        (stage / "modules.load").write_text("".join(f"{n}\n" for n, _d in modules))

        busybox = next((p for p in (tmp / "x").glob("*bin/busybox") if p.is_file()), None)
        if busybox is None or not _is_static_elf(busybox.read_bytes()):
            raise GuestError("busybox-static has no static /bin/busybox")
        shutil.copy2(busybox, stage / "busybox")

        meta = {
            "package": package,
            "kernel_version": moddirs[0].name,
            "kernel": kernel,
            "modules": [n for n, _d in modules],
            "build_seconds": round(time.monotonic() - t0, 1),
        }
        (stage / "kit.json").write_text(json.dumps(meta, indent=2) + "\n")
        if kit.exists() and not _kit_complete(kit):
            shutil.rmtree(kit)  # left over from an interrupted build, or an older kit
        try:
            os.rename(stage, kit)
        except OSError as exc:  # another process built it meanwhile
            if not _kit_complete(kit):
                raise GuestError(f"cannot store the kit at {kit}: {exc}") from exc
    _step(f"kit ready in {time.monotonic() - t0:.1f} s: {kit}")


def _initramfs(kit: Path) -> Path:
    """The kit's initramfs for the current init script, built when missing."""
    init = INIT_SCRIPT.read_bytes()
    order = (kit / "modules.load").read_text().split()
    digest = hashlib.sha256(init + "\n".join(order).encode()).hexdigest()[:12]
    target = kit / f"initramfs-{digest}.cpio"
    if target.exists():
        return target
    _step("building the initramfs")
    entries: list[tuple[str, int, bytes, int]] = [
        ("bin", 0o040755, b"", 0),
        ("dev", 0o040755, b"", 0),
        ("dev/console", 0o020600, b"", (5 << 8) | 1),
        ("modules", 0o040755, b"", 0),
        ("bin/busybox", 0o100755, (kit / "busybox").read_bytes(), 0),
        ("bin/sh", 0o120777, b"busybox", 0),
        ("init", 0o100755, init, 0),
        ("modules.load", 0o100644, (kit / "modules.load").read_bytes(), 0),
    ]
    entries += [(f"modules/{n}", 0o100644, (kit / "modules" / n).read_bytes(), 0) for n in order]
    tmp = target.with_suffix(f".tmp{os.getpid()}")
    tmp.write_bytes(_cpio(entries))
    os.replace(tmp, target)
    for old in kit.glob("initramfs-*.cpio"):
        if old != target:
            old.unlink(missing_ok=True)
    return target


def prepare_kit() -> Path:
    """Install qemu if needed and return the cached kernel kit, building it when missing."""
    _ensure_qemu()
    root = cache_root()
    existing = sorted((d for d in root.glob("*") if _kit_complete(d)), key=os.path.getmtime)
    package = _kernel_package(allow_update=not existing)
    if package is None:
        if not existing:
            raise GuestError(f"apt knows no {KERNEL_META_PACKAGE}; cannot build the kit")
        kit = existing[-1]
    else:
        kit = root / package.removeprefix("linux-image-")
        if not _kit_complete(kit):
            _build_kit(package, kit)
    _initramfs(kit)
    return kit


# --- running ----------------------------------------------------------------------


def _qemu_path_opt(path: Path | str) -> str:
    return str(path).replace(",", ",,")


def _command_script(cmd: Sequence[str], workdir: Path, env: Mapping[str, str]) -> str:
    assigns = " ".join(shlex.quote(f"{k}={v}") for k, v in env.items())
    return (
        "#!/bin/sh\n"
        f"cd {shlex.quote(str(workdir))} || exit 126\n"
        f"exec env -i -- {assigns} {shlex.join(cmd)}\n"
    )


def _pump(listener: socket.socket, sink: Callable[[bytes], None], timeout: float) -> None:
    """Accept QEMU's connection to a serial-port socket and forward its bytes to sink."""
    listener.settimeout(timeout)
    try:
        conn, _ = listener.accept()
    except OSError:
        return
    with conn:
        conn.settimeout(None)
        while chunk := conn.recv(65536):
            # Keep draining even if the host's stream fails (e.g. it was closed).
            with contextlib.suppress(OSError, ValueError):
                sink(chunk)


def _writer(stream: IO[bytes] | IO[str]) -> Callable[[bytes], None]:
    """A function writing raw bytes to a binary or text stream, flushing each time."""
    if isinstance(stream, io.TextIOBase):
        buffer = getattr(stream, "buffer", None)
        if buffer is None:
            decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")

            def write_text(chunk: bytes) -> None:
                stream.write(decoder.decode(chunk))  # type: ignore[arg-type]
                stream.flush()

            return write_text
        stream.flush()
        stream = buffer

    def write(chunk: bytes) -> None:
        stream.write(chunk)  # type: ignore[arg-type]
        stream.flush()

    return write


class _Console:
    """Collects the guest console; shows it (verbose) or just the init's messages."""

    MARK = b"vcan_vm-init: "

    def __init__(self, verbose: bool) -> None:
        self.verbose = verbose
        self.log = bytearray()
        self.started: float | None = None
        self._pending = b""
        self._show = _writer(sys.stderr)

    def feed(self, chunk: bytes) -> None:
        self.log.extend(chunk)
        if self.verbose:
            self._show(chunk)
        lines = (self._pending + chunk).split(b"\n")
        self._pending = lines.pop()
        for line in lines:
            line = line.rstrip(b"\r")
            if not line.startswith(self.MARK):
                continue
            if line == self.MARK + b"@start":
                self.started = time.monotonic()
            elif not self.verbose:
                self._show(line + b"\n")


#: The CFS period of `cpu_quota` [us]: short, so a throttled guest stalls for a few
#: milliseconds at a time rather than for tens.
QUOTA_PERIOD_US = 10_000
CGROUP_ROOT = Path("/sys/fs/cgroup")


@contextlib.contextmanager
def cpu_quota(percent: float | None) -> Iterator[Path | None]:
    """A cgroup whose processes may use at most `percent` % of one host CPU between them
    (CFS bandwidth: cgroup v2 ``cpu.max``, or v1 ``cpu.cfs_quota_us``), removed on exit;
    yields its ``cgroup.procs`` (None without a quota). QEMU in it runs the guest
    ``100 / percent`` times slower than it would alone: a reproducible slow machine.
    GuestError when the host has no CPU controller to use (or it is not root)."""
    if percent is None:
        yield None
        return
    if not 0 < percent <= 100 * (os.cpu_count() or 1):
        raise GuestError(f"--cpu-percent must be in (0, {100 * (os.cpu_count() or 1)}], "
                         f"got {percent:g}")
    quota = max(1000, round(QUOTA_PERIOD_US * percent / 100))
    name = f"vcan-vm-{os.getpid()}"
    v2 = (CGROUP_ROOT / "cgroup.controllers").is_file()
    group = CGROUP_ROOT / name if v2 else CGROUP_ROOT / "cpu" / name
    try:
        group.mkdir()
        if v2:
            (group / "cpu.max").write_text(f"{quota} {QUOTA_PERIOD_US}\n")
        else:
            (group / "cpu.cfs_period_us").write_text(f"{QUOTA_PERIOD_US}\n")
            (group / "cpu.cfs_quota_us").write_text(f"{quota}\n")
    except OSError as exc:
        with contextlib.suppress(OSError):
            group.rmdir()
        raise GuestError(f"--cpu-percent: cannot make a CPU-limited cgroup at {group} "
                         f"({exc.strerror}; needs root and the cgroup cpu controller)") from None
    _step(f"QEMU limited to {percent:g} % of one CPU (cgroup {group}: {quota} us every "
          f"{QUOTA_PERIOD_US} us)")
    try:
        yield group / "cgroup.procs"
    finally:
        for _ in range(50):  # QEMU has exited; the group empties as its threads go
            try:
                group.rmdir()
                break
            except OSError:
                time.sleep(0.1)


def _preexec(nice: int, procs: Path | None) -> Callable[[], None] | None:
    """QEMU's set-up in the child before exec: its niceness, its cgroup."""
    if not nice and procs is None:
        return None

    def run() -> None:
        if procs is not None:
            procs.write_text(f"{os.getpid()}\n")
        if nice:
            os.nice(nice)
    return run


def _check_nice(nice: int) -> None:
    """OSError unless this process may lower its niceness to `nice` (try in a child)."""
    res = subprocess.run(["nice", "-n", str(nice), "true"], capture_output=True, text=True,
                         check=False)
    if res.returncode or res.stderr.strip():
        raise OSError(res.stderr.strip() or f"nice exit {res.returncode}")


def run_in_guest(
    cmd: list[str],
    workdir: Path,
    timeout: float = 600.0,
    *,
    mem_mb: int = 1024,
    smp: int = 1,
    nice: int = 0,
    cpu_percent: float | None = None,
    env: Mapping[str, str] | None = None,
    verbose: bool = False,
    stdout: IO[bytes] | IO[str] | None = None,
    stderr: IO[bytes] | IO[str] | None = None,
    kit: Path | None = None,
) -> int:
    """Run ``cmd`` in a fresh guest with vcan0 up and cwd ``workdir``; return its exit code.

    stdout/stderr default to the host's; ``env`` adds to PATH, HOME and PYTHONPATH
    (taken from the host when set). `nice`: QEMU's scheduling niceness on the host (a
    negative one, as root, keeps unrelated host load from stalling the vCPUs; refused
    without the right, the guest runs at the normal one and says so). `cpu_percent`: at
    most that share of one host CPU for QEMU (`cpu_quota`: a guest made slower). Raises
    GuestTimeout after ``timeout`` seconds (boot included) and GuestError when the guest
    fails before reporting.
    """
    if not cmd:
        raise ValueError("empty command")
    workdir = Path(workdir).resolve()
    if not workdir.is_dir():
        raise GuestError(f"work folder {workdir} does not exist")
    kit = kit or prepare_kit()
    qemu = _ensure_qemu()
    meta = json.loads((kit / "kit.json").read_text())
    initrd = _initramfs(kit)
    guest_env = {k: os.environ[k] for k in ENV_PASSTHROUGH if k in os.environ}
    guest_env.update(env or {})
    out_sink = _writer(sys.stdout if stdout is None else stdout)
    err_sink = _writer(sys.stderr if stderr is None else stderr)
    console = _Console(verbose)

    with tempfile.TemporaryDirectory(prefix="vcan-vm-") as ctl_s:
        ctl = Path(ctl_s)
        (ctl / "workdir").write_text(str(workdir))
        (ctl / "cmd.sh").write_text(_command_script(cmd, workdir, guest_env))
        listeners, threads, chardevs = [], [], []
        for name, sink in (("con", console.feed), ("out", out_sink), ("err", err_sink)):
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.bind(str(ctl / f"{name}.sock"))
            sock.listen(1)
            listeners.append(sock)
            thread = threading.Thread(target=_pump, args=(sock, sink, 30.0), daemon=True)
            threads.append(thread)
            chardevs += [
                "-chardev",
                f"socket,id={name},path={_qemu_path_opt(ctl / f'{name}.sock')}",
                "-serial",
                f"chardev:{name}",
            ]
        shares = []
        exports = (("hostroot", "/", True), ("work", workdir, False), ("ctl", ctl, False))
        for tag, path, ro in exports:
            shares += [
                "-fsdev",
                f"local,id={tag},path={_qemu_path_opt(path)},security_model=none,"
                f"multidevs=remap{',readonly=on' if ro else ''}",
                "-device",
                f"virtio-9p-pci,fsdev={tag},mount_tag={tag}",
            ]
        argv = [
            qemu, "-nodefaults", "-no-user-config", "-machine", "q35",
            "-accel", "tcg" + (",thread=multi" if smp > 1 else ""),
            "-cpu", "max", "-smp", str(smp), "-m", str(mem_mb), "-display", "none",
            "-nic", "none", "-no-reboot", "-kernel", str(kit / meta["kernel"]),
            "-initrd", str(initrd), "-append", KERNEL_ARGS + (SMP_KERNEL_ARGS if smp > 1
                                                              else "")
            + ("" if verbose else KERNEL_QUIET),
            *chardevs, *shares,
        ]  # fmt: skip
        if verbose:
            _step("starting: " + shlex.join(argv))
        if nice:
            try:  # inherited by QEMU and every thread it starts (the vCPUs)
                _check_nice(nice)
            except OSError as exc:
                _step(f"cannot run QEMU at nice {nice} ({exc}); it runs at the normal one")
                nice = 0
        with cpu_quota(cpu_percent) as procs:  # QEMU has exited when the group goes
            t0 = time.monotonic()
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, preexec_fn=_preexec(nice, procs))
            for thread in threads:
                thread.start()
            try:
                qemu_out, _ = proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                raise GuestTimeout(
                    f"guest still running after {timeout:g} s; killed it (cmd: {shlex.join(cmd)})"
                ) from None
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                for thread in threads:
                    thread.join(5.0)
                for sock in listeners:
                    sock.close()
        qemu_msg = qemu_out.decode(errors="replace").strip()
        if verbose:
            if qemu_msg:
                _step(f"qemu said: {qemu_msg}")
            boot = f"{console.started - t0:.1f} s" if console.started else "?"
            _step(f"command started {boot} after qemu, which ran {time.monotonic() - t0:.1f} s")
        rc_file = ctl / "rc"
        if not rc_file.exists():
            log = console.log.decode(errors="replace")[-4000:]
            raise GuestError(
                f"guest ended without an exit code (qemu exit {proc.returncode}; too little "
                "--mem? --verbose shows the boot).\n"
                f"qemu: {qemu_msg}\nconsole:\n{log}"
            )
        return int(rc_file.read_text().strip())


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the guest command's exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workdir", type=Path, default=Path.cwd(), help="shared rw, cwd")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds, boot included")
    parser.add_argument("--mem", type=int, default=1024, help="guest memory in MB")
    parser.add_argument("--smp", type=int, default=1,
                        help="guest vCPUs (more than 1: TCG runs one host thread per vCPU)")
    parser.add_argument("--nice", type=int, default=0,
                        help="QEMU's niceness on the host (negative: as root, ahead of "
                             "unrelated load)")
    parser.add_argument("--cpu-percent", type=float, metavar="P",
                        help="QEMU may use at most P %% of one host CPU (a cgroup's CFS "
                             "quota, as root): 50 makes the guest twice as slow")
    parser.add_argument("--prepare-only", action="store_true", help="build the kit and exit")
    parser.add_argument("--verbose", action="store_true", help="show the guest's console")
    parser.add_argument("-e", "--env", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD [ARGS...]")
    args = parser.parse_args(argv)
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    try:
        extra = dict(item.split("=", 1) for item in args.env)
    except ValueError:
        parser.error("--env wants NAME=VALUE")
    try:
        kit = prepare_kit()
        if args.prepare_only:
            print(kit)
            return 0
        if not cmd:
            parser.error("no command given (use -- CMD [ARGS...])")
        if args.smp < 1:
            parser.error("--smp must be >= 1")
        return run_in_guest(cmd, args.workdir, args.timeout, mem_mb=args.mem, smp=args.smp,
                            nice=args.nice, cpu_percent=args.cpu_percent, env=extra,
                            verbose=args.verbose, kit=kit)
    except GuestTimeout as exc:
        print(f"vcan_vm: error: {exc}", file=sys.stderr)
        return EXIT_TIMEOUT
    except GuestError as exc:
        print(f"vcan_vm: error: {exc}", file=sys.stderr)
        return EXIT_GUEST_ERROR


if __name__ == "__main__":
    sys.exit(main())
