"""The learned policy's phase diagram over (Ts, Td) beside the shipped PD's, by a sweep.

The policy ``learn_pd_gains.py`` learns is linear in the measured pitch and pitch rate, the
shape of the shipped ``pd-time-delayed`` circuit, so it flies in a sweep as that circuit
with the learned gains (``circuit.params.K_THETA``, ``circuit.params.K_OMEGA``): the same
flights the CLI flies, through ``flyloop.sweep``. The grid is small (3 x 3 points per policy,
80 wingbeats each, a 30-degree nose-up start); the shipped study over the whole plane is
``scenarios/sensing-phase-diagram.toml``.

    python python/examples/compare_phase_diagram.py                 # learns, then sweeps
    python python/examples/compare_phase_diagram.py --gains -0.48 -0.0052

It prints the RMS pitch error (degrees) of each policy over Ts (columns) and Td (rows), and
whether the fly stayed upright.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

import flyloop

SHIPPED = (-0.2, -0.00145)  # circuits/pd-time-delayed.toml's K_THETA, K_OMEGA


def sweep_text(gains, ts=(0.5, 1.0, 2.0), td=(0.0, 0.5, 1.5), wingbeats=80) -> str:
    def lst(xs):
        return "[" + ", ".join(repr(float(x)) for x in xs) + "]"

    return f"""
[sweep]
name = "learned-vs-shipped"
description = "RMS pitch error over Ts and Td: the shipped PD gains and the learned ones"

[base]
run.wingbeats = {wingbeats}
perturbation.pitch_deg = 30.0
sensors.kind = "gyro"
circuit.file = "pd-time-delayed"

[[axis]]
path = "circuit.params.K_THETA"
name = "k_theta"
values = {lst([SHIPPED[0], gains[0]])}
zip = "policy"

[[axis]]
path = "circuit.params.K_OMEGA"
name = "k_omega"
values = {lst([SHIPPED[1], gains[1]])}
zip = "policy"

[[axis]]
path = "schedule.sensing_interval_wingbeats"
name = "Ts"
values = {lst(ts)}

[[axis]]
path = "schedule.delay_wingbeats"
name = "Td"
values = {lst(td)}
"""


def compare(gains, out=None, jobs=None, **grid):
    """Sweeps both policies; returns the results table (one row per point)."""
    folder = pathlib.Path(out or tempfile.mkdtemp(prefix="flyloop-phase-"))
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / "learned-vs-shipped.toml"
    f.write_text(sweep_text(gains, **grid))
    return flyloop.sweep(f, jobs=jobs, out=folder / "sweep", in_process=True, plots=False)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gains", nargs=2, type=float, metavar=("K_THETA", "K_OMEGA"))
    ap.add_argument("--out", help="folder for the sweep file and its results")
    a = ap.parse_args()
    if a.gains is None:
        from learn_pd_gains import train

        gains, _ = train()
    else:
        gains = a.gains
    df = compare(gains, out=a.out)
    for name, k in (("shipped PD", SHIPPED), ("learned", gains)):
        sel = df[df["k_theta"] == float(k[0])]
        print(f"\n{name} (K_THETA {k[0]:.4f}, K_OMEGA {k[1]:.6f} s): RMS pitch error, deg")
        print(sel.pivot(index="Td", columns="Ts", values="rms_pitch_error_deg").round(2))
        print("stayed upright:")
        print(sel.pivot(index="Td", columns="Ts", values="stayed_upright"))
    print(f"\nresults: {df.attrs['path']}")


if __name__ == "__main__":
    main()
