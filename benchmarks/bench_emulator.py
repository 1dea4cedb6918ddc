"""Benchmark: lines per second through the Marlin emulator (virtual clock, baud=0).

A simple send-ahead client keeps ``--window`` numbered lines in flight (the lines are
formatted and checksummed before the clock starts, so the figure is the emulator's own cost:
port adapter, wire model and firmware model) and counts the oks. Prints one line per run
and the median.

    python benchmarks/bench_emulator.py [--lines 200000] [--window 3] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import serial

import fabpore  # noqa: F401  (registers marlinsim://)
from fabpore.emulator.firmware import checksum


def make_lines(n: int) -> list[bytes]:
    """*n* numbered, checksummed G1 moves along a zig-zag (about 40 bytes each)."""
    out = []
    for i in range(1, n + 1):
        x = 10.0 + (i % 100) * 0.25
        y = 10.0 + ((i // 100) % 100) * 0.25
        body = f"N{i} G1 X{x:.3f} Y{y:.3f} E{i * 0.01:.5f}"
        out.append(f"{body}*{checksum(body.encode())}\n".encode())
    return out


def run(lines: list[bytes], window: int, url: str) -> tuple[float, float, float, int]:
    """Stream *lines* with *window* in flight.

    Returns (wall seconds, CPU seconds of this process, simulated seconds, oks).
    """
    port = serial.serial_for_url(url, timeout=5)
    while port.readline() != b"echo:Hardcoded Default Settings Loaded\n":
        pass
    head = b"N0 M110 N0*125\n"
    port.write(head)
    assert port.readline() == b"ok\n"
    write, readline = port.write, port.readline
    n = len(lines)
    sent = acked = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    while acked < n:
        while sent < n and sent - acked < window:
            write(lines[sent])
            sent += 1
        reply = readline()
        if reply.startswith(b"ok"):
            acked += 1
        elif not reply:
            raise RuntimeError(f"timeout after {acked} oks")
        else:
            raise RuntimeError(f"unexpected reply {reply!r} after {acked} oks")
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    rep = port.report()
    port.close()
    assert rep["lines_executed"] == n + 1, rep
    return wall, cpu, rep["seconds"], acked


def run_model(lines: list[bytes], window: int) -> tuple[float, float, float, int]:
    """The same client driving :class:`Firmware` directly (no port, no wire): the model's cost."""
    from fabpore.emulator.firmware import Firmware

    fw = Firmware()
    fw.run_until(0.0)
    fw.out.clear()
    fw.receive(b"N0 M110 N0*125\n", 0.0)
    fw.run_until(1.0)
    fw.out.clear()
    n = len(lines)
    sent = acked = 0
    receive, run_until, out = fw.receive, fw.run_until, fw.out
    t0 = time.perf_counter()
    c0 = time.process_time()
    while acked < n:
        t = fw.now
        while sent < n and sent - acked < window:
            receive(lines[sent], t)
            sent += 1
        run_until(t + 60.0, stop_on_output=True)
        acked += len(out)
        out.clear()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    assert fw.lines_executed == n + 1
    return wall, cpu, fw.now, acked


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=200_000)
    ap.add_argument("--window", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--url", default="marlinsim://?baud=0")
    ap.add_argument("--model", action="store_true", help="drive the firmware model directly")
    args = ap.parse_args()
    lines = make_lines(args.lines)
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"# {platform.python_implementation()} {platform.python_version()}, "
        f"{os.cpu_count()} cores, load {load}, {'model only' if args.model else args.url}, "
        f"{args.lines} lines, window {args.window}"
    )
    rates, cpu_rates = [], []
    for i in range(args.repeat):
        if args.model:
            wall, cpu, sim, oks = run_model(lines, args.window)
        else:
            wall, cpu, sim, oks = run(lines, args.window, args.url)
        rates.append(oks / wall)
        cpu_rates.append(oks / cpu)
        print(
            f"run {i + 1}: {oks} lines in {wall:.2f} s wall = {oks / wall:,.0f} lines/s, "
            f"{cpu:.2f} s CPU = {oks / cpu:,.0f} lines/s (simulated {sim:.1f} s)"
        )
    print(
        f"median: {statistics.median(rates):,.0f} lines/s wall, "
        f"{statistics.median(cpu_rates):,.0f} lines/s CPU"
    )


if __name__ == "__main__":
    main()
