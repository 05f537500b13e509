"""Console scripts of lfo_recognizer (see :mod:`roomba_sim.launcher`)."""

from roomba_sim.launcher import guarded

experiment = guarded("lfo_recognizer.experiment:entry_point")
record = guarded("lfo_recognizer.record_node:main")
train = guarded("lfo_recognizer.train:entry_point")
recognize = guarded("lfo_recognizer.recognize_node:main")
plot = guarded("lfo_recognizer.plot:entry_point")
