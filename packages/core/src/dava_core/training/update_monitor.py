"""``UpdateMonitor``: each update's gradient size before clipping, and its learning rate,
logged per epoch.

A loss spike (an epoch's training loss 40-60x its best so far, seen in 200-epoch fits of the
quick recipe at its peak learning rate) is an update that went too far; whether it came
with a large gradient, and how often clipping acts, is what tells a learning-rate problem from
a data one. Logged per epoch, beside ``train/loss``:

* ``train/grad_norm``: the mean over the epoch's updates of the global L2 norm of every
  parameter's gradient, before clipping;
* ``train/grad_norm_max``: the largest of them;
* ``train/clipped``: the fraction of the epoch's updates whose norm exceeded the Trainer's
  ``gradient_clip_val`` (0 when clipping is off);
* ``train/lr``: the learning rate of the optimiser's first parameter group (the schedule's
  value; ``trainer.attention_lr_scale`` multiplies it for the attention's parameters).

Reading the gradients changes nothing: the weights are the same with and without the monitor.
"""

from __future__ import annotations

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback


def global_grad_norm(module: torch.nn.Module) -> float:
    """The L2 norm of every parameter gradient of ``module`` taken as one vector (0: none):
    torch's own total norm, the one ``clip_grad_norm_`` compares with its limit."""
    return float(torch.nn.utils.get_total_norm(
        [p.grad.detach() for p in module.parameters() if p.grad is not None]))


class UpdateMonitor(Callback):
    """Logs ``train/grad_norm``, ``train/grad_norm_max``, ``train/clipped`` and ``train/lr`` per
    epoch."""

    def on_before_optimizer_step(self, trainer: L.Trainer, pl_module: L.LightningModule,
                                 optimizer: torch.optim.Optimizer) -> None:
        # Lightning calls this hook after the backward pass and before it clips the gradients
        norm = global_grad_norm(pl_module)
        clip = trainer.gradient_clip_val
        clipped = float(bool(clip) and norm > float(clip))
        # one value per update: batch_size 1, so the epoch's mean is over updates
        for key, value, reduce in (("train/grad_norm", norm, "mean"),
                                   ("train/grad_norm_max", norm, "max"),
                                   ("train/clipped", clipped, "mean"),
                                   ("train/lr", float(optimizer.param_groups[0]["lr"]), "mean")):
            pl_module.log(key, value, on_step=False, on_epoch=True, reduce_fx=reduce,
                          batch_size=1)
