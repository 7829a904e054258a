"""The sections of the pipeline's stages: collection, pre-training (with its Reptile and
validation parts), fine-tuning (adaptation) and evaluation."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from demoformer.config.base import (
    DemoSelect,
    EarlyStop,
    ExpertKind,
    Method,
    Precision,
    Section,
    Start,
    ValidationCriterion,
    ranged,
)
from demoformer.errors import UserError


@dataclass
class RuntimeConfig(Section):
    """Where and how the torch stages run (pre-training, fine-tuning, evaluation)."""

    device: str = "cpu"
    """cpu, cuda or auto (CUDA when available)."""
    threads: int = ranged(0, 0)
    """Torch threads of a stage run from the command line (0: torch's default)."""


@dataclass
class FinetuneSpec(Section):
    """How a policy is fine-tuned on the pairs of a few demonstrations: test-time adaptation
    (the ``adapt`` section) and the validation fine-tuning of early stopping share it."""

    method: str = "adam"
    """Fine-tuning method, by its registered name (``training.methods``): adam."""
    steps: int = ranged(100, 0)
    """Optimizer steps (0: no fine-tuning, the "without fine-tuning" baseline)."""
    lr: float = ranged(1e-3, 0, None, "open")
    """Learning rate (greater than 0)."""
    batch_size: int = ranged(16, 1)
    """Pairs per step (all pairs of K demonstrations: K (K - 1), or 1 when K = 1)."""
    grad_clip: float = ranged(1.0, 0)
    """Maximum global gradient norm (0: no clipping)."""
    obs_noise: float = ranged(0.0, 0)
    """Std of Gaussian noise added to the normalised observations of the imitated episode and of
    the conditioning demonstration during training steps (0: off); never applied at evaluation."""
    translate: float = ranged(0.0, 0)
    """Half-width in metres (at least 0; 0: off) of a random translation, uniform per axis and
    drawn per pair in training steps, added to every present position slot (hand, objects, goal,
    both frames) of the imitated episode and of its conditioning demonstration alike, so that the
    differences of positions and the actions stay as they were; never applied at evaluation."""
    demo_dropout: float = ranged(0.0, 0.0, 1.0, "open-high")
    """Probability, in [0, 1) (0: off), that each step the policy reads of the conditioning
    demonstration is masked out of attention in a training step, at least one step kept (temporal
    dropout, as in one-shot imitation); never applied at evaluation."""
    condition: Literal["one", "others"] = "one"
    """What a fine-tuning pair is conditioned on: one: another of the K demonstrations (all
    K (K - 1) ordered pairs); others: the other K - 1 demonstrations end to end, sub-sampled to
    the policy's token budget (K pairs); evaluate such a policy with eval.demo_select concat."""


@dataclass
class CollectConfig(Section):
    """Collection of expert demonstrations (``demoformer collect``)."""

    num_demos: int = ranged(30, 1)
    """Successful demonstrations per task (the reproduction collects at least max K)."""
    seed: int = ranged(0, 0, 999)
    """Collection seed (0-999): demonstration i is the variation of seed * 1,000,000 + i."""
    workers: int = ranged(0, 0)
    """Processes (0: the CPU count)."""
    expert: ExpertKind = "scripted"
    """scripted: Meta-World's policies; ppo: experts from demoformer expert train."""
    experts: str = ""
    """Experts folder, for expert ppo."""
    min_expert_success: float = ranged(0.5, 0.0, 1.0)
    """Skip tasks whose PPO expert succeeds on fewer of its report variations (a rate in
    [0, 1])."""
    action_noise: float = ranged(0.0, 0)
    """Std of Gaussian noise added to the executed expert action (DART); the recorded action is
    the expert's own clean action for the state it saw; 0: clean demonstrations."""


@dataclass
class ReptileConfig(Section):
    """Reptile (Algorithm 1): k inner Adam steps per task; theta <- theta + beta (W - theta)."""

    inner_steps: int = ranged(5, 1)
    """Inner Adam steps per task visit, k."""
    inner_lr: float = ranged(1e-3, 0, None, "open")
    """Inner Adam learning rate (greater than 0)."""
    inner_batch_size: int = ranged(16, 1)
    """Pairs per inner batch."""
    meta_lr: float = ranged(1.0, 0, None, "open-low")
    """Meta learning rate beta at the start (greater than 0; 1: theta moves to W)."""
    meta_lr_final: float = ranged(0.5, 0)
    """Beta at the end of pre-training, annealed linearly from meta_lr."""
    meta_batch: int = ranged(1, 1)
    """Tasks whose W - theta are averaged per meta-update (1: the paper's serial form)."""
    keep_inner_optimizer: bool = False
    """Carry the inner optimiser's state (Adam's moments) from one task to the next (default:
    fresh per task)."""
    inner_optimizer: Literal["adam", "adam-beta1-0", "sgd"] = "adam"
    """The inner loop's optimiser: adam; adam-beta1-0 (no momentum, so a fresh optimiser does
    not start with sign-like steps of size inner_lr); sgd (plain gradient steps of inner_lr)."""


@dataclass
class ValidationConfig(Section):
    """Early stopping: each validation task is fine-tuned as at test time (the ``adapt`` spec:
    method, learning rate, batch size, clipping; no augmentation) for ``steps`` steps, then
    measured; its episodes run as evaluation's do (the ``eval`` section's step limit and choice
    of conditioning demonstration)."""

    demos: int = ranged(5, 1)
    """Demonstrations each validation task is fine-tuned on."""
    heldout: int = ranged(5, 1)
    """Held-out demonstrations each validation task is measured on (L_bc)."""
    steps: int = ranged(30, 0)
    """Fine-tuning steps per validation task: the one way validation's fine-tuning differs from
    test time's (``adapt.steps``), so that validating stays a small share of pre-training."""
    criterion: ValidationCriterion = "loss"
    """loss: the summed held-out L_bc selects; success: the mean closed-loop success of the
    fine-tuned copies in simulation (ties broken by the L_bc), conditioned on their --val-demos
    as evaluation does."""
    episodes: int = ranged(20, 1)
    """Simulated episodes per validation task when criterion is success."""
    split: Literal["first", "lowest"] = "first"
    """first: fine-tune on the first --val-demos demonstrations, hold out the next --val-heldout;
    lowest: fine-tune on the --val-demos lowest along the task's most varying goal coordinate
    (the object's where the goal is fixed), hold out, and roll out, only variations above all of
    them, so that validation measures extrapolation."""


@dataclass
class PretrainConfig(Section):
    """Pre-training (``demoformer train``): Reptile, multi-task or single-task behaviour cloning."""

    method: Method = "reptile"
    """reptile | multitask (all tasks mixed in each batch) | single (only the --tasks given)."""
    setting: str = "within-push"
    """Transfer setting: its train tasks are trained on, its validation tasks early-stop."""
    tasks: str = ""
    """Task spec replacing the setting's train list (required for --method single)."""
    data: str = "data"
    """Dataset folder (made by demoformer collect)."""
    train_data: str = ""
    """Dataset folder of the training tasks' demonstrations, e.g. noise-injected ones (empty:
    --data); validation tasks always come from --data, clean, as a user's demonstrations are."""
    out: str = "runs/pretrain"
    """Run folder to write."""
    steps: int = ranged(2000, 1)
    """Optimizer steps in all (Reptile: inner Adam steps summed over tasks)."""
    batch_size: int = ranged(16, 1)
    """Pairs per batch (multitask, single; also the validation fine-tuning)."""
    lr: float = ranged(1e-3, 0, None, "open")
    """Adam learning rate (multitask, single; greater than 0)."""
    grad_clip: float = ranged(1.0, 0)
    """Maximum global gradient norm (0: no clipping)."""
    seed: int = ranged(0, 0)
    """Seed of initialisation and of pair sampling."""
    demos_per_task: int = ranged(0, 0)
    """Use the first N demonstrations of each training task (0: all)."""
    eval_every: int = ranged(500, 1)
    """Validate (and checkpoint) every N optimizer steps (Reptile: at the next meta-epoch end)."""
    patience: int = ranged(3, 0)
    """Stop after N validations without improvement (0: never stop early)."""
    resume: bool = False
    """Continue a run killed midway (same result as an uninterrupted run on the CPU)."""
    precision: Precision = "fp32"
    """fp32, or bf16: autocast the training forward pass to bfloat16 (rounding differs from
    fp32)."""
    compile: bool = False
    """Run the training forward pass through torch.compile (eager again, with a warning, where
    compilation fails)."""
    length_buckets: int = ranged(1, 1)
    """Decode each batch's episodes as N micro-batches of similar lengths (the same pairs and
    loss, less padding, rounding differs; 1: off, the batch padded to its longest episode)."""
    obs_noise: float = ranged(0.0, 0)
    """Std of Gaussian noise added to the normalised observations of the imitated episode and of
    the conditioning demonstration during training steps (0: off); never applied at evaluation,
    nor in the validation fine-tuning of early stopping."""
    translate: float = ranged(0.0, 0)
    """Half-width in metres (at least 0; 0: off) of a random translation, uniform per axis and
    drawn per pair in training steps, added to every present position slot (hand, objects, goal,
    both frames) of the imitated episode and of its conditioning demonstration alike, so that the
    differences of positions and the actions stay as they were; never applied at evaluation,
    nor in the validation fine-tuning of early stopping."""
    demo_dropout: float = ranged(0.0, 0.0, 1.0, "open-high")
    """Probability, in [0, 1) (0: off), that each step the policy reads of the conditioning
    demonstration is masked out of attention in a training step, at least one step kept (temporal
    dropout, as in one-shot imitation); never applied at evaluation, nor in the validation
    fine-tuning of early stopping."""
    reptile: ReptileConfig = field(default_factory=ReptileConfig)
    """Reptile's inner loop and meta-update."""
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    """Early stopping on the setting's validation tasks."""

    def check(self) -> None:
        if self.method == "single" and not self.tasks:
            raise UserError("--method single needs --tasks")


@dataclass
class AdaptConfig(FinetuneSpec):
    """Fine-tuning (``demoformer finetune``): the fine-tuning spec on all pairs of K
    demonstrations of a task."""

    task: str = ""
    """The task to adapt to."""
    num_demos: int = ranged(5, 1)
    """K: fine-tune on the first K demonstrations of the task."""
    data: str = "data"
    """Dataset folder holding the task's demonstrations."""
    out: str = "runs/finetune"
    """Run folder to write."""
    run: str = ""
    """Pre-trained run folder (for --init random: only its architecture is used, and optional)."""
    init: Start = "pretrained"
    """pretrained: start from the run's weights; random: Xavier-uniform (the random baseline)."""
    seed: int = ranged(0, 0)
    """Seed of the random initialisation and of the batch order."""
    early_stop: EarlyStop = "none"
    """none: fine-tune for --steps; loo: hold each of (the first 5 of) the K demonstrations out
    in turn, fine-tune on the others, then on all K for the step count (0, N, 2N, ... or --steps,
    N = --eval-every) of lowest mean held-out L_bc (K = 1: --steps)."""
    eval_every: int = ranged(10, 1)
    """Measure the held-out L_bc every N steps (--early-stop loo)."""


@dataclass
class EvalConfig(Section):
    """Evaluation (``demoformer evaluate``): N simulated episodes, success rate and return."""

    episodes: int = ranged(20, 1)
    """Episodes, each on its own variation."""
    seed: int = ranged(0, 0)
    """Evaluation seed: episode i is the variation of 1e9 + seed * 1e6 + i."""
    workers: int = ranged(1, 1)
    """Processes."""
    batch_size: int = ranged(20, 1)
    """Episodes run as one batch (fixed by episode index: results never depend on workers)."""
    video: int = ranged(0, 0)
    """Render the first V episodes beside their demonstrations."""
    video_format: Literal["mp4", "gif"] = "mp4"
    """mp4: every frame, H.264; gif: a small looping GIF of every video_stride-th frame."""
    video_size: int = ranged(128, 1)
    """Video frames are SIZE x SIZE pixels per view (software rendering costs grow with it)."""
    video_stride: int = ranged(1, 1)
    """Keep every N-th frame (GIF only)."""
    demo_select: DemoSelect = "seed"
    """seed: one of the K demonstrations per episode (drawn by its seed); all: average the
    actions over K; nearest: the demonstration whose first observation is closest to the
    episode's (Euclidean, raw observation); concat: all K end to end, sub-sampled to the
    policy's token budget (for a policy fine-tuned with adapt.condition others)."""
    max_steps: int = ranged(250, 1, 500)
    """Step limit per episode, in [1, 500] (Meta-World's own is 500)."""
    full_return: bool = False
    """Run episodes to the step limit, not to their first success."""
    allow_task_mismatch: bool = False
    """Evaluate on another task than the run's (transfer studies)."""

    def rollout_options(self) -> dict[str, Any]:
        """The fields that say how an episode runs (``evaluation.rollout.rollout_spec``):
        pre-training's validation rolls out by them too, and its run records them."""
        names = ("demo_select", "max_steps", "full_return", "seed")
        return {name: getattr(self, name) for name in names}
