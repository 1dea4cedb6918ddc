"""The console script ends the process past the interpreter's teardown, nothing unwritten."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fabpore.cli import main
from fabpore.gcodeio import read_gcode

pytestmark = pytest.mark.skipif(os.name != "posix", reason="the fast exit is POSIX's (fflush)")


def _python(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )


def test_exit_now_flushes_python_and_c_streams_and_runs_atexit(tmp_path: Path) -> None:
    # stdout is a pipe here: Python's and C's buffers both hold the text until flushed; the
    # atexit handler writes a file; the exit code is the one given.
    code = (
        "import atexit, ctypes, pathlib, sys\n"
        "from fabpore import cli\n"
        "atexit.register(lambda: pathlib.Path('atexit.txt').write_text('ran'))\n"
        "ctypes.CDLL(None).printf(b'from C\\n')\n"
        "print('from Python')\n"
        "sys.stderr.write('to stderr')\n"
        "cli.exit_now(3)\n"
    )
    p = _python(code, tmp_path)
    assert p.returncode == 3
    assert sorted(p.stdout.split("\n")[:2]) == ["from C", "from Python"]
    assert p.stderr == "to stderr"
    assert (tmp_path / "atexit.txt").read_text() == "ran"


def test_exit_now_waits_for_a_running_thread(tmp_path: Path) -> None:
    # A non-daemon thread still working: the ordinary exit, which lets it finish.
    code = (
        "import pathlib, threading, time\n"
        "from fabpore import cli\n"
        "def late():\n"
        "    time.sleep(0.3)\n"
        "    pathlib.Path('late.txt').write_text('done')\n"
        "threading.Thread(target=late).start()\n"
        "cli.exit_now(0)\n"
    )
    p = _python(code, tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "late.txt").read_text() == "done"


def test_the_console_script_writes_whole_files_and_its_summary(tmp_path: Path) -> None:
    # python -m fabpore runs cli.run: the G-code is whole, the summary line printed, exit 0;
    # a bad design still exits 2 with its one-line error.
    out = tmp_path / "fig5.gcode"
    p = subprocess.run(
        [sys.executable, "-m", "fabpore", "gcode", "fig5", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert p.stderr.startswith(f"{out}: 25 layers")
    assert len(read_gcode(out).layers) == 25
    same = tmp_path / "in-process.gcode"  # main() in this process: the ordinary exit
    assert main(["gcode", "fig5", "-o", str(same), "-q"]) == 0
    assert out.read_bytes() == same.read_bytes()
    bad = subprocess.run(
        [sys.executable, "-m", "fabpore", "gcode", str(tmp_path / "nope.toml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
    assert bad.stderr.startswith("fabpore: error: ")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full")
def test_a_failing_stdout_is_one_line_not_a_traceback(tmp_path: Path) -> None:
    # A full disk under stdout: the work failed (exit 1), said in one line; --debug traces.
    with open("/dev/full", "w") as full:
        p = subprocess.run(
            [sys.executable, "-m", "fabpore", "list"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
        d = subprocess.run(
            [sys.executable, "-m", "fabpore", "--debug", "list"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    assert p.returncode == 1
    assert p.stderr == "fabpore: error: output: No space left on device\n"
    assert "Traceback" in d.stderr
