"""The bioinspired backstepping law as a policy of the Gymnasium environment.

The policy reads the observation (the estimated tracking error, twist and reference speed
and turn rate) and the reference's rates (``env.unwrapped.reference``), and computes the
law's command (report eqs. 49-51, the shunting neuron stepped every sim step with the
driving error of the last update, as the loop steps it) with the compiled kernels of
``neurotrack.control.backstepping``. Run to the scenario's duration, the environment's run
has the metrics of ``neurotrack run`` of the same scenario with the compiled law.

    python examples/gym_bioinspired.py [--scenario report] [--duration SECONDS] [--rate HZ]
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np

import neurotrack as nt
import neurotrack.gym  # registers neurotrack/Tracking-v0
from neurotrack.control.backstepping import (
    kinematic_command,
    kinematic_command_rate,
    shunting_step,
)
from neurotrack.control.tracking_error import error_rates
from neurotrack.lowering import kernel_inputs


class BioinspiredPolicy:
    """The bioinspired law (49-51) with the scenario's gains, one call per control update."""

    def __init__(self, scenario) -> None:
        law = scenario.model_copy(
            update={"controller": scenario.controller.model_copy(update={"kind": "bioinspired"})}
        )
        inputs, _ = kernel_inputs(law, draw=False)
        self.gains = inputs.gains
        self.v_s = float(inputs.z0[5])
        self.steps = int(scenario.control_period_steps)
        self.dt = float(scenario.sim.dt)

    def __call__(self, obs: np.ndarray, reference) -> np.ndarray:
        """(v_r, ω_r, v̇_r, ω̇_r) at this update; steps the neuron over the period."""
        e_d, e_l, e_th, v_h, w_h, v_d, w_d = (float(x) for x in obs)
        vd_dot, wd_dot = reference[5], reference[6]
        g = self.gains
        v_r, w_r = kinematic_command(g, e_d, e_l, e_th, self.v_s, v_d, w_d)
        de_d, de_l, de_th = error_rates(e_d, e_l, e_th, v_h, w_h, v_d, w_d)
        vr_dot, wr_dot, _ = kinematic_command_rate(
            g, e_d, e_l, e_th, de_d, de_l, de_th, self.v_s, v_d, vd_dot, wd_dot
        )
        for _ in range(self.steps):
            self.v_s = shunting_step(self.v_s, e_d, self.dt, g.a1, g.b1, g.d1)
        return np.array([v_r, w_r, vr_dot, wr_dot])


def run_policy(scenario) -> nt.Result:
    """One episode of the policy to the scenario's duration; the environment's run."""
    env = gymnasium.make("neurotrack/Tracking-v0", scenario=scenario, action="command")
    policy = BioinspiredPolicy(scenario)
    obs, _ = env.reset(seed=scenario.sim.seed)
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs, env.unwrapped.reference))
        if terminated or truncated:
            break
    if terminated:
        raise SystemExit(f"the run ended early: {info['reason']} at t = {info['t']:.6g} s")
    return env.unwrapped.result()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="report", help="preset name or scenario file")
    parser.add_argument("--duration", type=float, default=None, help="simulated time, s")
    parser.add_argument("--rate", type=float, default=None, help="control rate, Hz")
    args = parser.parse_args()
    overrides: dict[str, object] = {"controller.kind": "bioinspired"}
    if args.duration is not None:
        overrides["sim.duration"] = args.duration
    if args.rate is not None:
        overrides["controller.rate"] = args.rate
    scenario = nt.load_scenario(args.scenario, overrides=overrides)
    mine = run_policy(scenario).metrics()
    compiled = nt.simulate(scenario).metrics()
    for name, value in compiled.items():
        print(f"{name:>34}  policy {mine[name]!r}  compiled {value!r}")


if __name__ == "__main__":
    main()
