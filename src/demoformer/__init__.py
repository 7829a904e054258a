"""demoformer: few-shot imitation learning with demonstration-conditioned transformers,
meta-trained with Reptile on Meta-World."""

from __future__ import annotations

__version__ = "0.1.0"
__all__ = ["FewShotPolicy", "metaworld_agent", "evaluate", "__version__"]


def __getattr__(name: str):
    """Import the heavy entry points (torch, MuJoCo) only when they are used."""
    if name == "metaworld_agent":
        from demoformer.evaluation.agent import metaworld_agent

        return metaworld_agent
    if name == "FewShotPolicy":
        from demoformer.training.fewshot import FewShotPolicy

        return FewShotPolicy
    if name == "evaluate":
        from demoformer.evaluation.evaluate import evaluate

        return evaluate
    raise AttributeError(f"module 'demoformer' has no attribute {name!r}")
