"""demoformer: few-shot imitation learning with demonstration-conditioned transformers."""

__version__ = "0.1.0"
