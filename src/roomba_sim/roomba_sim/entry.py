"""Console scripts of roomba_sim (see :mod:`roomba_sim.launcher`)."""

from roomba_sim.launcher import guarded

NODE = 0  # a node exits 0 on SIGINT, also during start-up; tools exit 130

sim = guarded("roomba_sim.sim_node:main", NODE)
strategy = guarded("roomba_sim.strategy_node:main", NODE)
