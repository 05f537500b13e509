"""Console scripts of lfo_cloner (see :mod:`roomba_sim.launcher`)."""

from roomba_sim.launcher import guarded

NODE = 0  # a node exits 0 on SIGINT, also during start-up; tools exit 130

experiment = guarded("lfo_cloner.experiment:entry_point")
clone = guarded("lfo_cloner.clone_node:main", NODE)
fit = guarded("lfo_cloner.fit:entry_point")
