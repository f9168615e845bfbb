"""Environment steps per second beside the flight's own rate, in one run.

    python python/bench.py [--wingbeats 400] [--repeats 3]

Flies the default scenario (Ts = 1, Td = 0.5 wingbeat: one measurement, so one environment
step, per wingbeat) five ways and prints wingbeats per wall second, best of the repeats:

- the flight through the three processes (`flyloop.run`, as `flyloop run`),
- the flight in-process (`flyloop.run(in_process=True)`, the twin),
- the environment in-process, the agent answering every measurement from Python (a constant
  command: the cost is the environment's, not a policy's), writing nothing,
- the same environment writing its run directory (`record=`),
- the environment through the sim and sensors processes, the agent in the circuit process's
  place (`in_process=False`; it always writes its run directory, as a flight through the
  processes does),

and each as a ratio to the in-process flight and to the flight through the processes. The
flights write summaries only (`output.level = "summary"`), the environments their default
output. Speed is measured here, never in a test.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# Run as a script, this file's folder (python/, the package's sources without their native
# module) comes first on the path and would hide the installed package.
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]

import flyloop  # noqa: E402
from flyloop.gym import FlightEnv  # noqa: E402


def flight_rate(wingbeats: int, in_process: bool, scratch: Path, i: int) -> float:
    r = flyloop.run(set={"run.wingbeats": wingbeats, "output.level": "summary"},
                    in_process=in_process, out=scratch / f"flight-{in_process}-{i}")
    return wingbeats / r.wall_s


def env_rate(wingbeats: int, record: Path | None, in_process: bool = True) -> tuple[float, int]:
    env = FlightEnv(set={"run.wingbeats": wingbeats}, perturbation={"pitch_deg": 10.0},
                    max_tilt_deg=180.0, record=None if record is None else str(record),
                    in_process=in_process)
    action = np.zeros(1)
    t0 = time.perf_counter()
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, terminated, truncated, _ = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    wall = time.perf_counter() - t0
    env.close()
    return wingbeats / wall, steps


def main():
    ap = argparse.ArgumentParser(description="environment steps per second beside the flight's")
    ap.add_argument("--wingbeats", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="flyloop-bench-"))
    try:
        rows = {}
        for i in range(a.repeats):
            for name, f in [
                ("flight, three processes", lambda: flight_rate(a.wingbeats, False, scratch, i)),
                ("flight, in-process", lambda: flight_rate(a.wingbeats, True, scratch, i)),
                ("environment, in-process", lambda: env_rate(a.wingbeats, None)[0]),
                ("environment, in-process, recorded",
                 lambda: env_rate(a.wingbeats, scratch / f"env-{i}")[0]),
                ("environment, three processes",
                 lambda: env_rate(a.wingbeats, None, in_process=False)[0]),
            ]:
                rows[name] = max(rows.get(name, 0.0), f())
        steps = env_rate(a.wingbeats, None)[1]
        base = rows["flight, in-process"]
        base_mp = rows["flight, three processes"]
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
        print(f"flyloop {flyloop.__version__}, {a.wingbeats} wingbeats, best of {a.repeats}, "
              f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}, "
              f"{os.cpu_count()} CPUs, load average {load}")
        print(f"an environment step is one measurement: {steps} steps per {a.wingbeats} wingbeats")
        print(f"{'':36} {'wingbeats/s':>12} {'steps/s':>10} {'vs in-process flight':>21} "
              f"{'vs 3-process flight':>20}")
        for name, wb_s in rows.items():
            st = f"{wb_s * steps / a.wingbeats:10.0f}" if name.startswith("environment") else f"{'':>10}"
            print(f"{name:36} {wb_s:12.0f} {st} {wb_s / base:20.2f}x {wb_s / base_mp:19.2f}x")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
