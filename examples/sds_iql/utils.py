"""The builders of ``sds_iql.py``: the task's data, the SDS replay buffer, the networks and the loss."""

from __future__ import annotations

import math

from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import LazyTensorStorage
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import IQLLoss, SoftUpdate

from torchrl_sds import CanonicalAction, ContextEncoder, SDSLoss, SDSReplayBuffer, SDSTransform
from torchrl_sds.suite import load_task


def make_task(cfg):
    """The task, its unlabeled play transitions (a local Minari dataset, recorded if missing) and
    its positive context-goal examples."""
    return load_task(
        cfg.env.task, cfg.env.maze, data_size=cfg.env.data_size, data_root=cfg.env.data_root, seed=cfg.env.seed
    )


def make_replay_buffer(cfg, task):
    """The play data in a buffer whose samples are SDS batches: a critic batch of ``batch_size``
    rows, goal examples taking ``a+`` among them, followed by an actor batch of relabelled rows."""
    sds = SDSTransform(
        task.goal_data,
        action_spec=task.action_spec,
        fictitious_ratio=cfg.sds.fictitious_ratio,
        reward_scheme=cfg.sds.reward_scheme,
        separate_actor_batch=True,
    )
    storage = LazyTensorStorage(task.transitions.numel())
    buffer = SDSReplayBuffer(sds, storage=storage, batch_size=2 * cfg.optim.batch_size)
    buffer.extend(task.transitions)
    return buffer, sds


def make_model(cfg, task, action_space):
    """IQL's actor, Q and V networks, each reading the observation and the encoded context.

    The actor acts in the augmented action space (the real action and the ``a+`` channel);
    the Q network reads actions as the env does (:class:`~torchrl_sds.CanonicalAction`)."""
    context = TensorDictModule(ContextEncoder(task.context_spec), in_keys=["context"], out_keys=["context_features"])
    state_keys = ["observation", "context_features"]
    state_dim = task.play["observation"].shape[-1] + context.module.out_features
    action_spec = action_space.spec
    action_dim = action_spec.shape[-1]

    def mlp(in_features, out_features):
        return MLP(
            in_features=in_features,
            out_features=out_features,
            num_cells=[cfg.network.hidden] * cfg.network.depth,
            activation_class=nn.ReLU,
        )

    # the IQL authors' Gaussian, one learned scale for all states: on the play data's bang-bang actions
    # a TanhNormal's deterministic action goes to a corner of the box (docs/findings.md)
    scale = AddStateIndependentNormalScale(action_dim, scale_lb=math.exp(-5.0))
    actor = ProbabilisticActor(
        TensorDictSequential(
            context,
            TensorDictModule(mlp(state_dim, action_dim), in_keys=state_keys, out_keys=["params"]),
            TensorDictModule(scale, in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=IndependentNormal,
        safe=True,  # the deterministic action, the mean, clamped into the box
    )
    critic = ValueOperator(
        mlp(state_dim + action_dim, 1), in_keys=[*state_keys, "canonical_action"], out_keys=["state_action_value"]
    )
    qvalue = TensorDictSequential(context, CanonicalAction(action_space), critic)
    value = TensorDictSequential(context, ValueOperator(mlp(state_dim, 1), in_keys=state_keys))
    return actor, qvalue, value


def make_loss(cfg, actor, qvalue, value):
    """TorchRL's stock IQL loss, wrapped by :class:`~torchrl_sds.SDSLoss` (the actor's terms on the
    actor batch, the critics' on the critic batch), and its target-network updater."""
    loss = IQLLoss(actor, qvalue, value, expectile=cfg.loss.expectile, temperature=cfg.loss.temperature)
    loss.make_value_estimator(gamma=cfg.loss.gamma)
    return SDSLoss(loss), SoftUpdate(loss, tau=cfg.loss.tau)
