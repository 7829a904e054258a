"""Behaviour cloning on pairs of demonstrations: the L_bc loss, multi-task and Reptile
pre-training with early stopping on validation tasks, and fine-tuning on K demonstrations."""
