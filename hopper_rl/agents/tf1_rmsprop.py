"""TensorFlow 1's ``tf.train.RMSPropOptimizer`` as a ``torch.optim.Optimizer`` (``agent.optimizer=rmsprop_tf1``).

The DQN tutorial whose names Table 2 uses trains with ``tf.train.RMSPropOptimizer(lr)``
(``experiments/screens/tutorial.md``). Its update differs from ``torch.optim.RMSprop`` in three
ways, and only the first two are settable on torch's (``alpha``, ``eps``):

- decay 0.9 and epsilon 1e-10 by default (torch: ``alpha`` 0.99, ``eps`` 1e-8);
- epsilon inside the square root, ``lr g / sqrt(ms + eps)`` (torch: ``lr g / (sqrt(v) + eps)``);
- the mean square ``ms`` starts at **1** (TF1's ``_create_slots``: ``ones_initializer``; torch's
  ``square_avg`` starts at 0). So TF1's first steps are about ``lr g`` where torch's are about
  ``lr sign(g) / sqrt(1 - alpha)`` (3.2 lr at alpha 0.9); they agree once ``ms`` tracks ``g²``.

Why a class of our own: torch has no RMSprop with either of the last two. Momentum, centring and
weight decay (TF1 has the first two, off by default and off in the tutorial) are refused, so a
setting is never silently dropped. It takes the fields of TorchRL's ``optimizer/rmsprop`` node
(``RMSpropConfig``), from which ``conf/agent/torchrl/dqn.yaml`` builds it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch

from hopper_rl.errors import HopperError

__all__ = ["TF1RMSprop"]


class TF1RMSprop(torch.optim.Optimizer):
    """``ms <- alpha ms + (1 - alpha) g²`` (``ms`` starting at 1), ``p <- p - lr g / sqrt(ms + eps)``:
    TF1's ``ApplyRMSProp`` with momentum 0, not centred. Elementwise, so one optimiser over the
    engine's stacked weights is K optimisers. State per parameter: ``square_avg`` (``ms``) and ``step``."""

    def __init__(self, params: Iterable[Any], lr: float = 1e-2, alpha: float = 0.9, eps: float = 1e-10,
                 weight_decay: float = 0.0, momentum: float = 0.0, centered: bool = False, capturable: bool = False,
                 foreach: bool | None = None, maximize: bool = False, differentiable: bool = False) -> None:
        # foreach only chooses torch's kernel layout; this step is one loop either way
        refused = {"weight_decay": weight_decay != 0.0, "momentum": momentum != 0.0, "centered": bool(centered),
                   "capturable": bool(capturable), "maximize": bool(maximize), "differentiable": bool(differentiable)}
        bad = [name for name, flag in refused.items() if flag]
        if bad:
            raise HopperError(f"agent.optimizer=rmsprop_tf1 does not support {', '.join(bad)} "
                              "(agent.torchrl.optimizer.rmsprop_tf1)")
        if not lr > 0 or not 0 <= alpha < 1 or not eps >= 0:
            raise HopperError(f"agent.optimizer=rmsprop_tf1 needs lr > 0, 0 <= alpha < 1, eps >= 0; "
                              f"got {lr}, {alpha}, {eps}")
        super().__init__(params, {"lr": float(lr), "alpha": float(alpha), "eps": float(eps)})

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            lr, alpha, eps = group["lr"], group["alpha"], group["eps"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["step"] = torch.tensor(0.0)
                    state["square_avg"] = torch.ones_like(p)  # TF1's "rms" slot: ones_initializer
                ms = state["square_avg"]
                ms.mul_(alpha).addcmul_(p.grad, p.grad, value=1.0 - alpha)
                p.addcdiv_(p.grad, ms.add(eps).sqrt_(), value=-lr)
                state["step"] += 1
        return loss
