"""Tiny actor and critic for the self-supervision tests (the real models live elsewhere)."""

from __future__ import annotations

from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator


def _trunk(out: int) -> nn.Module:
    # 41 -> 10 after a 5 x 5 stride-4 conv: a few thousand parameters, fast on 2 cores.
    return nn.Sequential(nn.Conv2d(12, 4, 5, stride=4), nn.ReLU(), nn.Flatten(), nn.Linear(400, out))


def tiny_actor() -> ProbabilisticActor:
    module = TensorDictModule(
        nn.Sequential(_trunk(12), NormalParamExtractor()), in_keys=["observation"], out_keys=["loc", "scale"]
    )
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": 0.0, "high": 1.0},
    )


def tiny_critic() -> ValueOperator:
    return ValueOperator(_trunk(1), in_keys=["observation"])
