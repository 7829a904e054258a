"""Evaluation in simulation: the rollout loop at the bottom (``rollout``), a fine-tuned run
folder (``finetuned``), parallel workers (``workers``), videos (``video``), ``evaluate`` itself,
and the Meta-World ``Agent`` adapter (``agent``)."""
