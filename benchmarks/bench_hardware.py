"""Timing of the hardware loop's parts: wake-up jitter, a serial round trip on a pty, one recorded row.

Run: ``.venv/bin/python benchmarks/bench_hardware.py [--quick]``. Prints a table. Wake-up jitter of
``MonotonicClock.sleep_until`` (sleep, then 0.1 ms slices for the last 0.5 ms) is compared with
the baseline of one plain ``time.sleep(deadline - now)`` per tick, measured in the same run at the
same rate; then the command/acknowledge round trip through ``FakeFirmware`` on a pty, and the
cost of one ``Recorder.append`` (an SQLite WAL commit) against the baseline of a CSV row written
and flushed (the other crash-safe format of the design notes); then the NatNet handler's time per
packet for a real frame and for hostile ones (a force-plate count of 0xFFFFFFF0, random bytes),
which the bounded reader caps (the tests only check a generous bound). Then the time from a
signal to ``softkoop collect`` on the emulated rig (a ``FakeFirmware`` pty + ``FakeNatNetServer``
fed by a ``PlantEmulator`` in this process; the emulated rig's frame rate and loop limits, at
``--rate``) to the all-zero command as the fake firmware read it: SIGTERM, SIGHUP and SIGINT sent
at a recorded ``time.monotonic()`` (``CLOCK_MONOTONIC`` is system-wide on Linux, so the child's
and this process's clocks compare), each ``--signals`` times at a seeded random phase of the
tick, against the baseline of SIGKILL (no handler runs: only the firmware's 150 ms watchdog
zeroes the outputs, which is what SIGTERM and SIGHUP did before they were handled). Latencies
are in ms and in loop periods (the goal of issue 13 item 6: within 1 period). Results depend on
the machine's load; the table is printed and written to ``results/bench_hardware.json``
(:func:`_common.write_bench_json`).
"""
from __future__ import annotations

import argparse
import csv
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from natnet import Version

from _common import write_bench_json
from softkoop.hardware import (FakeFirmware, FakeNatNetServer, MonotonicClock, NatNetSource, PlantEmulator,
                               PressureCalibration, Recorder, SerialRegulator)
from softkoop.hardware.fake_natnet import encode_frame
from softkoop.hardware.rigs import EMULATED_FRAME_RATE, EMULATED_LOOP_DEFAULTS
from softkoop.systems import FirstOrderLag


def jitter(sleep_until, rate: float, n: int) -> np.ndarray:
    T = 1.0 / rate
    t0 = time.monotonic() + T
    late = np.empty(n)
    for k in range(n):
        d = t0 + k * T
        sleep_until(d)
        late[k] = time.monotonic() - d
    return late * 1e3


def plain_sleep(d: float) -> None:
    left = d - time.monotonic()
    if left > 0:
        time.sleep(left)


COLLECT = """
[rig]
kind = "hardware"
port = "{port}"
channels = 2
ack_timeout = 0.05
write_timeout = 0.5
[source]
kind = "natnet"
command_port = {command_port}
components = [0, 1]
[loop]
rate = {rate}
duration = 600.0
{limits}
[collect]
output = "{out}"
ramp_time = 0.5
overwrite = true
"""


def wait_until(pred, timeout: float) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def signal_to_zero(sig: signal.Signals, rate: float, rng: np.random.Generator, workdir: Path) -> dict:
    """One ``softkoop collect`` on the emulated rig, signalled once it drives the regulators.

    Returns ``{"latency_s", "exit", "watchdog_first"}``: the time from the signal to the first
    all-zero command the firmware read (for SIGKILL, to the firmware watchdog zeroing the outputs),
    the child's exit status, and whether the firmware's watchdog tripped before the host's zero.
    """
    limits = "\n".join(f"{k} = {v}" for k, v in EMULATED_LOOP_DEFAULTS.items())
    with FakeFirmware(2) as fw, FakeNatNetServer() as srv:
        emu = PlantEmulator(FirstOrderLag(Ts=1.0 / rate), fw, srv, frame_rate=EMULATED_FRAME_RATE).start()
        try:
            cfg = workdir / "collect.toml"
            cfg.write_text(COLLECT.format(port=fw.port, command_port=srv.command_port, rate=rate, limits=limits,
                                          out=(workdir / "collect.sqlite").as_posix()))
            proc = subprocess.Popen([sys.executable, "-m", "softkoop", "collect", str(cfg), "--no-progress"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            try:
                if not wait_until(lambda: np.any(fw.outputs_volts() > 0.5), 60.0):
                    proc.kill()
                    raise RuntimeError("softkoop collect never drove the regulators: "
                                       + proc.communicate(timeout=10)[1][-2000:])
                time.sleep(rng.uniform(0.2, 0.2 + 2.0 / rate))    # a random phase of the tick
                t_sig = time.monotonic()
                os.kill(proc.pid, sig)
                proc.wait(timeout=30)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(timeout=10)
                proc.stderr.close()
            time.sleep(fw.watchdog + 0.1)               # the firmware thread has read and acted by now
        finally:
            emu.stop()
    trips = [t for t in fw.watchdog_trips if t >= t_sig]
    t_cmd = fw.time_of_zero_command_after(t_sig)
    if sig == signal.SIGKILL:
        t_zero = fw.time_of_zero_after(t_sig)
    else:
        t_zero = t_cmd
    return {"latency_s": np.nan if t_zero is None else t_zero - t_sig, "exit": proc.returncode,
            "watchdog_first": bool(trips and (t_cmd is None or trips[0] < t_cmd))}


def signal_rows(rate: float, n: int, seed: int) -> list[dict]:
    """Median and max signal-to-zero latency of SIGTERM, SIGHUP, SIGINT and (baseline) SIGKILL, ``n`` each."""
    rng = np.random.default_rng(seed)
    T = 1.0 / rate
    # the children must not inherit a signal as ignored (`make bench &` or nohup: SIGINT, SIGHUP), which
    # the CLI, like Python for SIGINT, then leaves ignored
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for sig in (signal.SIGKILL, signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
            runs = [signal_to_zero(sig, rate, rng, Path(d)) for _ in range(n)]
            lat = np.array([r["latency_s"] for r in runs])
            out[sig] = {"lat": lat, "exits": sorted({r["exit"] for r in runs}),
                        "watchdog_first": sum(r["watchdog_first"] for r in runs)}
    rows = []
    base = out[signal.SIGKILL]
    for sig, r in out.items():
        lat = r["lat"]
        ok = lat[np.isfinite(lat)]
        med, mx = (float(np.median(ok)), float(ok.max())) if ok.size else (np.nan, np.nan)
        killed = sig == signal.SIGKILL
        rows.append({
            "case": f"{sig.name} -> outputs zero at the firmware, {rate:g} Hz" + (" (baseline)" if killed else ""),
            "ours_s": med, "baseline_s": None if killed else float(np.nanmedian(base["lat"])),
            "baseline_name": None if killed else "SIGKILL: no handler runs, the firmware watchdog zeroes",
            "peak_mb": None, "n_signals": int(lat.size), "n_zeroed": int(ok.size), "median_ms": 1e3 * med,
            "max_ms": 1e3 * mx, "median_periods": med / T, "max_periods": mx / T, "period_s": T, "rate_hz": rate,
            "exit_statuses": [int(e) for e in r["exits"]], "expected_exit": -9 if killed else 128 + int(sig),
            "firmware_watchdog_first": int(r["watchdog_first"]),
            "latencies_ms": [None if not np.isfinite(x) else round(1e3 * x, 3) for x in lat],
            "what": "all-zero command read by the fake firmware" if not killed else "firmware watchdog trip"})
    return rows


def timing_rows(n: int) -> list[tuple[str, float, float, float]]:
    """``(name, p50 ms, p99 ms, max ms)`` of the loop's parts, ``n`` samples each (``n // 5`` at 12 Hz)."""
    rows = []
    for rate in (12.0, 100.0):
        for name, fn in (("time.sleep (baseline)", plain_sleep), ("MonotonicClock", MonotonicClock().sleep_until)):
            late = jitter(fn, rate, n if rate > 50 else n // 5)
            rows.append((f"wake-up lateness @ {rate:g} Hz, {name}", *np.percentile(late, [50, 99]), late.max()))
    with FakeFirmware(9) as fw:
        reg = SerialRegulator(fw.port, PressureCalibration.enfield(9))
        reg.open()
        rtt = []
        for k in range(n):
            t = time.perf_counter()
            reg.write(np.full(9, 5.0), k)
            rtt.append(1e3 * (time.perf_counter() - t))
        reg.close()
    rows.append(("serial write + ack, 9 channels, pty", *np.percentile(rtt, [50, 99]), max(rtt)))
    with tempfile.TemporaryDirectory() as d:
        rec = Recorder(Path(d) / "r.sqlite", 9, 9)
        row = {"seq": 0, "t_mono": 0.0, "u_req": np.ones(9), "u_app": np.ones(9), "y": np.ones(9)}
        ts = []
        for k in range(n):
            t = time.perf_counter()
            rec.append({**row, "seq": k})
            ts.append(1e3 * (time.perf_counter() - t))
        rec.close()
        rows.append(("Recorder.append (SQLite WAL commit)", *np.percentile(ts, [50, 99]), max(ts)))
        with open(Path(d) / "r.csv", "w", newline="") as f:
            w = csv.writer(f)
            ts = []
            for k in range(n):
                t = time.perf_counter()
                w.writerow([k, 0.0, *np.ones(27)])
                f.flush()
                ts.append(1e3 * (time.perf_counter() - t))
        rows.append(("CSV row + flush (baseline)", *np.percentile(ts, [50, 99]), max(ts)))
    rng = np.random.default_rng(0)
    good = [encode_frame(k + 1, {1: [0.1, 0.2, 0.3]}, (3, 0)) for k in range(n)]
    body = encode_frame(1, {}, (3, 0))[4:]         # force plates: 1 plate, id 1, 1 channel of 0xFFFFFFF0 samples
    body = body[:24] + struct.pack("<IIII", 1, 1, 1, 0xFFFFFFF0) + body[28:]
    huge = struct.pack("<HH", 7, len(body)) + body
    noise = [struct.pack("<HH", 7, 1000) + rng.bytes(1000) for _ in range(n)]
    for name, packets in (("real frame", good), ("force-plate count 0xFFFFFFF0", [huge] * n),
                          ("1000 random bytes", noise)):
        src = NatNetSource(rigid_body_id=1)
        src.protocol = Version(3, 0)
        ts = []
        for p in packets:
            t = time.perf_counter()
            src.handle(p, 0.0)
            ts.append(1e3 * (time.perf_counter() - t))
        rows.append((f"NatNet handle(), {name}", *np.percentile(ts, [50, 99]), max(ts)))
    return rows


#: timing rows measured beside a baseline in the same run: row name -> baseline row name
BASELINES = {"wake-up lateness @ 12 Hz, MonotonicClock": "wake-up lateness @ 12 Hz, time.sleep (baseline)",
             "wake-up lateness @ 100 Hz, MonotonicClock": "wake-up lateness @ 100 Hz, time.sleep (baseline)",
             "Recorder.append (SQLite WAL commit)": "CSV row + flush (baseline)"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="shorter runs (3 signals of each kind)")
    parser.add_argument("--rate", type=float, nargs="+", default=[12.0],
                        help="loop rate(s) of the signal runs, Hz (default 12, the thesis's loops)")
    parser.add_argument("--signals", type=int, help="signals of each kind (default 10, 3 with --quick)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the signal phases (default 0)")
    parser.add_argument("--only-signals", action="store_true", help="only the signal-to-zero runs")
    args = parser.parse_args()
    n = 200 if args.quick else 1000
    n_sig = args.signals if args.signals is not None else (3 if args.quick else 10)
    json_rows = []
    if not args.only_signals:
        rows = timing_rows(n)
        width = max(len(r[0]) for r in rows)
        print(f"{'':{width}}  {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
        for name, p50, p99, mx in rows:
            print(f"{name:{width}}  {p50:8.3f} {p99:8.3f} {mx:8.3f}")
        p50s = {name: p50 for name, p50, _, _ in rows}
        json_rows += [{"case": name, "ours_s": 1e-3 * p50, "p50_ms": p50, "p99_ms": p99, "max_ms": mx,
                       "baseline_s": 1e-3 * p50s[BASELINES[name]] if name in BASELINES else None,
                       "baseline_name": BASELINES.get(name), "peak_mb": None}
                      for name, p50, p99, mx in rows]
    load = os.getloadavg()[0]
    sig_rows = [r for rate in args.rate for r in signal_rows(rate, n_sig, args.seed)]
    for r in sig_rows:
        r["load_avg"] = (load + os.getloadavg()[0]) / 2          # over the signal runs
    width = max(len(r["case"]) for r in sig_rows)
    print(f"\n{'':{width}}  {'median ms':>9} {'max ms':>8} {'median T':>8} {'max T':>7} {'n':>3} "
          f"{'exit':>6} {'wd first':>8}")
    for r in sig_rows:
        exits = ",".join(str(e) for e in r["exit_statuses"])
        print(f"{r['case']:{width}}  {r['median_ms']:9.2f} {r['max_ms']:8.2f} {r['median_periods']:8.3f} "
              f"{r['max_periods']:7.3f} {r['n_zeroed']:>3} {exits:>6} {r['firmware_watchdog_first']:8d}")
    print(f"(T = one loop period; exit = the child's exit statuses; wd first = runs in which the firmware "
          f"watchdog zeroed the outputs before the host's zero command; SIGKILL: no handler runs, the 150 ms "
          f"firmware watchdog zeroes; load average {load:.2f} at the start)")
    print("wrote", write_bench_json("hardware", json_rows + sig_rows))


if __name__ == "__main__":
    main()
