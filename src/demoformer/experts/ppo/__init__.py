"""PPO experts learned per task, as the paper's demonstrators were: ``expert_file`` (the
safetensors format, the experts folder's index), ``trainer`` (one task's Stable-Baselines3 run),
``train`` (the experts folder: tasks in parallel, summaries, ``experts.json``). The
hyperparameters are the ``ppo`` section of ``demoformer.config``."""
