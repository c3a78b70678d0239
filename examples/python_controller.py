"""A tracking controller written in plain Python, run in neurotrack's compiled loop.

The class below is the conventional backstepping law (report eqs. 45, 46) and its analytic
rate, written with ``math`` only: no numba. Any object with ``reset(scenario)`` and
``command(t, estimate, reference)`` can be run this way (``neurotrack.control.protocol``);
the loop runs the plant, sensors and filters between two calls, at ``controller.rate``.

    python examples/python_controller.py [--duration SECONDS] [--rate HZ]

Use it from a scenario file with

    [controller]
    kind = "python"
    spec = "python_controller:Conventional"   # the module must be importable

or pass an object: ``neurotrack.simulate(scenario, controller=Conventional())``.
"""

from __future__ import annotations

import argparse
import math

import neurotrack as nt
from neurotrack.control.protocol import Command, Estimate, ReferenceState


def _wrap(angle: float) -> float:
    """Angle in [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Conventional:
    """Conventional backstepping (45, 46) with gains C1, C2, C3 from the scenario."""

    def reset(self, scenario) -> None:
        """Read the gains; the law has no state of its own."""
        c = scenario.controller
        self.c1, self.c2, self.c3 = float(c.c1), float(c.c2), float(c.c3)

    def command(self, t: float, estimate: Estimate, reference: ReferenceState) -> Command:
        """(v_r, ω_r) of (45, 46) and their rates along the error dynamics (34)."""
        x, y, th, v, w = estimate
        x_d, y_d, th_d, v_d, w_d, vd_dot, wd_dot = reference
        # Tracking error in the robot's frame (33).
        c, s = math.cos(th), math.sin(th)
        e_d = c * (x_d - x) + s * (y_d - y)
        e_l = -s * (x_d - x) + c * (y_d - y)
        e_th = _wrap(th_d - th)
        # The law (45, 46).
        v_r = self.c1 * e_d + v_d * math.cos(e_th)
        w_r = w_d + self.c2 * v_d * e_l + self.c3 * v_d * math.sin(e_th)
        # Its rate, with the error's rate (34) at the estimated twist.
        de_d = w * e_l - v + v_d * math.cos(e_th)
        de_l = -w * e_d + v_d * math.sin(e_th)
        de_th = w_d - w
        vr_dot = self.c1 * de_d + vd_dot * math.cos(e_th) - v_d * math.sin(e_th) * de_th
        wr_dot = (
            wd_dot
            + self.c2 * (vd_dot * e_l + v_d * de_l)
            + self.c3 * (vd_dot * math.sin(e_th) + v_d * math.cos(e_th) * de_th)
        )
        return Command(v_r, w_r, vr_dot, wr_dot)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="simulated time, s")
    parser.add_argument("--rate", type=float, default=None, help="control rate, Hz")
    args = parser.parse_args()
    overrides: dict[str, object] = {"sim.duration": args.duration}
    if args.rate is not None:
        overrides["controller.rate"] = args.rate
    scenario = nt.load_scenario("report", overrides=overrides)
    mine = nt.simulate(scenario, controller=Conventional()).metrics()
    compiled = nt.simulate(
        nt.load_scenario("report", overrides={**overrides, "controller.kind": "conventional"})
    ).metrics()
    for name in ("position_rmse", "velocity_jump", "control_effort"):
        print(f"{name:>16}  python {mine[name]:.6g}  compiled {compiled[name]:.6g}")


if __name__ == "__main__":
    main()
