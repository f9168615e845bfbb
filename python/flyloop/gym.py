"""A Gymnasium environment in which the agent takes the circuit's place.

    import gymnasium as gym
    import flyloop.gym  # registers flyloop/Hover-v0 and its variants
    env = gym.make("flyloop/Hover-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

**Timing.** A flight's schedule is the agent's: the sensors measure every ``Ts``
(``schedule.sensing_interval_wingbeats``) and a command acts ``Td``
(``schedule.delay_wingbeats``) after its measurement's sensing time, at the first
integration step at or after it, through the same stage code and the same interval order as
a flight (``flight::twin``). An observation is one measurement; ``step(action)`` answers it
and runs the flight on to the next measurement. With ``Ts = 1`` and ``Td = 0.5`` (the
default scenario) a step is one wingbeat and each action acts half a wingbeat after the
measurement it answers.

**Observation.** What the circuit would receive: the afferent channels of the measurement
(``flyloop._native.afferent_names()``, the afferent columns of ``exchanges.csv``), as the
scenario's ``sensors.kind`` (halteres, gyro or attitude) fills them; ``observe=`` picks a
subset.

**Action.** One amplitude per mode the scenario's circuit drives (its output nodes, in file
order: ``env.modes``, in each mode's unit), bounded to ``[-action_bound, action_bound]``
(a scalar or one bound per mode; default: the largest amplitude the sim accepts of each mode,
``protocol::modes::Mode::limit``, 0.8 rad for the stroke offset) and clipped to it. A mode the circuit does not drive stays 0,
as in a flight.

**Reward** (per step, from the true state at the new measurement's sample):
``upright * cos(pitch) cos(roll) - pitch * pitch^2 - roll * roll^2 - rates * |omega|^2 -
energy * |action|^2``, angles in rad from the trimmed hover attitude, ``omega`` the body rates
in rad/s; the weights are ``reward=`` (defaults in :data:`DEFAULT_REWARD`), or ``reward=`` is
a function ``f(info, action) -> float``. **Termination**: the pitch or roll error exceeds
``max_tilt_deg`` (default 60). **Truncation**: the flight's end (``run.wingbeats``).

**Reset.** Each episode starts from the hover start with a perturbation drawn from the
environment's generator (seeded by ``reset(seed=...)``): ``perturbation=`` maps a
``perturbation.*`` field to a value or a ``(low, high)`` range; with ``gusts=True`` the
scenario's gusts get a drawn ``gusts.seed``. ``reset(options={"perturbation": {...}})`` sets
one episode's values.

With ``record=FOLDER`` each episode writes a run directory ``FOLDER/episode-<n>`` exactly as
``flyloop run --in-process`` does (the same bytes for the same commands; ``env.unwrapped.run``
is it as a :class:`flyloop.Run` once the episode ends; a terminated episode's is finished as
incomplete). ``render()`` (``render_mode =
"rgb_array"``) draws the episode so far: pitch and roll from trim and the commands.

**Through the processes** (``in_process=False``): each episode starts the sim and sensors
processes as ``flyloop run`` does, and the agent answers as the circuit peer (``flight::peer``:
the circuit process's own loop on a thread of this interpreter); an observation is the
measurement message the circuit process would have received, the action becomes its command
message. The run directory is ``flyloop run``'s (into ``record=``, else only its summary, in
a temporary folder removed after the episode). A crashed sim or sensors process raises :class:`FlyloopError`
naming it; ``close()`` stops the processes and removes their shared memory. An agent slower
than ``fallback.silent_after_s`` per measurement is an error. Slower than in-process (see
``python/bench.py``): for checking a policy on the real message path, not for training.
"""

from __future__ import annotations

import math
import pathlib
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import gymnasium
import numpy as np
from gymnasium import spaces

from . import FlyloopError, Run, _native, _sets, _toml_value

DEFAULT_REWARD = {"upright": 1.0, "pitch": 1.0, "roll": 1.0, "rates": 0.0, "energy": 0.0}

AFFERENTS = tuple(_native.afferent_names())


class FlightEnv(gymnasium.Env):
    """A flight whose circuit is the agent (module docs: timing, observation, action, reward)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        scenario: Optional[str] = None,
        set: Union[Mapping[str, Any], Sequence[str], None] = None,
        *,
        perturbation: Optional[Mapping[str, Any]] = None,
        gusts: bool = False,
        reward: Union[Mapping[str, float], Callable, None] = None,
        max_tilt_deg: float = 60.0,
        action_bound: Union[float, Sequence[float], None] = None,
        observe: Optional[Sequence[str]] = None,
        record: Optional[str] = None,
        render_mode: Optional[str] = None,
        in_process: bool = True,
    ):
        super().__init__()
        self.scenario = None if scenario is None else str(scenario)
        self.sets = _sets(set)
        self.perturbation = dict(perturbation or {})
        self.gusts = gusts
        if callable(reward):
            self.reward_fn, self.weights = reward, None
        else:
            unknown = sorted(set_(reward or {}) - set_(DEFAULT_REWARD))
            if unknown:
                raise FlyloopError(
                    f"reward weights {unknown}: allowed {sorted(DEFAULT_REWARD)}"
                )
            self.reward_fn, self.weights = None, {**DEFAULT_REWARD, **(reward or {})}
        self.max_tilt_rad = math.radians(max_tilt_deg)
        self.record = None if record is None else pathlib.Path(record)
        self.in_process = bool(in_process)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise FlyloopError(f"render_mode = {render_mode!r}: allowed 'rgb_array' or None")
        self.render_mode = render_mode
        names = list(observe) if observe is not None else list(AFFERENTS)
        bad = [n for n in names if n not in AFFERENTS]
        if bad:
            raise FlyloopError(f"observe = {bad}: allowed {list(AFFERENTS)}")
        self.observed = names
        self._slots = np.array([AFFERENTS.index(n) for n in names])
        # One episode to learn the scenario's modes and schedule (and to check it at once).
        probe = _native.Episode(self.scenario, self.sets)
        self.facts = probe.facts()
        probe.close()
        if not self.in_process:
            # What only the flight through the processes refuses ([[swap]], processes.circuit,
            # a run name that cannot name a folder), said now rather than at the first reset.
            _native.check_episode_through_processes(self.scenario, self.sets)
        self.modes = list(self.facts["modes"])
        if action_bound is None:
            action_bound = self.facts["mode_limits"]
        bound = np.broadcast_to(np.asarray(action_bound, dtype=np.float64), (len(self.modes),))
        if not np.all(bound > 0):
            raise FlyloopError(f"action_bound = {action_bound!r}: allowed positive numbers")
        self.action_space = spaces.Box(-bound, bound.copy(), dtype=np.float64)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(len(names),), dtype=np.float64
        )
        self._episode = None
        self._episodes = 0
        self._last = None
        self._history = []
        self.run: Optional[Run] = None

    # -- the episode -------------------------------------------------------------------

    def _draw(self, spec: Mapping[str, Any]) -> list:
        sets = []
        for field, v in spec.items():
            if isinstance(v, (tuple, list)) and len(v) == 2 and not isinstance(v[0], (list, tuple)):
                v = float(self.np_random.uniform(v[0], v[1]))
            sets.append(f"perturbation.{field}={_toml_value(v)}")
        return sets

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self._close_episode()
        options = options or {}
        sets = list(self.sets) + self._draw(options.get("perturbation", self.perturbation))
        if self.gusts:
            sets.append(f"gusts.seed={int(self.np_random.integers(0, 2**31 - 1))}")
        out = None
        if self.record is not None:
            out = str(self.record / f"episode-{self._episodes}")
        self._episodes += 1
        self._out = out
        self.run = None
        self._episode = _native.Episode(self.scenario, sets, out, not self.in_process)
        self._history = []
        d = self._episode.next(None)
        if d is None:
            raise FlyloopError("the flight ended before its first measurement")
        self._last = d
        return self._observation(d), self._info(d)

    def step(self, action):
        if self._episode is None:
            raise FlyloopError("step() before reset()")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(len(self.modes)),
                    self.action_space.low, self.action_space.high)
        self._history.append((self._last, a))
        d = self._episode.next(a.tolist())
        truncated = d is None
        if d is None:
            d = self._last
            self._finish()
        self._last = d
        info = self._info(d)
        if self.reward_fn is not None:
            reward = float(self.reward_fn(info, a))
        else:
            reward = self._reward(d, a)
        terminated = (
            abs(d["pitch_from_trim_rad"]) > self.max_tilt_rad
            or abs(d["roll_rad"]) > self.max_tilt_rad
        )
        if terminated and not truncated:
            # A recorded episode's run directory is finished as incomplete, and kept.
            self._close_episode()
            if self._out is not None:
                self.run = Run(self._out)
        return self._observation(d), reward, bool(terminated), bool(truncated), info

    def _reward(self, d: dict, a: np.ndarray) -> float:
        w = self.weights
        p, r = d["pitch_from_trim_rad"], d["roll_rad"]
        om = d["omega_body_rad_s"]
        return float(
            w["upright"] * math.cos(p) * math.cos(r)
            - w["pitch"] * p * p
            - w["roll"] * r * r
            - w["rates"] * (om[0] ** 2 + om[1] ** 2 + om[2] ** 2)
            - w["energy"] * float(np.dot(a, a))
        )

    def _observation(self, d: dict) -> np.ndarray:
        return np.asarray(d["afferents"], dtype=np.float64)[self._slots]

    @staticmethod
    def _info(d: dict) -> dict:
        return {
            "measurement": d["index"],
            "t_s": d["t_s"],
            "sample_step": d["sample_step"],
            "pitch_from_trim_rad": d["pitch_from_trim_rad"],
            "roll_rad": d["roll_rad"],
            "omega_body_rad_s": list(d["omega_body_rad_s"]),
        }

    def _finish(self):
        """The flight has ended: a recorded episode's run directory is complete."""
        self._episode = None
        if self._out is not None:
            self.run = Run(self._out)

    def _close_episode(self):
        if self._episode is not None:
            self._episode.close()
            self._episode = None

    def close(self):
        self._close_episode()
        super().close()

    # -- render ------------------------------------------------------------------------

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = [h[0]["t_s"] for h in self._history] or [0.0]
        pitch = [math.degrees(h[0]["pitch_from_trim_rad"]) for h in self._history] or [0.0]
        roll = [math.degrees(h[0]["roll_rad"]) for h in self._history] or [0.0]
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 4), dpi=80, sharex=True)
        ax1.plot(t, pitch, label="pitch from trim")
        ax1.plot(t, roll, label="roll")
        ax1.set_ylabel("deg")
        ax1.legend(loc="upper right")
        for i, m in enumerate(self.modes):
            ax2.step(t, [h[1][i] for h in self._history] or [0.0], where="post", label=m)
        ax2.set_xlabel("sensing time, s")
        ax2.set_ylabel("command")
        ax2.legend(loc="upper right")
        fig.tight_layout()
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        plt.close(fig)
        return img


set_ = set  # the builtin, under a name the `set=` parameter does not hide


def _register():
    # The default scenario (pitch held by a pd-time-delayed circuit's single mode, the
    # stroke offset, on ideal rates; Ts = 1, Td = 0.5 wingbeat), short episodes.
    base = {"run.wingbeats": 40}
    variants = {
        "flyloop/Hover-v0": dict(set=base, perturbation={"pitch_deg": (-30.0, 30.0)}),
        "flyloop/HoverGusts-v0": dict(
            set={**base, "gusts.rate_per_wingbeat": 0.2, "gusts.torque_sd_body_nm": [0.0, 2e-9, 0.0]},
            perturbation={"pitch_deg": (-10.0, 10.0)},
            gusts=True,
        ),
        "flyloop/HoverHalteres-v0": dict(
            set={**base, "sensors.kind": "halteres"},
            perturbation={"pitch_deg": (-30.0, 30.0)},
        ),
        "flyloop/Hover3Axis-v0": dict(
            set={**base, "circuit.file": "pd-time-delayed-3axis"},
            perturbation={
                "pitch_deg": (-20.0, 20.0),
                "roll_deg": (-20.0, 20.0),
                "yaw_deg": (-20.0, 20.0),
            },
        ),
    }
    for env_id, kwargs in variants.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="flyloop.gym:FlightEnv", kwargs=kwargs)


_register()
