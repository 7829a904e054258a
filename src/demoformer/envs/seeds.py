"""The seed scheme: every task variation is made from an integer seed, and the ranges of the
stages never overlap (no leakage between demonstrations and evaluation).

* demonstrations: ``DEMO_SEED_BASE + collection_seed * SEED_STRIDE + index``
  (``index`` < ``SEED_STRIDE``), all below ``EVAL_SEED_BASE``;
* evaluation episodes: ``EVAL_SEED_BASE + evaluation_seed * SEED_STRIDE + episode``;
* PPO experts (``demoformer expert train``): training variations from
  ``EXPERT_TRAIN_SEED_BASE + seed * SEED_STRIDE``, and two fixed sets, for picking the best
  checkpoint (``EXPERT_SELECT_SEED_BASE + i``) and for its reported success
  (``EXPERT_REPORT_SEED_BASE + i``), never seen by the imitation learner;
* validation episodes of early stopping on success (``--val-criterion success``): one fixed
  set, ``VALIDATION_SEED_BASE + episode``, the same at every validation (between the experts'
  selection and report ranges, so never a demonstration's, an evaluation's or an expert's);
* imported demonstrations (``demoformer import``) without seeds of their own:
  ``IMPORTED_SEED_BASE + index``, labels only (their variation is unknown).
"""

from __future__ import annotations

SEED_STRIDE = 1_000_000
DEMO_SEED_BASE = 0
EVAL_SEED_BASE = 1_000_000_000
EXPERT_TRAIN_SEED_BASE = 2_000_000_000
EXPERT_SELECT_SEED_BASE = 3_000_000_000
VALIDATION_SEED_BASE = 3_250_000_000
EXPERT_REPORT_SEED_BASE = 3_500_000_000
IMPORTED_SEED_BASE = 4_000_000_000
SEED_LIMIT = 2**32


def demo_seed(collection_seed: int, index: int) -> int:
    """The variation seed of demonstration ``index`` of a collection with ``collection_seed``."""
    return DEMO_SEED_BASE + collection_seed * SEED_STRIDE + index


def eval_seed(evaluation_seed: int, episode: int) -> int:
    """The variation seed of evaluation ``episode`` with ``evaluation_seed``; never a demo seed."""
    return EVAL_SEED_BASE + evaluation_seed * SEED_STRIDE + episode


def expert_train_seed(seed: int) -> int:
    """The first training variation of a PPO expert trained with ``seed``."""
    return EXPERT_TRAIN_SEED_BASE + seed * SEED_STRIDE


def expert_selection_seeds(episodes: int) -> list[int]:
    """The fixed variations that pick a PPO expert's best checkpoint (the same for every seed)."""
    return [EXPERT_SELECT_SEED_BASE + i for i in range(episodes)]


def expert_report_seeds(episodes: int) -> list[int]:
    """The fixed variations of a PPO expert's reported success (disjoint from selection's)."""
    return [EXPERT_REPORT_SEED_BASE + i for i in range(episodes)]


def validation_seeds(episodes: int) -> list[int]:
    """The fixed variations of the validation episodes of early stopping on success."""
    return [VALIDATION_SEED_BASE + i for i in range(episodes)]


def imported_seed(index: int) -> int:
    """The seed recorded for imported demonstration ``index`` when its source gives none."""
    return IMPORTED_SEED_BASE + index


def is_eval_seed(seed: int) -> bool:
    """Whether ``seed`` lies in the evaluation range (a demonstration may never have one)."""
    return EVAL_SEED_BASE <= seed < EVAL_SEED_BASE + 1000 * SEED_STRIDE
