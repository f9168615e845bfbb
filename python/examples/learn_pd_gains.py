"""Learn pitch gains by an evolution strategy that needs nothing beyond numpy.

The agent takes the circuit's place (``flyloop.gym.FlightEnv``): every Ts it receives the
measured body pitch and pitch rate, and its command, a stroke offset, acts Td later, on the
fly's own schedule (the default scenario's: Ts = 1 wingbeat, Td = 0.5 wingbeat). The policy
is linear, ``stroke_offset = k_theta * pitch + k_omega * pitch_rate``: the shape of the
review's time-delayed PD controller (the shipped ``pd-time-delayed`` circuit), with gains
learned from zero (the fly left alone tumbles) instead of tuned on a linear model.

The method is antithetic evolution strategies (Salimans et al. 2017, "Evolution Strategies
as a Scalable Alternative to Reinforcement Learning"): each iteration tries the gains
plus and minus a few Gaussian steps, each on the same perturbed starts (common random
numbers), and moves the gains along the rank-weighted steps.

    python python/examples/learn_pd_gains.py            # prints the return, iteration by iteration

To use a reinforcement-learning library instead, the environment is a plain Gymnasium one:
``pip install stable-baselines3`` and, for example,
``stable_baselines3.PPO("MlpPolicy", gymnasium.make("flyloop/Hover-v0")).learn(50_000)``.
"""

from __future__ import annotations

import numpy as np

from flyloop.gym import FlightEnv

OBSERVE = ["pitch_rad", "pitch_rate_rad_s"]
# Gains in units that make both about 1: k_theta in rad per rad, k_omega in rad per (100 rad/s).
SCALE = np.array([1.0, 0.01])


def make_env(wingbeats: int = 40) -> FlightEnv:
    """Hold pitch: perturbations of up to 30 degrees nose up or down; the reward is upright
    minus the squared pitch error, each wingbeat; an episode ends early past 60 degrees."""
    return FlightEnv(
        set={"run.wingbeats": wingbeats},
        observe=OBSERVE,
        perturbation={"pitch_deg": (-30.0, 30.0)},
        reward={"upright": 1.0, "pitch": 1.0, "roll": 0.0},
    )


def episode_return(env: FlightEnv, theta: np.ndarray, seed: int) -> float:
    """The return of the linear policy with gains ``theta * SCALE`` from the start drawn by
    ``seed``."""
    gains = theta * SCALE
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, reward, terminated, truncated, _ = env.step(np.array([gains @ obs]))
        total += reward
        if terminated or truncated:
            return total


def mean_return(env: FlightEnv, theta: np.ndarray, seeds) -> float:
    return float(np.mean([episode_return(env, theta, s) for s in seeds]))


def train(iterations: int = 8, directions: int = 4, sigma: float = 0.05, step: float = 0.01,
          starts: int = 3, seed: int = 0, env: FlightEnv | None = None, log=print):
    """Antithetic ES from zero gains; returns the gains (k_theta rad/rad, k_omega s) and the
    mean return of the gains before each iteration and after the last, on the same starts
    (drawn once from ``seed``)."""
    env = env or make_env()
    rng = np.random.default_rng(seed)
    theta = np.zeros(2)
    history = []
    seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=starts)]
    for it in range(iterations):
        history.append(mean_return(env, theta, seeds))
        if log:
            k = theta * SCALE
            log(f"iteration {it}: return {history[-1]:8.3f}  k_theta {k[0]:+.4f}  k_omega {k[1]:+.6f} s")
        eps = rng.standard_normal((directions, 2))
        plus = np.array([mean_return(env, theta + sigma * e, seeds) for e in eps])
        minus = np.array([mean_return(env, theta - sigma * e, seeds) for e in eps])
        # Rank weights: robust to the return's scale (a tumble ends an episode early).
        ranks = np.argsort(np.argsort(np.concatenate([plus, minus]))) / (2 * directions - 1) - 0.5
        w = ranks[:directions] - ranks[directions:]
        theta = theta + step / (directions * sigma) * (w @ eps)
    history.append(mean_return(env, theta, seeds))
    if log:
        k = theta * SCALE
        log(f"final:       return {history[-1]:8.3f}  k_theta {k[0]:+.4f}  k_omega {k[1]:+.6f} s")
    env.close()
    return theta * SCALE, history


if __name__ == "__main__":
    gains, history = train()
    print(f"learned: K_THETA = {gains[0]:.4f}, K_OMEGA = {gains[1]:.6f} s "
          f"(shipped pd-time-delayed: -0.2, -0.00145 s)")
