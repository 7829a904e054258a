"""One task's PPO run on Stable-Baselines3: the vectorised, normalised environments whose resets
walk a seed stream of variations, the model, the periodic evaluation that keeps the best
checkpoint, and the training state that lets a killed run resume from its last evaluation."""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from demoformer.config import PPOConfig
from demoformer.envs.factory import make_env, reset_to_seed
from demoformer.envs.seeds import expert_selection_seeds, expert_train_seed
from demoformer.experts.ppo.expert_file import EXPERT_FILE, PPOExpert, activation_class
from demoformer.experts.scripted import expert_success_rate
from demoformer.io.runs import RunLogger
from demoformer.io.state import load_state, save_state


class VariationEnv(gym.Wrapper):
    """A task's environment whose every reset is the next variation of its own seed stream
    (environment ``j`` of ``n`` takes seeds ``first + j, first + j + n, ...``)."""

    def __init__(self, task: str, first_seed: int, stride: int, max_episode_steps: int):
        env = make_env(task)
        env.max_path_length = max_episode_steps
        super().__init__(env)
        self.next_seed, self.stride = first_seed, stride

    def reset(self, *, seed=None, options=None):
        obs = reset_to_seed(self.env, self.next_seed)
        self.next_seed += self.stride
        return obs, {}


def make_vec_env(task: str, config: PPOConfig):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    first = expert_train_seed(config.seed)
    makers = [
        (lambda j=j: VariationEnv(task, first + j, config.n_envs, config.max_episode_steps))
        for j in range(config.n_envs)
    ]
    return VecNormalize(
        VecMonitor(DummyVecEnv(makers)),
        norm_obs=config.norm_obs,
        norm_reward=config.norm_reward,
        gamma=config.gamma,
    )


def make_ppo(venv, config: PPOConfig, tensorboard_dir: Path):
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy",
        venv,
        learning_rate=config.learning_rate,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm,
        policy_kwargs=dict(
            net_arch=config.net_arch(),
            activation_fn=activation_class(config.activation),
            log_std_init=config.log_std_init,
        ),
        tensorboard_log=str(tensorboard_dir),
        seed=config.seed,
        device=config.device,
        verbose=0,
    )


def live_expert(model, venv, task: str, config: PPOConfig) -> PPOExpert:
    spec = dict(
        task=task,
        obs_dim=int(venv.observation_space.shape[0]),
        act_dim=int(venv.action_space.shape[0]),
        net_arch=config.net_arch(),
        activation=config.activation,
        timesteps=int(model.num_timesteps),
        seed=config.seed,
    )
    return PPOExpert(model.policy, venv.obs_rms, venv.clip_obs, venv.epsilon, spec)


def _rms_tensors(rms) -> dict:
    return {"mean": torch.as_tensor(rms.mean), "var": torch.as_tensor(rms.var)}


def _load_rms(rms, tensors: dict, count: float) -> None:
    rms.mean = tensors["mean"].numpy().copy()
    rms.var = tensors["var"].numpy().copy()
    rms.count = count


class Trainer:
    """One task's run: the model, its evaluation schedule, checkpoints and logs."""

    def __init__(self, task: str, run_dir: Path, config: PPOConfig, position: int, bar: bool):
        torch.set_num_threads(1)
        self.task, self.run_dir, self.config = task, run_dir, config
        self.venv = make_vec_env(task, config)
        self.model = make_ppo(self.venv, config, run_dir / "tensorboard")
        self.eval_env = make_env(task)
        self.progress = dict(best_success=-1.0, best_timesteps=0, wall_s=0.0)
        offset = 0
        saved = load_state(run_dir)
        if saved:
            info = saved.info
            self.model.policy.load_state_dict(saved.group("policy"))
            saved.restore(optimizer=self.model.policy.optimizer)
            _load_rms(self.venv.obs_rms, saved.group("obs_rms"), info["obs_count"])
            _load_rms(self.venv.ret_rms, saved.group("ret_rms"), info["ret_count"])
            for j, next_seed in enumerate(info["next_seeds"]):
                self.venv.set_attr("next_seed", next_seed, indices=[j])
            self.model.num_timesteps = info["timesteps"]
            self.progress, offset = info["progress"], info["metrics_offset"]
        self.logger = RunLogger(run_dir, offset, purge_step=info["timesteps"] if saved else None)
        self.next_eval = self.model.num_timesteps + config.eval_every
        self.rollout_success: deque[bool] = deque(maxlen=100)
        self.succeeded = np.zeros(config.n_envs, dtype=bool)
        self.stop = bool(saved) and info["stopped_by"] == "success"
        self.started = time.monotonic()
        self.wall_before = self.progress["wall_s"]
        self.bar = tqdm(
            total=config.timesteps,
            initial=self.model.num_timesteps,
            desc=task,
            unit="step",
            position=position,
            disable=not bar,
            leave=True,
            mininterval=2.0,
        )

    def wall_s(self) -> float:
        """Wall time of this task's training so far, over every resumed session."""
        return self.wall_before + time.monotonic() - self.started

    def evaluate(self) -> None:
        """Success on the selection variations; keep the best checkpoint; log it."""
        config, timesteps = self.config, int(self.model.num_timesteps)
        expert = live_expert(self.model, self.venv, self.task, config)
        success, length = expert_success_rate(
            self.eval_env,
            expert,
            expert_selection_seeds(config.eval_episodes),
            config.max_episode_steps,
        )
        if success > self.progress["best_success"]:
            expert.spec["selection_success"] = success
            expert.save(self.run_dir / EXPERT_FILE)
            self.progress.update(best_success=success, best_timesteps=timesteps)
        self.progress["evaluated_at"] = timesteps
        rollout = float(np.mean(self.rollout_success)) if self.rollout_success else 0.0
        self.logger.log(
            dict(
                step=timesteps,
                eval_success_rate=success,
                eval_mean_length=length,
                rollout_success_rate=rollout,
                best_success_rate=self.progress["best_success"],
                wall_s=round(self.wall_s(), 1),
            )
        )
        self.bar.set_postfix(success=f"{success:.0%}", best=f"{self.progress['best_success']:.0%}")
        self.stop = success >= config.stop_at_success

    def save_state(self, stopped_by: str | None) -> None:
        """Save everything a resumed run needs: weights, Adam, normalisers, seed streams."""
        groups = dict(
            policy=self.model.policy.state_dict(),
            obs_rms=_rms_tensors(self.venv.obs_rms),
            ret_rms=_rms_tensors(self.venv.ret_rms),
        )
        self.progress["wall_s"] = round(self.wall_s(), 1)
        info = dict(
            timesteps=int(self.model.num_timesteps),
            obs_count=float(self.venv.obs_rms.count),
            ret_count=float(self.venv.ret_rms.count),
            next_seeds=[int(s) for s in self.venv.get_attr("next_seed")],
            progress=self.progress,
            stopped_by=stopped_by,
            metrics_offset=self.logger.offset,
        )
        save_state(self.run_dir, groups, info, optimizer=self.model.policy.optimizer)

    def learn(self) -> str:
        """Train up to the budget or the success target; returns why training stopped."""
        from stable_baselines3.common.callbacks import BaseCallback

        trainer = self

        class Callback(BaseCallback):
            def _on_rollout_start(self) -> None:
                if self.num_timesteps >= trainer.next_eval:
                    trainer.next_eval += trainer.config.eval_every
                    trainer.evaluate()
                    trainer.save_state("success" if trainer.stop else None)

            def _on_step(self) -> bool:
                for j, (info, done) in enumerate(zip(self.locals["infos"], self.locals["dones"])):
                    trainer.succeeded[j] |= bool(info.get("success", 0.0))
                    if done:
                        trainer.rollout_success.append(bool(trainer.succeeded[j]))
                        trainer.succeeded[j] = False
                trainer.bar.update(trainer.config.n_envs)
                return not trainer.stop

            def _on_rollout_end(self) -> None:
                if trainer.rollout_success:
                    self.logger.record("rollout/success_rate", np.mean(trainer.rollout_success))

        remaining = self.config.timesteps - self.model.num_timesteps
        if remaining > 0 and not self.stop:
            self.model.learn(
                remaining, callback=Callback(), reset_num_timesteps=False, tb_log_name="ppo"
            )
        if not self.stop and self.progress.get("evaluated_at") != self.model.num_timesteps:
            self.evaluate()
        stopped_by = "success" if self.stop else "budget"
        self.save_state(stopped_by)
        self.bar.close()
        self.logger.close()
        return stopped_by
