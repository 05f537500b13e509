"""``ros2 run roomba_sim strategy``: one of the six strategies of §3.2 driving a robot.

Topics, stamping, seeding and the handling of re-sent scans are those of every driver
(:mod:`roomba_sim.driver_node`): ``scan`` in, one ``cmd_vel`` per scan out. With the same map
and seed, a run reproduces the :mod:`roomba_sim.batch` agent step for step.
"""

from __future__ import annotations

import numpy as np

from roomba_sim.driver_node import DriverNode
from roomba_sim.node_params import at_least, run_node
from roomba_sim.strategies import make_strategy

PARAMETERS = {
    "strategy": ("RND_WALK", "one of WALK, RND_WALK, CRASH, RND_CRASH, ZIGZAG, RND_ZIGZAG"),
    "switch_to": ("", "change to this strategy (fresh internal state) after switch_after "
                      "steps; '' = never"),
    "switch_after": (0, "steps with 'strategy' before switching to 'switch_to'"),
}


class StrategyNode(DriverNode):
    """Answers each scan with the strategy's command."""

    def __init__(self):
        super().__init__("strategy", PARAMETERS)
        self.strategy = make_strategy(self.params["strategy"])
        self.strategy.reset(1)
        self.switch_to = make_strategy(self.params["switch_to"]) if self.params[
            "switch_to"] else None
        self.switch_after = at_least("switch_after", self.params["switch_after"], 0)
        self.chosen = 0
        self.get_logger().info(
            f"strategy {self.strategy.name}, seed {self.params['seed']}"
            + (f", then {self.switch_to.name} after {self.switch_after} steps"
               if self.switch_to else ""))

    def choose(self, percept: int, uniform: float) -> int:
        if self.switch_to is not None and self.chosen == self.switch_after:
            self.get_logger().info(f"switching {self.strategy.name} -> {self.switch_to.name} "
                                   f"at step {self.chosen + 1}")
            self.strategy, self.switch_to = self.switch_to, None
            self.strategy.reset(1)
        self.chosen += 1
        return int(self.strategy.act(np.array([percept]), np.array([uniform]))[0])


def main(args=None) -> int:
    return run_node("strategy", StrategyNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
