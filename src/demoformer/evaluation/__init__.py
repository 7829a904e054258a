"""Evaluation in simulation: the rollout loop at the bottom (``rollout``), a fine-tuned run
folder (``finetuned``), parallel workers (``workers``), videos (``video``), ``evaluate`` itself,
the Meta-World ``Agent`` adapter (``agent``), and the validation tasks' success that pre-training
can early-stop on (``validation``)."""
