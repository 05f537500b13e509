"""``ros2 run lfo_cloner clone``: a cloned behaviour driving a robot.

A drop-in replacement for ``ros2 run roomba_sim strategy`` (the same driver shell,
:mod:`roomba_sim.driver_node`: ``scan`` in, one ``cmd_vel`` per scan out, same stamping,
seeding and parameters), choosing the action from a trained policy file (parameter
``model``: an lfo-pfa or lfo-context model file from ``lfo_recognizer train`` or an lfo-cloner
learner file from ``lfo_cloner fit``) through the same :class:`lfo_cloner.rollout.TablePolicy`
(or, for a context model, :class:`lfo_cloner.context_learner.ContextPolicy`) the
vectorised experiments use, so a clone on a robot acts as the simulated clone with that seed.
Scans and commands go through the ``alphabet`` (``grid``, ``diff_drive`` or a YAML/JSON file):
a policy file trained with another alphabet is refused with one line.
"""

from __future__ import annotations

import numpy as np

from lfo_cloner.policies import load_policy
from lfo_recognizer.alphabets import check_alphabet, load_alphabet
from roomba_sim.driver_node import DriverNode, driver_parameters
from roomba_sim.node_params import ParameterError, run_node

PARAMETERS = {
    "model": ("", "policy file: an lfo-pfa or lfo-context model (train) or an lfo-cloner "
                  "learner (fit)"),
    "greedy": (False, "act by the most probable action instead of sampling"),
    "alphabet": ("grid", "observation alphabet: grid, diff_drive or a YAML/JSON file; must be "
                         "the model's"),
}


class CloneNode(DriverNode):
    """Answers each scan with the cloned behaviour's command."""

    def __init__(self):
        super().__init__("clone", PARAMETERS)
        p = self.params
        if not p["model"]:
            raise ParameterError("parameter 'model' is empty; pass -p model:=FILE (a model file "
                                 "from 'lfo_recognizer train' or a learner from 'lfo_cloner fit')")
        self.alphabet = load_alphabet(p["alphabet"], self.obstacle_range)
        loaded = load_policy(p["model"])
        check_alphabet(loaded.alphabet, self.alphabet, f"policy file {p['model']!r}",
                       loaded.sizes)
        self.policy = loaded.policy(greedy=p["greedy"])
        self.policy.reset(1)
        self.get_logger().info(f"cloning with {loaded.name} ({loaded.memory}) from "
                               f"{p['model']}, alphabet {self.alphabet.name}, seed {p['seed']}")

    def percept_of(self, scan) -> int:
        return self.alphabet.percept_of_scan(scan)

    def velocity(self, action: int) -> tuple[float, float, float]:
        return self.alphabet.command(action)

    def choose(self, percept: int, uniform: float) -> int:
        return int(self.policy.act(np.array([percept]), np.array([uniform]))[0])


def main(args=None) -> int:
    return run_node("clone", CloneNode, args, finish=CloneNode.wait_for_readers,
                    parameters=driver_parameters(PARAMETERS),
                    example="ros2 run lfo_cloner clone --ros-args "
                            "-p model:=models/RND_CRASH.model1.json -p seed:=4")


if __name__ == "__main__":
    raise SystemExit(main())
