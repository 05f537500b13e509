"""``ros2 run roomba_sim strategy``: one of the six strategies of §3.2 driving a robot.

Topics, stamping, seeding and the handling of re-sent scans are those of every driver
(:mod:`roomba_sim.driver_node`): ``scan`` in, one ``cmd_vel`` per scan out. With the same map
and seed, a run reproduces the :mod:`roomba_sim.batch` agent step for step.
"""

from __future__ import annotations

import numpy as np

from roomba_sim.driver_node import DriverNode, driver_parameters
from roomba_sim.node_params import run_node
from roomba_sim.strategies import make_strategy

PARAMETERS = {
    "strategy": ("RND_WALK", "one of WALK, RND_WALK, CRASH, RND_CRASH, ZIGZAG, RND_ZIGZAG"),
}


class StrategyNode(DriverNode):
    """Answers each scan with the strategy's command."""

    def __init__(self):
        super().__init__("strategy", PARAMETERS)
        self.strategy = make_strategy(self.params["strategy"])
        self.strategy.reset(1)
        self.get_logger().info(f"strategy {self.strategy.name}, seed {self.params['seed']}")

    def choose(self, percept: int, uniform: float) -> int:
        return int(self.strategy.act(np.array([percept]), np.array([uniform]))[0])


def main(args=None) -> int:
    return run_node("strategy", StrategyNode, args, finish=StrategyNode.wait_for_readers,
                    parameters=driver_parameters(PARAMETERS),
                    example="ros2 run roomba_sim strategy --ros-args -p strategy:=RND_CRASH "
                            "-p seed:=3")


if __name__ == "__main__":
    raise SystemExit(main())
