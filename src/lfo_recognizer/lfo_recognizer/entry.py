"""Console scripts of lfo_recognizer (see :mod:`roomba_sim.launcher`)."""

from roomba_sim.launcher import guarded

NODE = 0  # a node exits 0 on SIGINT, also during start-up; tools exit 130

experiment = guarded("lfo_recognizer.experiment:entry_point")
record = guarded("lfo_recognizer.record_node:main", NODE)
train = guarded("lfo_recognizer.train:entry_point")
recognize = guarded("lfo_recognizer.recognize_node:main", NODE)
plot = guarded("lfo_recognizer.plot:entry_point")
train_classifier = guarded("lfo_recognizer.train_classifier:entry_point")
