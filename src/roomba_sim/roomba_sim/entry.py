"""Console scripts of roomba_sim (see :mod:`roomba_sim.launcher`)."""

from roomba_sim.launcher import guarded

sim = guarded("roomba_sim.sim_node:main")
strategy = guarded("roomba_sim.strategy_node:main")
