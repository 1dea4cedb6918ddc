"""Benchmark of the print-now host: line rate on the emulator's link model, host CPU, memory.

1. **Line rate** on the emulator's link model (virtual clock; the printer's own time, from the
   ``--json`` summary's ``seconds``) at 115200 and 250000 baud with 2 ms and 16 ms latency, for
   the send-ahead window (ADVANCED_OK on, and off) and for ping-pong (``window=1``, what
   OctoPrint and Printrun do), against the physical bound
   ``min(wire rate, window ÷ round trip)``: wire rate = baud/10 ÷ bytes a line; round trip = the
   line's and the ok's wire time + 2 × latency + the firmware's ``cmd_time``; window = the lines
   the host lets fly (ring slots − 1 + what fits in 127 bytes of RX buffer).
2. **Host CPU**: lines/s of the whole host (job reading, safety check, numbering, protocol,
   pump) against an instant in-process firmware that answers ``ok`` at once (so the figure is
   the host's cost), and against ``marlinsim://?baud=0`` (host + emulator).
3. **Memory**: peak RSS of a child process streaming a 1-million-line ``.gcode`` file.

    python benchmarks/bench_host.py [--lines 3000] [--cpu-lines 200000] [--mem-lines 1000000]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from functools import reduce
from operator import xor

import serial

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.host import HostOptions, Job, Limits, stream
from fabpore.host.job import numbered

LIMITS = Limits((220.0, 220.0, 250.0), 275.0, 110.0)
CMD_TIME = 0.0002  # the emulator's default firmware time per command (s)


def moves(n: int) -> list[str]:
    """*n* G1 moves on a 0.25 mm zig-zag (≈ 40 bytes numbered): a real print's lines."""
    out = ["G90", "M82", "G92 E0", "G1 F3000"]
    for i in range(1, n + 1):
        x = 10.0 + (i % 100) * 0.25
        y = 10.0 + ((i // 100) % 100) * 0.25
        out.append(f"G1 X{x:.3f} Y{y:.3f} E{i * 0.01:.5f}")
    return out


def still_moves(n: int) -> list[str]:
    """*n* zero-length ``G0`` moves (≈ 43 bytes numbered): the firmware answers each in its
    ``cmd_time``, so the link alone sets the rate. (Real moves take the emulated printer's
    time: the zig-zag's 0.25 mm segments, each a turn at its junction, cap the *printer*
    itself near 100 lines/s — see the second table.)"""
    return ["G90", "G0 X123.456 Y78.901 Z1.000 F6000"] + [
        "G0 X123.456 Y78.901 Z1.000 F6000" for _ in range(n)
    ]


def line_bytes(lines: list[str]) -> float:
    """Median size of the numbered lines on the wire."""
    return statistics.median(len(numbered(i + 1, c)) for i, c in enumerate(lines))


def rate(url: str, lines: list[str], options: HostOptions) -> float:
    """Job lines per second of printer time."""
    port = serial.serial_for_url(url, timeout=0.05)
    try:
        s = stream(Job(lines, limits=LIMITS), port=port, options=options)
    finally:
        port.close()
    return s.lines / s.seconds


def bound(baud: int, latency: float, size: float, window: float, ok_bytes: float) -> float:
    wire = baud / 10 / size
    rtt = size * 10 / baud + ok_bytes * 10 / baud + 2 * latency + CMD_TIME
    return min(wire, window / rtt)


def link_table(n: int) -> list[str]:
    lines = still_moves(n)
    size = line_bytes(lines)
    rx_lines = int(127 // size)
    w_adv = 3 + rx_lines  # BUFSIZE 4 learnt from B3: the ring holds 3 besides the running one
    w_plain = 1 + rx_lines  # without ADVANCED_OK the host assumes a conservative BUFSIZE of 2
    rows = [
        f"Job: {n} zero-length `G0` lines, {size:.0f} bytes numbered; host window = ring + "
        f"{rx_lines} lines in 127 B of RX: {w_adv} with ADVANCED_OK (3 ring slots), "
        f"{w_plain} without (1).",
        "",
        "| link | ADVANCED_OK | ÷ bound | plain ok | ÷ bound | ping-pong | ÷ bound |",
        "|---|---|---|---|---|---|---|",
    ]
    for baud in (115200, 250000):
        for latency in (0.002, 0.016):
            q = f"baud={baud}&latency={latency}"
            adv = rate(f"marlinsim://?{q}&advanced_ok=1", lines, HostOptions())
            plain = rate(f"marlinsim://?{q}", lines, HostOptions())
            pp = rate(f"marlinsim://?{q}", lines, HostOptions(window=1))
            b_adv = bound(baud, latency, size, w_adv, 17.0)
            b_plain = bound(baud, latency, size, w_plain, 3.0)
            bpp = bound(baud, latency, size, 1, 3.0)
            rows.append(
                f"| {baud}, {latency * 1000:g} ms | {adv:.0f} | {b_adv:.0f}: "
                f"{100 * adv / b_adv:.0f} % | {plain:.0f} | {b_plain:.0f}: "
                f"{100 * plain / b_plain:.0f} % | {pp:.0f} | {bpp:.0f}: {100 * pp / bpp:.0f} % |"
            )
            print(rows[-1], flush=True)
    real = moves(n)
    rows += [
        "",
        f"Real 0.25 mm `G1 X… Y… E…` segments ({line_bytes(real):.0f} bytes): the emulated "
        "printer itself is the limit (baud=0 shows its own rate).",
        "",
        "| link | send-ahead | ping-pong |",
        "|---|---|---|",
    ]
    for q in ("baud=0", "baud=115200&latency=0.002", "baud=250000&latency=0.016"):
        sa = rate(f"marlinsim://?{q}", real, HostOptions())
        pp = rate(f"marlinsim://?{q}", real, HostOptions(window=1))
        rows.append(f"| `{q}` | {sa:.0f} | {pp:.0f} |")
        print(rows[-1], flush=True)
    return rows


class InstantMarlin:
    """A port whose firmware answers ``ok`` to every line at once (checks nothing)."""

    timeout = 0.05
    portstr = "instant://"

    def __init__(self) -> None:
        self.out = bytearray(b"start\n")
        self.t = 0.0
        self.lines = 0

    def clock(self) -> float:
        return self.t

    @property
    def in_waiting(self) -> int:
        return len(self.out)

    def read(self, n: int) -> bytes:
        if not self.out:
            self.t += self.timeout
            return b""
        data = bytes(self.out[:n])
        del self.out[:n]
        self.t += 1e-6
        return data

    def write(self, data: bytes) -> int:
        for line in data.split(b"\n"):
            if not line:
                continue
            self.lines += 1
            if line.startswith(b"M118 "):
                self.out += line[5:] + b"\nok\n"
            elif line.startswith(b"N") and b"M105*" in line:
                body, _, cs = line.rpartition(b"*")
                if reduce(xor, body, 0) != int(cs):  # the end-of-job probe
                    n = int(body[1:].split(b" ")[0])
                    self.out += b"Error:checksum mismatch, Last Line: %d\nResend: %d\nok\n" % (
                        n - 1,
                        n,
                    )
                    continue
                self.out += b"ok T:20 /0 B:20 /0\n"
            else:
                self.out += b"ok\n"
        return len(data)

    def close(self) -> None:
        pass


def cpu(n: int, repeat: int) -> list[str]:
    from fabpore.profiles import load_printer
    from fabpore.safety import CommandChecker

    lines = moves(n)
    printer = load_printer("generic-marlin")
    rows = ["| host against | lines | lines/s (CPU) | lines/s (wall) |", "|---|---|---|---|"]
    for label, make in (
        ("instant firmware (host alone, safety check on)", InstantMarlin),
        ("`marlinsim://?baud=0` (host + emulator)", None),
    ):
        cpus, walls = [], []
        for _ in range(repeat):
            port = make() if make else serial.serial_for_url("marlinsim://?baud=0", timeout=0.05)
            job = Job(lines, check=CommandChecker.for_printer(printer).check, limits=LIMITS)
            c0, w0 = time.process_time(), time.perf_counter()
            s = stream(job, port=port)
            cpus.append(s.lines / (time.process_time() - c0))
            walls.append(s.lines / (time.perf_counter() - w0))
        rows.append(
            f"| {label} | {n} | {statistics.median(cpus):,.0f} | {statistics.median(walls):,.0f} |"
        )
        print(rows[-1], flush=True)
    return rows


_CHILD = textwrap.dedent(
    """
    import resource, sys
    sys.path.insert(0, sys.argv[2])
    from bench_host import InstantMarlin, LIMITS
    from fabpore.host import open_gcode, stream
    from fabpore.profiles import load_printer
    from fabpore.safety import CommandChecker
    def hwm():  # peak RSS of this process in kB (VmHWM restarts at exec, unlike ru_maxrss)
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    base = hwm()
    checker = CommandChecker.for_printer(load_printer("generic-marlin"))
    job = open_gcode(sys.argv[1], check=checker.check, limits=LIMITS)
    s = stream(job, port=InstantMarlin())
    peak = hwm()
    print(s.lines, base, peak)
    """
)


def memory(n: int) -> list[str]:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "big.gcode")
        with open(path, "w") as f:
            f.write(";LAYER_COUNT:1000\n")
            for i, line in enumerate(moves(n)):
                if i % 1000 == 0:
                    f.write(f";LAYER:{i // 1000}\n")
                f.write(line + " ; a comment\n")
        size = os.path.getsize(path)
        w0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", _CHILD, path, os.path.dirname(os.path.abspath(__file__))],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
        wall = time.perf_counter() - w0
    lines, base, peak = (int(v) for v in out)
    row = (
        f"| {lines:,} lines ({size / 1e6:.0f} MB file) | {peak / 1024:.0f} MB peak RSS "
        f"({base / 1024:.0f} MB after imports) | {wall:.0f} s wall |"
    )
    print(row, flush=True)
    return ["| streamed | memory | time |", "|---|---|---|", row]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=3000, help="lines per link-model run")
    ap.add_argument("--cpu-lines", type=int, default=200_000)
    ap.add_argument("--mem-lines", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(
        f"# {platform.machine()}, {os.cpu_count()} cores, CPython {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d')}, load {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    blocks = (memory(args.mem_lines), link_table(args.lines), cpu(args.cpu_lines, args.repeat))
    for block in blocks:
        print("\n".join(block))
        print()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"(this process peaked at {rss:.0f} MB)")


if __name__ == "__main__":
    main()
