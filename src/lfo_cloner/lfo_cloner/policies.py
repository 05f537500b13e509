"""Policy files for the ``clone`` node: a trained PFA (``lfo-pfa``), a learner (``lfo-cloner``)
or a context model (``lfo-context``, from ``lfo_recognizer train``).

Either becomes one action table over the memory-model states, acted on by the same
:class:`lfo_cloner.rollout.TablePolicy` the vectorised experiments use, so a clone on a robot
behaves exactly like the clone in a simulated rollout with the same seed. A context model has
no table (its prediction depends on the whole history): it acts through
:class:`lfo_cloner.context_learner.ContextPolicy`, the policy of the experiment's CTX clones.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfo_cloner.context_learner import ContextPolicy, MixturePolicy
from lfo_cloner.learners import LEARNER_FORMAT, LearnerFileError, learner_from_dict
from lfo_cloner.rollout import TablePolicy
from lfo_recognizer.context import CONTEXT_FORMAT, ContextModel
from lfo_recognizer.mixture import MIXTURE_FILE, ChainMixture
from lfo_recognizer.pfa import MODEL_FORMAT, PFA, ModelFileError


@dataclass
class LoadedPolicy:
    """What a policy file holds: its action table, memory model, a display name and the
    alphabet it was trained with (spec dict; None: a file from before alphabets, the grid).
    A context model file gives ``context`` instead of a table (``table`` None, ``model`` 0):
    a ContextModel, or a ChainMixture for a mixture file (``lfo-context`` version 3)."""

    table: np.ndarray | None
    model: int
    name: str
    alphabet: dict | None = None
    sizes: tuple[int, int] = (16, 4)
    context: ContextModel | ChainMixture | None = None

    def policy(self, greedy: bool = False) -> TablePolicy | ContextPolicy | MixturePolicy:
        if isinstance(self.context, ChainMixture):
            return MixturePolicy([self.context], greedy=greedy)
        if self.context is not None:
            return ContextPolicy([self.context], greedy=greedy)
        return TablePolicy(self.table, self.model, greedy=greedy)

    @property
    def memory(self) -> str:
        """How the policy remembers: 'Model N' or 'context model'."""
        return "context model" if self.context is not None else f"Model {self.model}"


def load_policy(path: str | Path) -> LoadedPolicy:
    """Read a PFA model file or a learner file; one clear error for anything else."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelFileError(f"policy file {str(path)!r} does not exist; give a model file from "
                             f"'lfo_recognizer train' or a learner file from "
                             f"'lfo_cloner fit'") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise ModelFileError(f"policy file {str(path)!r} is unreadable or not JSON (truncated?); "
                             f"retrain or restore it") from None
    kind = data.get("format") if isinstance(data, dict) else None
    if kind == MODEL_FORMAT:
        pfa = PFA.from_dict(data, source=f"model file {str(path)!r}")
        return LoadedPolicy(pfa.action_proba_, pfa.model, f"PFA {pfa.label}".strip(),
                            pfa.alphabet_, (pfa.n_percepts_, pfa.n_actions_))
    if kind == LEARNER_FORMAT:
        learner = learner_from_dict(data, source=f"learner file {str(path)!r}")
        stored = data.get("alphabet")
        return LoadedPolicy(learner.action_table(), learner.model, learner.name, stored,
                            (learner.n_percepts_, learner.n_actions_))
    if kind == CONTEXT_FORMAT:
        if data.get("version") == MIXTURE_FILE.version:   # a chain mixture: MixturePolicy
            model = ChainMixture.from_dict(data, source=f"model file {str(path)!r}")
        else:
            model = ContextModel.from_dict(data, source=f"model file {str(path)!r}")
        return LoadedPolicy(None, 0, f"CTX {model.label}".strip(), model.alphabet_,
                            (model.n_percepts_, model.n_actions_), model)
    raise LearnerFileError(f"{str(path)!r} is neither an lfo-pfa or lfo-context model file nor "
                           f"an lfo-cloner learner file")
