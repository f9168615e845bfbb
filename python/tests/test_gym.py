"""flyloop.gym.FlightEnv: Gymnasium's checks, and episodes that equal flights bit for bit."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flyloop
from flyloop.gym import FlightEnv
from conftest import same_bytes

SETS = {"run.wingbeats": 16, "perturbation.pitch_deg": 12.0}


def fly(env, policy):
    """One episode from reset(seed=0): the number of steps and the return."""
    obs, info = env.reset(seed=0)
    n, total = 0, 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(n, obs))
        n, total = n + 1, total + reward
        if terminated or truncated:
            return n, total


@pytest.mark.parametrize("env_id", ["flyloop/Hover-v0", "flyloop/Hover3Axis-v0",
                                    "flyloop/HoverHalteres-v0", "flyloop/HoverGusts-v0"])
def test_gymnasiums_check_env_passes(env_id):
    env = gymnasium.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_the_spaces_are_the_scenarios_modes_and_afferents():
    env = FlightEnv(set={"circuit.file": "pd-time-delayed-3axis", "run.wingbeats": 4})
    assert env.modes == ["stroke_offset", "amplitude_asymmetry", "wing_pitch_asymmetry"]
    assert env.action_space.shape == (3,)
    assert np.all(env.action_space.high == 0.8)  # the sim's limit of each angle mode
    assert env.observation_space.shape == (len(flyloop._native.afferent_names()),)
    env2 = FlightEnv(set=SETS, observe=["pitch_rad", "pitch_rate_rad_s"])
    obs, _ = env2.reset(seed=0)
    assert obs.shape == (2,)
    with pytest.raises(flyloop.FlyloopError, match="observe"):
        FlightEnv(observe=["no_such_afferent"])
    with pytest.raises(flyloop.FlyloopError, match="allowed: 0 to 30"):
        FlightEnv(set={"schedule.delay_wingbeats": -1})


def test_a_step_is_one_measurement_on_the_schedule():
    # Ts = 0.5 wingbeat: a measurement every half wingbeat; the observation is the afferents
    # the circuit would have been given.
    env = FlightEnv(set={**SETS, "schedule.sensing_interval_wingbeats": 0.5})
    obs, info = env.reset(seed=0)
    times = [info["t_s"]]
    while True:
        obs, _, te, tr, info = env.step(np.zeros(1))
        if te or tr:
            break
        times.append(info["t_s"])
    steps = np.diff(times)
    assert np.allclose(steps, steps[0]) and len(times) == 2 * 16 + 1


def test_gymnasiums_check_env_passes_through_the_processes():
    env = FlightEnv(set={**SETS, "run.wingbeats": 6}, in_process=False)
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("in_process", [True, False])
def test_a_constant_zero_action_flies_the_open_loop_flight(tmp_path, in_process):
    env = FlightEnv(set=SETS, record=tmp_path / "env", in_process=in_process)
    fly(env, lambda n, obs: np.zeros(1))
    assert env.run is not None
    ol = flyloop.run(set=SETS, open_loop=True, out=tmp_path / "open-loop")
    assert same_bytes(env.run.path / "timeseries.csv", ol.path / "timeseries.csv")


@pytest.mark.parametrize("in_process,env_in_process", [(True, True), (False, True), (False, False)])
def test_replaying_the_shipped_pds_commands_flies_the_pd_flight_bit_for_bit(
        tmp_path, in_process, env_in_process):
    pd_run = flyloop.run(set=SETS, in_process=in_process, out=tmp_path / "pd")
    cmds = pd_run.exchanges["cmd_stroke_offset"].to_numpy()
    env = FlightEnv(set=SETS, record=tmp_path / "env", in_process=env_in_process)
    # The last measurement (at the flight's end) has no command in the flight's log: its
    # command would act after the end.
    n, _ = fly(env, lambda n, obs: np.array([cmds[n] if n < len(cmds) else 0.0]))
    assert n == len(cmds) + 1
    for f in ["timeseries.csv", "exchanges.csv", "summary.json"]:
        assert same_bytes(env.run.path / f, pd_run.path / f), f
    # And the observations were the afferents the circuit was given.
    obs_pitch = pd_run.exchanges["pitch_rad"].to_numpy()
    env2 = FlightEnv(set=SETS, observe=["pitch_rad"], in_process=env_in_process)
    seen = []
    fly(env2, lambda n, obs: (seen.append(obs[0]), np.array([cmds[n] if n < len(cmds) else 0.0]))[1])
    assert np.array_equal(np.array(seen[: len(cmds)]), obs_pitch)


def test_episodes_are_seeded():
    env = gymnasium.make("flyloop/HoverGusts-v0")
    a = fly(env.unwrapped, lambda n, obs: np.zeros(1))
    b = fly(env.unwrapped, lambda n, obs: np.zeros(1))
    assert a == b
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    assert not np.array_equal(o1, o2)


def test_tumbling_terminates_and_the_reward_weights_apply():
    env = FlightEnv(set={"run.wingbeats": 200, "perturbation.pitch_deg": 30.0}, max_tilt_deg=45)
    n, _ = fly(env, lambda n, obs: np.zeros(1))
    assert n < 200  # the fly left alone tumbles past 45 degrees
    upright_only = FlightEnv(set=SETS, reward={"pitch": 0.0, "roll": 0.0})
    _, r = fly(upright_only, lambda n, obs: np.zeros(1))
    energy = FlightEnv(set=SETS, reward={"pitch": 0.0, "roll": 0.0, "energy": 1.0})
    _, r2 = fly(energy, lambda n, obs: np.full(1, 0.1))
    assert r <= 17 and r2 < r
    with pytest.raises(flyloop.FlyloopError, match="reward weights"):
        FlightEnv(reward={"pich": 1.0})


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vectorised_environments_run(mode):
    envs = gymnasium.make_vec("flyloop/Hover-v0", num_envs=3, vectorization_mode=mode)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (3, 10)
    for _ in range(5):
        obs, rew, term, trunc, _ = envs.step(np.zeros((3, 1)))
    assert rew.shape == (3,) and np.all(np.isfinite(rew))
    # Each copy drew its own perturbation.
    assert len({round(float(r), 12) for r in rew}) == 3
    envs.close()


def test_render_draws_the_episode():
    env = FlightEnv(set=SETS, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(4):
        env.step(np.zeros(1))
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert img.std() > 0


def test_the_learning_example_improves_its_return_with_a_fixed_seed():
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))
    import learn_pd_gains

    gains, history = learn_pd_gains.train(iterations=3, seed=0, log=None)
    assert history[-1] > history[0] + 5.0, history
    assert gains[0] < 0  # a nose-up error answered by a backward stroke offset


# -- through the processes: faults, closing, Ctrl-C ------------------------------------------

def _processes_and_memory(run_dir: pathlib.Path):
    """The pids the run started that are still alive, and its shared-memory files."""
    pids = []
    for line in (run_dir / "events.jsonl").read_text().splitlines():
        e = json.loads(line)
        if e.get("event") in ("process_started", "process_restarted"):
            pids.append(e["pid"])
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
            alive.append(pid)
        except ProcessLookupError:
            pass
    run_id = json.loads((run_dir / "manifest.json").read_text())["run_id"]
    shm = [f for f in os.listdir("/dev/shm") if f.startswith(f"flyloop_{run_id}_")]
    return pids, alive, shm


def test_closing_the_env_mid_episode_stops_the_processes_and_removes_the_shared_memory(tmp_path):
    env = FlightEnv(set={**SETS, "run.wingbeats": 100000}, record=tmp_path / "env", in_process=False)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(1))
    run_dir = tmp_path / "env" / "episode-0"
    pids, alive, _ = _processes_and_memory(run_dir)
    assert len(pids) == 2 and alive == pids  # the sim and the sensors, flying
    env.close()
    _, alive, shm = _processes_and_memory(run_dir)
    assert alive == [] and shm == []
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["finished"] and not manifest["complete"]


def test_ctrl_c_during_an_episode_through_the_processes_raises_and_cleans_up(tmp_path):
    out = tmp_path / "env"
    script = textwrap.dedent(f"""
        import sys
        import numpy as np
        from flyloop.gym import FlightEnv
        env = FlightEnv(set={{"run.wingbeats": 100000}}, record={str(out)!r}, in_process=False)
        env.reset(seed=0)
        try:
            n = 0
            while True:
                env.step(np.zeros(1))
                n += 1
                if n == 20:
                    print("stepping", flush=True)
        except KeyboardInterrupt:
            env.close()
            print("KeyboardInterrupt, closed", flush=True)
            sys.exit(0)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "stepping", p.communicate()
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 0 and "KeyboardInterrupt, closed" in stdout, stderr
    _, alive, shm = _processes_and_memory(out / "episode-0")
    assert alive == [] and shm == []


def _run_dir_of_child_processes():
    """The run directory the flyloop processes this interpreter started are flying in, from
    their command lines."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = pathlib.Path(f"/proc/{entry}/stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            args = pathlib.Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        if ppid != os.getpid():
            continue
        for a in args:
            p = pathlib.Path(os.fsdecode(a))
            for d in (p, p.parent):
                if d.is_absolute() and (d / "manifest.json").is_file():
                    return d
    return None


def test_an_episode_through_the_processes_without_record_writes_only_a_summary():
    # The run directory of an unrecorded episode is scratch, removed at the end: it used to
    # get the whole of a run (time series, exchanges, and at the end a plot) for nobody.
    env = FlightEnv(set={**SETS, "run.wingbeats": 100000}, in_process=False)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(1))
    run_dir = _run_dir_of_child_processes()
    written = {p.name for p in run_dir.iterdir()} if run_dir else set()
    env.close()
    assert run_dir is not None and "manifest.json" in written, written
    assert not written & {"timeseries.csv", "exchanges.csv"}, written
    assert not run_dir.exists()  # and the scratch folder is gone


def test_a_crashed_sim_process_raises_naming_it(tmp_path, monkeypatch):
    monkeypatch.setenv("FLYLOOP_FAULT", "sim-1:crash-at:5")
    env = FlightEnv(set=SETS, record=tmp_path / "env", in_process=False)
    with pytest.raises(flyloop.FlyloopError, match="flyloop-sim ended with"):
        fly(env, lambda n, obs: np.zeros(1))
    _, alive, shm = _processes_and_memory(tmp_path / "env" / "episode-0")
    assert alive == [] and shm == []


def test_what_the_agent_cannot_take_the_place_of_is_refused():
    with pytest.raises(flyloop.FlyloopError, match=r"processes.circuit.*takes the circuit process's place"):
        FlightEnv(set={**SETS, "processes.circuit": ["python3", "x.py"]}, in_process=False)
