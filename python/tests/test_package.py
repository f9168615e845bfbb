"""flyloop.run, sweep, settings and validate against the `flyloop` command."""

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pandas as pd
import pytest

import flyloop
from conftest import same_bytes

SHORT = {"run.wingbeats": 12, "perturbation.pitch_deg": 15.0}
SHORT_CLI = ["--set", "run.wingbeats=12", "--set", "perturbation.pitch_deg=15.0"]


def test_the_version_is_the_workspaces():
    root = pathlib.Path(__file__).resolve().parents[2]
    text = (root / "Cargo.toml").read_text()
    version = re.search(r'\[workspace\.package\][^\[]*?version = "([^"]+)"', text).group(1)
    assert flyloop.__version__ == version


@pytest.mark.parametrize("in_process", [False, True])
def test_run_writes_the_same_bytes_as_the_command(tmp_path, cli, in_process):
    mine = flyloop.run(set=SHORT, in_process=in_process, out=tmp_path / "py")
    flags = ["--in-process"] if in_process else []
    cli("run", *SHORT_CLI, *flags, "--out", tmp_path / "cli")
    for f in ["summary.json", "timeseries.csv", "exchanges.csv", "scenario.toml"]:
        assert same_bytes(mine.path / f, tmp_path / "cli" / f), f
    assert mine.manifest["execution"] == ("in-process" if in_process else "multi-process")
    assert mine.summary == json.loads((tmp_path / "cli" / "summary.json").read_text())


def test_a_scenario_file_runs_as_with_the_command(tmp_path, cli):
    f = tmp_path / "s.toml"
    f.write_text('[run]\nname = "mine"\nwingbeats = 8\n[perturbation]\nroll_deg = 5.0\n')
    mine = flyloop.run(f, set=["schedule.delay_wingbeats=0.25"], out=tmp_path / "py")
    cli("run", f, "--set", "schedule.delay_wingbeats=0.25", "--out", tmp_path / "cli")
    assert same_bytes(mine.path / "summary.json", tmp_path / "cli" / "summary.json")


def test_the_frames_have_the_run_directorys_columns_and_types(tmp_path):
    r = flyloop.run(set=SHORT, in_process=True, out=tmp_path / "r")
    for name, df in [("timeseries", r.timeseries), ("exchanges", r.exchanges)]:
        header = (r.path / f"{name}.csv").read_text().split("\n", 1)[0].split(",")
        assert list(df.columns) == header
        assert list(r.columns(name)) == header  # the column dictionary, in file order
        types = dict(flyloop._native.column_types(name))
        for c in df.columns:
            kind = types[c]
            if kind == "int":
                assert df[c].dtype == np.int64, c
            elif kind == "float":
                assert df[c].dtype == np.float64, c
            else:
                assert pd.api.types.is_string_dtype(df[c]), c
    ts = r.timeseries
    assert ts["step"].iloc[0] == 0 and ts["step"].is_monotonic_increasing
    assert set(r.exchanges["source"]) == {"circuit-3"}
    # Floats are read back to their bits: the CSV's text is Rust's shortest round trip.
    lines = (r.path / "timeseries.csv").read_text().split("\n")
    for i in (1, 7, len(ts)):
        raw = lines[i].split(",")
        for j, c in enumerate(ts.columns):
            if ts[c].dtype == np.float64:
                assert float(raw[j]) == ts[c].iloc[i - 1], (i, c)
    # Lockstep leaves the wall latency empty: a float column of NaN.
    assert r.exchanges["latency_wall_s"].isna().all()


def test_a_bad_setting_raises_with_the_commands_message(tmp_path, cli):
    p = cli("run", "--set", "schedule.delay_wingbeats=-1", "--out", tmp_path / "c", check=False)
    assert p.returncode != 0
    with pytest.raises(flyloop.FlyloopError) as e:
        flyloop.run(set={"schedule.delay_wingbeats": -1}, out=tmp_path / "p")
    assert p.stderr.strip() == f"flyloop: error: {e.value}"
    assert "allowed: 0 to 30" in str(e.value)
    assert not (tmp_path / "p").exists()  # refused before anything is written
    with pytest.raises(flyloop.FlyloopError) as v:
        flyloop.validate(set={"schedule.delay_wingbeats": -1})
    assert str(v.value) == str(e.value)


def test_an_unknown_setting_and_a_missing_file_raise_with_the_commands_message(tmp_path, cli):
    for args, sets in [
        (["--set", "schedule.no_such=1"], {"schedule.no_such": 1}),
        ([tmp_path / "missing.toml"], None),
    ]:
        p = cli("run", *args, "--out", tmp_path / "c", check=False)
        with pytest.raises(flyloop.FlyloopError) as e:
            flyloop.run(tmp_path / "missing.toml" if sets is None else None, set=sets,
                        out=tmp_path / "p")
        assert p.stderr.strip().endswith(f"flyloop: error: {e.value}")


def test_validate_says_what_the_command_says(tmp_path, cli):
    f = tmp_path / "s.toml"
    f.write_text("[run]\nwingbeats = 30\n")
    out = cli("validate", f).stdout.strip()
    assert flyloop.validate(f) == out
    root = pathlib.Path(__file__).resolve().parents[2]
    c = root / "circuits" / "pid-pitch.toml"
    assert flyloop.validate(c) == cli("validate", c).stdout.strip()
    bad = tmp_path / "bad.toml"
    bad.write_text("[schedule]\ndelay_wingbeats = -2\n")
    p = cli("validate", bad, check=False)
    with pytest.raises(flyloop.FlyloopError) as e:
        flyloop.validate(bad)
    assert p.stderr.strip() == f"flyloop: error: {e.value}"


def test_settings_are_the_commands_table(cli):
    rows = flyloop.settings()
    assert rows == json.loads(cli("settings", "--json").stdout)
    assert any(r["path"] == "schedule.delay_wingbeats" for r in rows)


def test_a_sweep_gives_the_commands_results(tmp_path, cli):
    f = tmp_path / "sw.toml"
    f.write_text(textwrap.dedent("""
        [sweep]
        name = "tiny"
        [base]
        run.wingbeats = 6
        [[axis]]
        path = "schedule.delay_wingbeats"
        name = "Td"
        values = [0.25, 0.5]
    """))
    df = flyloop.sweep(f, jobs=1, out=tmp_path / "py", plots=False, in_process=True)
    cli("sweep", f, "--jobs", "1", "--out", tmp_path / "cli", "--no-plots", "--in-process")
    assert list(df["Td"]) == [0.25, 0.5]
    # The same rows, save the wall times of each point.
    theirs = pd.read_csv(tmp_path / "cli" / "results.csv", **flyloop._round_trip())
    keep = [c for c in df.columns if "wall" not in c]
    pd.testing.assert_frame_equal(df[keep], theirs[keep])


def test_missing_executables_raise_naming_where_they_were_looked_for(tmp_path):
    before = flyloop.bin_dir()
    try:
        flyloop.set_bin_dir(tmp_path)
        with pytest.raises(flyloop.FlyloopError) as e:
            flyloop.run(set=SHORT, out=tmp_path / "r")
        assert f"missing executable flyloop-sim (looked for in {tmp_path}" in str(e.value)
    finally:
        flyloop.set_bin_dir(before)
    # In-process needs none.
    assert flyloop.run(set=SHORT, in_process=True, out=tmp_path / "r2").summary["complete"]


@pytest.mark.parametrize("in_process", [False, True])
def test_ctrl_c_stops_the_flight_keeps_its_files_and_raises_keyboard_interrupt(tmp_path, in_process):
    out = tmp_path / "r"
    script = textwrap.dedent(f"""
        import flyloop, sys
        try:
            flyloop.run(set={{"run.wingbeats": 100000}}, in_process={in_process}, out={str(out)!r})
        except KeyboardInterrupt as e:
            print("KeyboardInterrupt:", e, flush=True)
            # The interpreter's handler is back: a second flight runs to its end.
            r = flyloop.run(set={{"run.wingbeats": 4}}, in_process={in_process}, out={str(out) + "-2"!r})
            print("again:", r.summary["complete"], flush=True)
            sys.exit(0)
        sys.exit(3)
    """)
    before = {p for p in os.listdir("/dev/shm") if p.startswith("flyloop_")}
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    deadline = time.time() + 60
    while not (out / "timeseries.csv").exists() or (out / "timeseries.csv").stat().st_size < 20000:
        assert time.time() < deadline and p.poll() is None, p.communicate()
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 0, stderr
    assert "KeyboardInterrupt:" in stdout
    if not in_process:  # the flight's own handler caught it and says so
        assert "interrupted by a signal" in stdout
    assert "again: True" in stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["finished"] and not manifest["complete"]
    rows = (out / "timeseries.csv").read_text().count("\n")
    assert rows > 10
    after = {p for p in os.listdir("/dev/shm") if p.startswith("flyloop_")}
    assert after <= before, sorted(after - before)


def test_a_panic_inside_flyloop_is_an_exception_not_a_crash():
    with pytest.raises(flyloop.FlyloopError, match="internal error: flyloop panicked: a panic the tests asked for"):
        flyloop._native.panic_for_test()
    assert flyloop.validate().startswith("scenario OK")  # the interpreter goes on


def test_a_sweep_with_several_bad_values_lists_every_one_before_anything_runs(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[sweep]\nname = "bad"\n[base]\nrun.wingbeats = 4\n'
                 '[[axis]]\npath = "schedule.sensing_interval_wingbeats"\nvalues = [1.0, 0.0, -2.0]\n'
                 '[[axis]]\npath = "schedule.delay_wingbeats"\nvalues = [0.5, 31.0]\n')
    said = ["axis 1 (schedule.sensing_interval_wingbeats) = 0.0",
            "axis 1 (schedule.sensing_interval_wingbeats) = -2.0",
            "axis 2 (schedule.delay_wingbeats) = 31.0"]
    with pytest.raises(flyloop.FlyloopError) as e:
        flyloop.sweep(f, jobs=1, out=tmp_path / "out", in_process=True)
    assert "3 problems" in str(e.value) and all(s in str(e.value) for s in said), str(e.value)
    assert not (tmp_path / "out").exists()
    with pytest.raises(flyloop.FlyloopError) as e:
        flyloop.validate(f)
    assert all(s in str(e.value) for s in said), str(e.value)
