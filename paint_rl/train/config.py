"""Typed configuration schemas, registered in Hydra's ``ConfigStore``.

Each config group (``env``, ``model``, ``algo``, ``collector``, ``logger``) has a dataclass schema;
the YAML files in ``paint_rl/conf/`` name their schema first in their defaults list, so an override of a key
that the schema lacks (``algo.lrr=1``) or of the wrong type fails before the run starts.

A new training scheme adds its own schema (usually a subclass of :class:`PPOConfig`) under the
``algo`` group with :func:`register_configs`-style ``cs.store(group="algo", ...)`` calls and sets
``name`` to the scheme that :func:`paint_rl.train.run.run` dispatches on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

#: The Hydra configs, shipped inside the package (``paint_rl/conf``).
CONFIG_DIR = Path(__file__).resolve().parents[1] / "conf"

__all__ = [
    "CollectorConfig",
    "EnvConfig",
    "EvalConfig",
    "LoggerConfig",
    "ModelConfig",
    "PPOConfig",
    "SSLConfig",
    "SearchConfig",
    "TrainConfig",
    "register_configs",
]


@dataclass
class EnvConfig:
    """The training env (:func:`paint_rl.envs.painting_env.make_env` arguments)."""

    name: str = "paint"  #: env family (the painting env)
    num_envs: int = 1  #: canvases painted in parallel, the env's batch size (env/paint.yaml: 128)
    layout: str = "stacked"  #: observation layout: "stacked" (12 x 41 x 41) or "tiled" (3 x 82 x 82)
    obs_size: int = 41  #: side of each observation view
    canvas_size: int = 41  #: training patch side in pixels
    max_move: float | None = None  #: largest brush move in pixels (None: half the canvas)
    width_range: tuple[float, float] = (1.0, 12.0)  #: stroke diameters in pixels
    alpha: float = 1.0  #: stroke opacity
    max_steps: int = 50  #: strokes per training episode
    t_min: int = 5  #: strokes before the critic condition applies
    critic_condition: bool = False  #: end episodes on a negative reward after t_min (env/paint.yaml: on)
    start: str = "blank"  #: start canvas: "blank" or "image"
    references: str = "builtin"  #: "builtin" (training split) or an image folder/file
    n_patches: int = 4096  #: patches cut from the references
    augment: bool = False  #: random flips, quarter turns and channel orders of the sampled patches
    brush: str = "round"  #: brush name (paint_rl.render.brushes)
    compile: bool = False  #: run the env's step and observation through torch.compile (docs/performance.md)


@dataclass
class ModelConfig:
    """Actor and critic networks (:mod:`paint_rl.learn.models`)."""

    name: str = "cnn"  #: actor family: "cnn" (the paper's Gaussian) or "spatial" (a mixture over cells)
    channels: int = 64  #: channels of the three convolutions
    hidden: int = 512  #: units of the fully connected layer
    shared_trunk: bool = False  #: one trunk for actor and critic
    fine_channels: int = 0  #: channels of the trunk's branch from its first 9 x 9 map (0: the paper's)
    min_scale: float = 1e-3  #: lower bound of the action distribution's scale
    prior: bool = False  #: spatial only: the mixture built around a Gaussian head (paint_rl.learn.spatial)
    mix_kernel: int = 3  #: spatial only: kernel side of the cells' mixing convolution (odd, 1: alone)
    mix_channels: int = 0  #: spatial only: channels of that convolution (0: the trunk's channels)
    pick: int = 0  #: spatial only: channels of a selection head for the deterministic cell (0: none)


@dataclass
class PPOConfig:
    """The PPO phase (TorchRL ClipPPOLoss + GAE) and the run's budget."""

    name: str = "ppo"  #: training scheme that run() dispatches on
    total_frames: int = 2_000_000  #: env frames of the whole run
    max_minutes: float | None = None  #: wall-clock budget of the run in minutes (None: no limit)
    lr: float = 3e-4  #: Adam learning rate at the start
    lr_end_factor: float = 0.0  #: learning rate at the end of the budget, as a fraction of lr
    anneal_lr: bool = True  #: anneal the learning rate linearly over the frame budget
    gamma: float = 0.99  #: discount
    lmbda: float = 0.95  #: GAE lambda
    epochs: int = 3  #: passes over each collected batch
    minibatch_size: int = 512  #: samples per gradient step
    clip_epsilon: float = 0.2  #: PPO ratio clip
    entropy_coeff: float = 1e-3  #: entropy bonus weight
    critic_coeff: float = 0.5  #: value loss weight
    loss_critic_type: str = "smooth_l1"  #: "l2", "l1" or "smooth_l1"
    normalize_advantage: bool = True  #: normalise advantages per minibatch
    max_grad_norm: float = 0.5  #: gradient clipping norm
    reward_scale: float = 1.0  #: rewards are multiplied by this before GAE


@dataclass
class SSLConfig(PPOConfig):
    """The self-supervised schemes (``ssl``, ``ppo_ssl``, ``bc``): PPO's options plus the SSL rounds."""

    name: str = "ppo_ssl"  #: "ssl" (SSL only), "ppo_ssl" (combined) or "bc" (expert pairs)
    rounds: int = 4  #: ppo_ssl: rounds of (roll out, relabel, clone + value, PPO); ssl: random rollout rounds
    eval_every_rounds: int = 1  #: ssl: evaluate after every this many rounds (and after the last)
    first_policy: str = "random"  #: who paints round 0's rollouts: "random" or "actor"
    ssl_episodes: int = 1024  #: episodes rolled out and relabelled per round
    ssl_num_envs: int = 256  #: canvases of the rollout env
    ssl_max_steps: int = 50  #: strokes per rollout episode
    ssl_critic_condition: bool = True  #: end rollout episodes on a negative reward after t_min
    ssl_epochs: int = 10  #: passes of behaviour cloning + value regression over a round's samples
    ssl_batch_size: int = 256  #: samples per cloning update
    ssl_lr: float = 1e-3  #: Adam learning rate of the cloning phase
    bc_kind: str = "nll"  #: cloning loss: "nll" (log-likelihood) or "mse" (paper Eq. 5)
    value_coef: float = 1.0  #: weight of the value regression on the relabelled returns
    pairs: str | None = None  #: bc: the file of (observation, action) pairs
    select_best: bool = False  #: ssl: end on the round with the best validation score (training images)
    val_n: int = 200  #: validation patches per start kind, cut from the training images (not the benchmarks)
    val_seed: int = 4321  #: seed of the validation patches
    round_minutes: bool = True  #: ppo_ssl: slice the wall-clock budget evenly over the rounds too


@dataclass
class SearchConfig(SSLConfig):
    """Search-improved cloning (``algo=search``, :mod:`paint_rl.learn.search_bc`): the SSL options (for
    optional SSL rounds first) plus the search, and PPO frames after it."""

    name: str = "search"  #: training scheme
    init: str | None = None  #: start from this checkpoint's actor and critic (None: fresh networks)
    ssl_first: int = 0  #: SSL rounds (random rollouts, relabel, clone) before the search phase
    search_proposals: int = 16  #: strokes the policy proposes per state (its mean included)
    search_uniform: int = 16  #: uniform random strokes added per state
    search_explore: float = 0.5  #: share of the steps that execute the searched stroke (the rest: the mean)
    search_colors: str = "both"  #: candidate colours scored: "own", "optimal" or "both"
    search_temperature: float = 1.0  #: multiplies the policy's scale for its sampled proposals
    #: how the proposals' samples are drawn: "iid" or "orthogonal" (antithetic pairs along
    #: orthonormal directions, paint_rl.learn.search_bc.standard_noise)
    search_sampling: str = "iid"
    #: clone, among the candidates within this fraction of the best score, the one nearest the
    #: policy's mean stroke (0: the best)
    search_near: float = 0.0
    search_value_weight: float = 0.0  #: score = reward + w * gamma * V(next) (0: the one-step gain only)
    search_buffer: int = 8192  #: states kept in the FIFO replay buffer
    search_updates: int = 16  #: Adam steps per collector iteration
    search_batch_size: int = 256  #: samples per update
    search_lr: float = 3e-4  #: Adam learning rate of the search phase
    #: anneal the search's learning rate linearly to this value over the phase (by its frames, or
    #: by the wall-clock budget where that ends first); None: constant
    search_lr_end: float | None = None
    #: gain ascent (paint_rl.learn.gain): weight of the deterministic stroke's exact one-step reward,
    #: maximised by gradient through the round brush's anti-aliased rim (0: off)
    search_gain_weight: float = 0.0
    search_gain_hinge: float = 0.0  #: gain ascent: extra weight of the strokes that raise the loss
    search_gain_margin: float = 0.0  #: gain ascent: reward under which the hinge applies (0: losing strokes)
    #: gain ascent: what a stroke's gain is divided by, "initial" (the benchmarks' reward), "current"
    #: (the canvas's loss before it) or "search" (the searched stroke's gain); paint_rl.learn.gain
    search_gain_scale: str = "initial"
    search_bc_weight: float = 1.0  #: weight of cloning the searched stroke (0: gain ascent alone)
    #: spatial mixture with gain ascent: weight of the cross-entropy that moves the most likely cell
    #: (the deterministic action's) to the cell whose own mean stroke gains most (0: off; measured
    #: at 1, 3 and 10 without a K = 1 gain, docs/search.md)
    search_cell_weight: float = 0.0
    search_cell_temperature: float = 0.0
    ppo_after: int = 0  #: PPO frames after the search phase (0: none)


@dataclass
class CollectorConfig:
    """The TorchRL collector (see ``docs/scaling.md``)."""

    name: str = "single"  #: "single" (in this process; "sync" is an alias), "multiprocess" or "ray"
    frames_per_batch: int = 2048  #: frames per iteration over all workers (a multiple of workers x num_envs)
    num_workers: int = 1  #: worker processes / Ray actors, each with its own env of env.num_envs canvases
    address: str | None = None  #: ray: cluster address ("auto", "ray://host:10001"); None: start a local Ray
    num_cpus: int | None = None  #: ray: CPUs of a local Ray instance (None: all of the machine's)
    cpus_per_worker: float = 1.0  #: ray: CPUs reserved for each worker actor
    gpus_per_worker: float = 0.0  #: ray: GPUs reserved for each worker actor (fractions allowed)


@dataclass
class LoggerConfig:
    """Metric logging (TorchRL loggers)."""

    name: str = "csv"  #: "csv", "tensorboard", "wandb" or "none"
    project: str = "paint_rl"  #: W&B project
    progress_bar: bool = True  #: show a tqdm bar with frames, frames/s and the latest evaluation


@dataclass
class EvalConfig:
    """Evaluation on the paper's two benchmarks during training (paint_rl.envs.benchmarks)."""

    every: int = 10  #: evaluate every this many iterations (0: only at the end)
    n: int = 200  #: patches per benchmark
    seed: int = 1234  #: seed of the benchmark sets
    images: str | None = None  #: image folder/file to cut the sets from (None: the held-out built-ins)
    max_steps: int = 50  #: strokes per benchmark episode
    t_min: int = 5  #: critic condition threshold
    report_steps: tuple[int, ...] = (10, 20, 50)  #: also report the score after these many strokes
    at_start: bool = True  #: evaluate the untrained policy too


@dataclass
class TrainConfig:
    """The root config of ``train.py``."""

    env: Any = MISSING
    model: Any = MISSING
    algo: Any = MISSING
    collector: Any = MISSING
    logger: Any = MISSING
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0  #: seed of torch, the env and the collector
    device: str = "cpu"  #: torch device
    threads: int | None = 1  #: torch intra-op threads (None: torch's default)
    out_dir: str = "."  #: run folder (Hydra sets it to the run dir)
    checkpoint_every: int = 10  #: write a checkpoint every this many iterations (and at the end)
    resume: str | None = None  #: a checkpoint file or run folder to continue


def register_configs() -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent)."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(group="env", name="env_schema", node=EnvConfig)
    cs.store(group="model", name="model_schema", node=ModelConfig)
    cs.store(group="algo", name="ppo_schema", node=PPOConfig)
    cs.store(group="algo", name="ssl_schema", node=SSLConfig)
    cs.store(group="algo", name="search_schema", node=SearchConfig)
    cs.store(group="collector", name="collector_schema", node=CollectorConfig)
    cs.store(group="logger", name="logger_schema", node=LoggerConfig)
