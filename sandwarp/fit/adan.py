"""The fit's optimiser: Adan + StepLR whose state lives on the device (``kernels/optim.py``).

Unlike ``torch.optim`` optimisers it holds no per-step host value, so ``step`` can be
captured in a CUDA graph; its state follows topology changes row by row (``remap``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from sandwarp.kernels import optim as K
from sandwarp.warp_bridge import launch_scope, warp_view

STATE_KEYS = ("exp_avg", "exp_avg_diff", "exp_avg_sq", "prev")


@dataclass(frozen=True)
class AdanConfig:
    """Hyper-parameters shared by all parameters (lr per parameter is ``lr × multiplier``).

    Attributes:
        betas: (β1, β2, β3) averaging factors of the gradient, its difference and the squared
            Nesterov gradient (pytorch_optimizer's convention).
        eps: added to the denominator.
        gamma, step_size: StepLR: lr × γ every ``step_size`` iterations.
    """

    betas: tuple[float, float, float] = (0.98, 0.92, 0.99)
    eps: float = 1e-8
    gamma: float = 0.5
    step_size: int = 3000


class Adan:
    """Adan over named leaf tensors, each with its own learning rate.

    Args:
        params: name → leaf tensor (float32, contiguous, on one device).
        lrs: name → learning rate.
        config: shared hyper-parameters and the StepLR schedule.
    """

    def __init__(self, params: dict[str, torch.Tensor], lrs: dict[str, float], config: AdanConfig):
        self.config = config
        self.lrs = dict(lrs)
        device = next(iter(params.values())).device
        self.step_count = torch.zeros(1, dtype=torch.int32, device=device)
        self.state = {name: {k: torch.zeros_like(p) for k in STATE_KEYS} for name, p in params.items()}

    @torch.no_grad()
    def step(self, params: dict[str, torch.Tensor]) -> None:
        """Update every parameter from its ``.grad`` (a missing grad counts as zero)."""
        c = self.config
        device = self.step_count.device
        with launch_scope(device):
            wp.launch(K.advance_step, dim=1, inputs=[warp_view(self.step_count)])
            for name, p in params.items():
                grad = (p.grad if p.grad is not None else torch.zeros_like(p)).contiguous()
                s = self.state[name]
                flat = [warp_view(t.view(-1)) for t in (p, grad, *(s[k] for k in STATE_KEYS))]
                if p.numel():
                    wp.launch(K.adan_update, dim=p.numel(),
                              inputs=[*flat, warp_view(self.step_count), self.lrs[name], c.gamma, c.step_size,
                                      *c.betas, c.eps])

    def lr(self, name: str, iteration: int) -> float:
        """Learning rate of ``name`` at (1-based) step ``iteration``."""
        return self.lrs[name] * self.config.gamma ** ((iteration - 1) // self.config.step_size)

    def remap(self, name: str, rows: np.ndarray) -> None:
        """Row r of ``name``'s new parameter takes the state of row ``rows[r]`` of the old one;
        ``rows[r] = −1`` starts a new row with zero moments (a stroke seeded by topology)."""
        rows = np.asarray(rows, dtype=np.int64)
        index = torch.as_tensor(np.maximum(rows, 0), dtype=torch.long, device=self.step_count.device)
        fresh = torch.as_tensor(rows < 0, device=self.step_count.device)
        self.state[name] = {k: self._fresh_rows(v[index], fresh) for k, v in self.state[name].items()}

    @staticmethod
    def _fresh_rows(state: torch.Tensor, fresh: torch.Tensor) -> torch.Tensor:
        """``state`` with the rows flagged in (R,) bool ``fresh`` zeroed, contiguous."""
        keep = (~fresh).to(state.dtype).view(-1, *([1] * (state.dim() - 1)))
        return (state * keep).contiguous()

    def state_dict(self) -> dict:
        return {"step": int(self.step_count.item()),
                "state": {n: {k: v.cpu() for k, v in s.items()} for n, s in self.state.items()}}

    def load_state_dict(self, saved: dict) -> None:
        device = self.step_count.device
        self.step_count.fill_(int(saved["step"]))
        self.state = {n: {k: v.to(device) for k, v in s.items()} for n, s in saved["state"].items()}
