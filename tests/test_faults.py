"""Faults users meet, driven through the CLI in subprocesses (``python -m fusion_slam.cli``):
signals at start-up, mid-run and while the outputs are written; read-only and full output
locations (a real tmpfs where mount is permitted, and everywhere a simulated ENOSPC / EROFS from
an ``os.replace`` / ``os.open`` hook); concurrent runs into one folder; temporaries left by dead
processes. Each ends with one line and a non-zero exit, never a traceback, and nothing earlier
lost; a signalled run leaves a folder that ``eval`` reads."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import fusion_slam
from fusion_slam.cli import main

REPO = Path(fusion_slam.__file__).resolve().parents[1]
WAIT_S = 120.0  # generous: the CI machine may be slow and busy

# the hook a subprocess loads (as ``sitecustomize``) to simulate a disk fault on every write:
# FUSION_SLAM_FAULT=ENOSPC makes os.replace (every output is renamed into place) fail,
# FUSION_SLAM_FAULT=EROFS makes every os.open / open for writing fail, both only under
# FUSION_SLAM_FAULT_DIR
FAULT_HOOK = """
import builtins, errno, os
_fault = os.environ.get("FUSION_SLAM_FAULT")
_root = os.environ.get("FUSION_SLAM_FAULT_DIR", "?")
if _fault == "ENOSPC":
    _os_replace = os.replace
    def _replace(src, dst, *a, **k):
        if str(os.path.abspath(dst)).startswith(_root):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return _os_replace(src, dst, *a, **k)
    os.replace = _replace
elif _fault == "EROFS":
    _os_open, _open = os.open, builtins.open
    def _refuse(path):
        if str(os.path.abspath(path)).startswith(_root):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
    def _os_open_ro(path, flags, *a, **k):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            _refuse(path)
        return _os_open(path, flags, *a, **k)
    def _open_ro(file, mode="r", *a, **k):
        if isinstance(file, (str, bytes, os.PathLike)) and set(mode) & set("wax+"):
            _refuse(os.fsdecode(file))
        return _open(file, mode, *a, **k)
    os.open, builtins.open = _os_open_ro, _open_ro
"""


def _env(fault: str | None = None, fault_dir: Path | None = None, hook: Path | None = None):
    env = dict(os.environ)
    paths = [str(REPO)] + ([str(hook)] if hook else [])
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    if fault:
        env["FUSION_SLAM_FAULT"] = fault
        env["FUSION_SLAM_FAULT_DIR"] = str(fault_dir)
    return env


def _start(args: list, cwd: Path, **env) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "fusion_slam.cli", *map(str, args)],
        cwd=cwd,
        env=_env(**env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(proc: subprocess.Popen) -> tuple[int, str, list[str]]:
    """(exit code, stdout, stderr lines other than log lines and progress bars)."""
    out, err = proc.communicate(timeout=WAIT_S)
    assert "Traceback" not in err, err
    lines = [
        line
        for line in err.replace("\r", "\n").splitlines()
        if line.strip() and not line.startswith(("WARNING ", "INFO ", "sim time"))
    ]
    return proc.returncode, out, lines


def _cli(args: list, cwd: Path, **env) -> tuple[int, str, list[str]]:
    return _finish(_start(args, cwd, **env))


def _wait_for(proc: subprocess.Popen, found, what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not found():
        if proc.poll() is not None:
            pytest.fail(
                f"the command ended ({proc.returncode}) before {what}: {proc.stderr.read()}"
            )
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.02)


def _staged(out: Path, name: str, min_bytes: int = 0):
    """A poll: a file ``name`` of at least ``min_bytes`` in the staging folder of ``out``."""

    def found() -> bool:
        return any(
            p.is_file() and p.stat().st_size >= min_bytes
            for p in out.parent.glob(f".{out.name}.partial-*/{name}")
        )

    return found


def _litter(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _run_args(seq: Path, out: Path, *extra, duration_s: float = 20) -> list:
    return ["run", seq, "--out", out, "--duration", duration_s, *extra]


# -- signals ---------------------------------------------------------------------------------


def test_signal_at_start_up_exits_130_and_leaves_nothing(short_seq1, tmp_path):
    out = tmp_path / "r"
    proc = _start(_run_args(short_seq1, out, "--json"), tmp_path)
    # the output's lock appears once the command is running, before the sequence is read
    _wait_for(proc, lambda: (tmp_path / ".r.lock").exists(), "the output lock")
    proc.send_signal(signal.SIGINT)
    code, stdout, err = _finish(proc)
    assert (code, err) == (130, ["interrupted by SIGINT"])
    assert stdout == "" and not out.exists() and _litter(tmp_path) == []


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_mid_run_writes_a_partial_run_that_eval_reads(
    short_seq1, tmp_path, capsys, signum, code
):
    out = tmp_path / "r"
    proc = _start(_run_args(short_seq1, out, "--json", "--no-plots"), tmp_path)
    # the dense odometry log is flushed to its temporary as the loop goes
    _wait_for(proc, _staged(out, ".trajectory_odometry.tum.tmp-*", 1), "the loop to run")
    proc.send_signal(signum)
    got, stdout, err = _finish(proc)
    name = signal.Signals(signum).name
    assert (got, err) == (code, [f"interrupted by {name}: the results so far are in {out}"])
    ran = json.loads(stdout.strip().splitlines()[-1])
    assert ran["complete"] is False and 0 < ran["processed_s"] < ran["sequence_duration_s"] == 20
    info = json.loads((out / "run_info.json").read_text())
    assert info["complete"] is False and info["processed_s"] == ran["processed_s"]
    assert _litter(tmp_path) == []
    capsys.readouterr()
    assert main(["eval", str(out), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert metrics["complete"] is False and metrics["mae_l_m"] >= 0
    assert json.loads((out / "metrics.json").read_text())["complete"] is False


def test_signal_during_compare_writes_the_tables_of_the_finished_runs(short_seq1, tmp_path):
    out = tmp_path / "cmp"
    args = ["compare", "--out", out, "--sequences", short_seq1, "--modalities", "radar",
            "--backends", "gtsam", "ratslam", "--jobs", "1"]  # fmt: skip
    proc = _start(args, tmp_path)
    # one worker: the second run starts once the first is in place and handed back
    _wait_for(proc, lambda: any(out.glob(".*_ratslam.partial-*")), "the second run to start")
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    code, _, err = _finish(proc)
    assert code == 130 and err[-1].startswith("interrupted by SIGINT"), err
    info = json.loads((out / "run_info.json").read_text())
    assert info["complete"] is False and len(info["runs"]) == 2
    assert [name.endswith("_gtsam") for name in info["finished"]] == [True]
    table = (out / "table.md").read_text()
    assert "Radar" in table and "gtsam" in table and "ratslam" not in table


def test_signal_while_the_outputs_are_written_keeps_the_finished_run(short_seq1, tmp_path):
    out = tmp_path / "r"
    proc = _start(_run_args(short_seq1, out, "--json", duration_s=6), tmp_path)
    # trajectory.tum is written after the loop, then the graph, map, metrics and plots
    _wait_for(proc, _staged(out, "trajectory.tum"), "the outputs to be written")
    proc.send_signal(signal.SIGTERM)
    code, stdout, err = _finish(proc)
    assert (code, err) == (143, [f"interrupted by SIGTERM: the results so far are in {out}"])
    assert json.loads((out / "run_info.json").read_text())["complete"] is True
    assert json.loads((out / "metrics.json").read_text())["complete"] is True
    assert (out / "trajectory.png").is_file() and _litter(tmp_path) == []


def test_signal_during_simulate_leaves_no_file(tmp_path):
    out = tmp_path / "s.h5"
    proc = _start(["simulate", "--duration", "20", "--out", out], tmp_path)
    _wait_for(proc, lambda: any(tmp_path.glob(".s.h5.tmp-*")), "the simulation to write")
    # HDF5 holds the data in its cache until the end, so no file size tells the loop has
    # started: 20 s of flight take longer than this to simulate (a signal inside the writer's
    # set-up leaves its temporary to the next command, see test_temporaries_of_dead_...)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    code, _, err = _finish(proc)
    assert (code, err) == (143, ["interrupted by SIGTERM"])
    assert not out.exists() and _litter(tmp_path) == []


# -- concurrency and stale temporaries -------------------------------------------------------


def test_a_second_run_into_the_same_folder_is_refused(short_seq1, tmp_path):
    out = tmp_path / "r"
    first = _start(_run_args(short_seq1, out, "--json", "--no-plots"), tmp_path)
    _wait_for(first, lambda: (tmp_path / ".r.lock").exists(), "the first run's lock")
    code, stdout, err = _cli(_run_args(short_seq1, out, "--json", "--no-plots"), tmp_path)
    assert code == 2 and stdout == ""
    assert err == [
        f"error: {out} is being written by another fusion-slam process (pid {first.pid})"
    ]
    assert _finish(first)[0] == 0
    assert json.loads((out / "run_info.json").read_text())["complete"] is True
    assert _litter(tmp_path) == []


def _tiny_g2o(path: Path) -> Path:
    path.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.1 0 0\nVERTEX_SE2 2 2 0.1 0\n"
        "EDGE_SE2 0 1 1 0 0 100 0 0 100 0 100\nEDGE_SE2 1 2 1 0 0 100 0 0 100 0 100\n"
    )
    return path


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temporaries_of_dead_processes_are_removed_by_the_next_command(tmp_path):
    graph = _tiny_g2o(tmp_path / "in.g2o")
    dead, alive = _dead_pid(), os.getpid()
    (tmp_path / f".r.partial-{dead}").mkdir()
    (tmp_path / f".r.partial-{dead}" / "config.yaml").write_text("x")
    (tmp_path / f".r.old-{dead}").mkdir()
    (tmp_path / f".s.h5.tmp-{dead}").write_bytes(b"x")
    (tmp_path / ".s.h5.lock").write_text(f"{dead}\n")  # nobody holds it
    (tmp_path / f".q.h5.tmp-{alive}").write_bytes(b"x")  # a live writer's: kept
    code, stdout, err = _cli(["graph", "optimize", graph, "--out", tmp_path / "o.g2o"], tmp_path)
    assert code == 0 and err == [], err
    assert _litter(tmp_path) == [f".q.h5.tmp-{alive}"]
    assert (tmp_path / "o.g2o").is_file()


# -- the file system -------------------------------------------------------------------------


@pytest.fixture()
def fault_hook(tmp_path) -> Path:
    folder = tmp_path / "hook"
    folder.mkdir()
    (folder / "sitecustomize.py").write_text(FAULT_HOOK)
    return folder


def test_simulated_full_disk_is_one_line_naming_the_output(
    short_seq1, tmp_path, fault_hook, capsys
):
    earlier = tmp_path / "earlier"
    assert (
        main(["run", str(short_seq1), "--out", str(earlier), "--duration", "2", "--no-plots"]) == 0
    )
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in earlier.iterdir()}
    hook = {"fault": "ENOSPC", "fault_dir": tmp_path, "hook": fault_hook}
    graph = _tiny_g2o(tmp_path / "in.g2o")
    cases = {
        "run": (_run_args(short_seq1, earlier, "--overwrite", duration_s=2), earlier),
        "eval": (["eval", earlier], earlier / "metrics.json"),
        "graph optimize": (["graph", "optimize", graph, "--out", tmp_path / "o.g2o"], None),
        "simulate": (["simulate", "--duration", "1", "--out", tmp_path / "s.h5"], None),
    }
    for name, (args, path) in cases.items():
        code, _, err = _cli(args, tmp_path, **hook)
        assert code == 1 and len(err) == 1, (name, err)
        assert err[0].startswith("error: ") and err[0].endswith(
            ": No space left on device (ENOSPC)"
        ), (name, err)
        if path is not None:
            assert str(path) in err[0], (name, err)
    # the earlier run is as it was
    assert {p.name: p.read_bytes() for p in earlier.iterdir()} == before
    assert not (tmp_path / "o.g2o").exists() and not (tmp_path / "s.h5").exists()


def test_simulated_read_only_folder_is_one_line_naming_the_output(short_seq1, tmp_path, fault_hook):
    ro = tmp_path / "ro"
    ro.mkdir()
    hook = {"fault": "EROFS", "fault_dir": ro, "hook": fault_hook}
    graph = _tiny_g2o(tmp_path / "in.g2o")
    for args, path in [
        (_run_args(short_seq1, ro / "r", duration_s=2), ro / "r"),
        (["simulate", "--duration", "1", "--out", ro / "s.h5"], ro / "s.h5"),
        (["graph", "optimize", graph, "--out", ro / "o.g2o"], ro / "o.g2o"),
        (["compare", "--out", ro / "c", "--sequences", short_seq1], ro / "c"),
    ]:
        code, _, err = _cli(args, tmp_path, **hook)
        assert (code, err) == (1, [f"error: {path}: Read-only file system (EROFS)"]), args
    assert list(ro.iterdir()) == []


def _mount_tmpfs(folder: Path, options: str) -> None:
    folder.mkdir()
    try:
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs here ({exc}); the simulated faults cover this")
    if done.returncode != 0:
        pytest.skip(f"mount is not permitted here ({done.stderr.strip()}); simulated faults run")


@pytest.fixture()
def small_tmpfs(tmp_path):
    folder = tmp_path / "mnt"
    _mount_tmpfs(folder, "size=64k")
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def test_full_tmpfs(short_seq1, tmp_path, small_tmpfs):
    graph = _tiny_g2o(tmp_path / "in.g2o")
    # simulate fills the disk while HDF5 flushes at close; HDF5 used to crash (SIGSEGV) then
    for args, path in [
        (["simulate", "--duration", "3", "--out", small_tmpfs / "s.h5"], small_tmpfs / "s.h5"),
        (_run_args(short_seq1, small_tmpfs / "r", "--json"), small_tmpfs / "r"),
    ]:
        code, _, err = _cli(args, tmp_path)
        assert code == 1 and len(err) == 1, (args, code, err)
        assert err[0].startswith(f"error: {path}") and err[0].endswith("(ENOSPC)"), err
    # the next command beside them removes what the failed ones left
    code, _, err = _cli(["graph", "optimize", graph, "--out", small_tmpfs / "o.g2o"], tmp_path)
    assert code == 0 and _litter(small_tmpfs) == []


@pytest.fixture()
def read_only_tmpfs(tmp_path, short_seq1, capsys):
    folder = tmp_path / "mnt"
    _mount_tmpfs(folder, "size=4m")
    assert main(["run", str(short_seq1), "--out", str(folder / "r"), "--duration", "2"]) == 0
    capsys.readouterr()
    subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def test_read_only_tmpfs(short_seq1, tmp_path, read_only_tmpfs):
    folder = read_only_tmpfs
    graph = _tiny_g2o(tmp_path / "in.g2o")
    for args, path in [
        (["eval", folder / "r"], folder / "r" / "metrics.json"),
        (_run_args(short_seq1, folder / "r2", "--json"), folder / "r2"),
        (["simulate", "--duration", "1", "--out", folder / "s.h5"], folder / "s.h5"),
        (["graph", "optimize", graph, "--out", folder / "o.g2o"], folder / "o.g2o"),
    ]:
        code, _, err = _cli(args, tmp_path)
        assert (code, err) == (1, [f"error: {path}: Read-only file system (EROFS)"]), args


# -- --overwrite never deletes an input ------------------------------------------------------


def test_overwrite_never_deletes_the_input(short_seq1, tmp_path, capsys):
    import shutil

    out = tmp_path / "r"
    out.mkdir()
    seq = out / "seq.h5"
    shutil.copy(short_seq1, seq)
    err = _cli(_run_args(seq, out, "--overwrite"), tmp_path)
    assert err[0] == 2 and len(err[2]) == 1 and "would delete the input" in err[2][0], err
    compare = tmp_path / "c"
    (compare / "seq1_s0_radar_gtsam").mkdir(parents=True)
    inside = compare / "seq1_s0_radar_gtsam" / "seq.h5"
    shutil.copy(short_seq1, inside)
    args = ["compare", "--out", compare, "--sequences", inside, "--overwrite"]
    err = _cli(args, tmp_path)
    assert err[0] == 2 and "would delete the input" in err[2][0], err
    assert seq.is_file() and inside.is_file()


def test_a_signal_swallowed_by_a_finalizer_is_raised_after_it(tmp_path):
    """A SIGTERM that lands in a ``__del__`` is reported by Python as unraisable; the handler
    sends it again and it stops the command at its next step, with no traceback."""
    code = (
        "import time\n"
        "from fusion_slam import signals\n"
        "class Slow:\n"
        "    def __del__(self):\n"
        "        raise signals.Terminated()  # what the handler raises inside a finalizer\n"
        "with signals.handle_signals():\n"
        "    try:\n"
        "        Slow()\n"
        "        for _ in range(200):\n"
        "            time.sleep(0.01)\n"
        "        print('not stopped')\n"
        "    except signals.Terminated:\n"
        "        print('stopped', signals.received())\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)},
    )  # fmt: skip
    assert proc.stdout.strip() == f"stopped {int(signal.SIGTERM)}"
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
