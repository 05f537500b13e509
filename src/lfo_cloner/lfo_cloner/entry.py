"""Console scripts of lfo_cloner (see :mod:`roomba_sim.launcher`)."""

from roomba_sim.launcher import guarded

experiment = guarded("lfo_cloner.experiment:entry_point")
clone = guarded("lfo_cloner.clone_node:main")
fit = guarded("lfo_cloner.fit:entry_point")
