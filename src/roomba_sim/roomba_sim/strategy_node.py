"""``ros2 run roomba_sim strategy``: one of the six strategies of §3.2 driving a robot.

``world:=diff_drive`` drives the continuous robot with the strategy of the same name in
:mod:`roomba_sim.diff_strategies`: the scan's ranges (any layout of 360 beams 1° apart from
-π, as the diff-drive sim publishes; REP 117 infinities) give (``linear.x``, ``angular.z``).

Topics, stamping, seeding and the handling of re-sent scans are those of every driver
(:mod:`roomba_sim.driver_node`): ``scan`` in, one ``cmd_vel`` per scan out. With the same map
and seed, a run reproduces the :mod:`roomba_sim.batch` agent step for step.
"""

from __future__ import annotations

import numpy as np

from roomba_sim import diff_strategies
from roomba_sim.diff_drive import scan_to_ranges
from roomba_sim.driver_node import DriverNode, driver_parameters
from roomba_sim.node_params import at_least, choice, run_node
from roomba_sim.strategies import make_strategy

PARAMETERS = {
    "strategy": ("RND_WALK", "one of WALK, RND_WALK, CRASH, RND_CRASH, ZIGZAG, RND_ZIGZAG"),
    "world": ("grid", "grid (4-beam scan, grid moves) or diff_drive (360 beams, v and w)"),
    "switch_to": ("", "change to this strategy (fresh internal state) after switch_after "
                      "steps; '' = never"),
    "switch_after": (0, "steps with 'strategy' before switching to 'switch_to'"),
}


class StrategyNode(DriverNode):
    """Answers each scan with the strategy's command."""

    def __init__(self):
        super().__init__("strategy", PARAMETERS)
        self.world = choice("world", self.params["world"], ("grid", "diff_drive"))
        self.make = make_strategy if self.world == "grid" else diff_strategies.make_strategy
        self.strategy = self.make(self.params["strategy"])
        self.strategy.reset(1)
        self.switch_to = self.make(self.params["switch_to"]) if self.params[
            "switch_to"] else None
        self.switch_after = at_least("switch_after", self.params["switch_after"], 0)
        self.steps_answered = 0
        self.get_logger().info(
            f"strategy {self.strategy.name}, seed {self.params['seed']}"
            + (f", then {self.switch_to.name} after {self.switch_after} steps"
               if self.switch_to else ""))

    def choose(self, percept: int, uniform: float) -> int:
        return int(self.strategy.act(np.array([percept]), np.array([uniform]))[0])

    def answer(self, scan):
        if self.switch_to is not None and self.steps_answered == self.switch_after:
            self.get_logger().info(f"switching {self.strategy.name} -> {self.switch_to.name} "
                                   f"at step {self.steps_answered + 1}")
            self.strategy, self.switch_to = self.switch_to, None
            self.strategy.reset(1)
        if self.world == "grid":
            velocity = super().answer(scan)
        else:
            ranges = scan_to_ranges(scan.ranges, scan.angle_min, scan.angle_increment)
            v, w = self.strategy.act(ranges[None, :], np.array([self.rng.random()]))
            velocity = float(v[0]), 0.0, float(w[0])
        self.steps_answered += 1
        return velocity


def main(args=None) -> int:
    return run_node("strategy", StrategyNode, args, finish=StrategyNode.wait_for_readers,
                    parameters=driver_parameters(PARAMETERS),
                    example="ros2 run roomba_sim strategy --ros-args -p strategy:=RND_CRASH "
                            "-p seed:=3")


if __name__ == "__main__":
    raise SystemExit(main())
