"""The README's Dask set-up runs as shown, on this machine: its `dask scheduler` and
`dask worker` lines (HOST as 127.0.0.1, the port a free one), then its study pointed at
them (duration shortened), which must give the local study's samples.csv."""

from __future__ import annotations

import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path

from tests.readme_commands import argv, readme_commands, shortened
from tests.test_readme import on_a_cluster

README_PORT = "8786"


def _free_port() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return str(s.getsockname()[1])


def _local(cmd: str) -> str:
    return cmd.replace("HOST", "127.0.0.1")


def _start(cmd: str, port: str, log: Path) -> subprocess.Popen[bytes]:
    words = shlex.split(_local(cmd).replace(README_PORT, port))
    assert words[0] == "dask"
    extra = ["--host", "127.0.0.1"] if words[1] == "scheduler" else []
    with open(log, "wb") as fh:
        return subprocess.Popen([sys.executable, "-m", "dask", *words[1:], *extra],
                                stdout=fh, stderr=subprocess.STDOUT)


def test_the_readme_dask_set_up_runs_as_shown(tmp_path: Path) -> None:
    cmds = [c for c in readme_commands() if on_a_cluster(c)]
    scheduler = [c for c in cmds if c.startswith("dask scheduler")]
    workers = [c for c in cmds if c.startswith("dask worker")]
    studies = [c for c in cmds if "--scheduler tcp://" in c]
    assert len(scheduler) == 1 and workers and studies, cmds
    assert f"--port {README_PORT}" in scheduler[0]
    port = _free_port()
    procs = [_start(scheduler[0], port, tmp_path / "scheduler.log")]
    try:
        time.sleep(1.0)
        procs += [_start(w, port, tmp_path / f"worker{i}.log") for i, w in enumerate(workers)]
        from distributed import Client

        with Client(f"tcp://127.0.0.1:{port}", timeout="30s") as client:
            client.wait_for_workers(1, timeout=60)
        for cmd in studies:
            remote = _local(shortened(cmd)).replace(README_PORT, port)
            res = subprocess.run(argv(remote), cwd=tmp_path, capture_output=True, text=True,
                                 timeout=300, check=False)
            assert res.returncode == 0, f"{remote}:\n{res.stdout}\n{res.stderr}"
            out = Path(tmp_path, shlex.split(remote)[shlex.split(remote).index("--out") + 1])
            local_cmd = shlex.split(remote)
            i = local_cmd.index("--scheduler")
            del local_cmd[i:i + 2]
            j = local_cmd.index("--out")
            local_cmd[j + 1] = str(tmp_path / "local")
            res = subprocess.run(argv(shlex.join(local_cmd)), cwd=tmp_path,
                                 capture_output=True, text=True, timeout=300, check=False)
            assert res.returncode == 0, res.stderr
            assert (out / "samples.csv").read_text() == \
                (tmp_path / "local" / "samples.csv").read_text()
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
