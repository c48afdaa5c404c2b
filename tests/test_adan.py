"""The device-side Adan + StepLR against pytorch_optimizer's Adan and torch's StepLR, per device."""

import numpy as np
import torch
from pytorch_optimizer import Adan as ReferenceAdan

from sandwarp.fit.adan import Adan, AdanConfig


def test_matches_pytorch_optimizer_adan_with_steplr(device):
    torch.manual_seed(0)
    targets = {"a": torch.randn(7, 2), "b": torch.randn(5)}
    start = {k: torch.randn_like(v) for k, v in targets.items()}
    lrs = {"a": 0.05, "b": 0.02}
    config = AdanConfig(step_size=7, gamma=0.5)

    ref = {k: v.clone().requires_grad_() for k, v in start.items()}
    ref_opt = ReferenceAdan([{"params": [ref[k]], "lr": lrs[k]} for k in ref], betas=config.betas, eps=config.eps)
    sched = torch.optim.lr_scheduler.StepLR(ref_opt, step_size=config.step_size, gamma=config.gamma)
    ours = {k: v.clone().to(device).requires_grad_() for k, v in start.items()}
    opt = Adan(ours, lrs, config)
    for _ in range(25):
        for params, tgt_device in ((ref, "cpu"), (ours, device)):
            for p in params.values():
                p.grad = None
            loss = sum(((params[k] - targets[k].to(tgt_device)) ** 4).sum() for k in params)
            loss.backward()
        ref_opt.step()
        sched.step()
        opt.step(ours)
    for k in ref:
        assert torch.allclose(ours[k].detach().cpu(), ref[k].detach(), atol=1e-5), k
    assert abs(opt.lr("a", 25) - sched.get_last_lr()[0]) < 1e-12


def test_remap_moves_state_rows(device):
    p = {"x": torch.arange(8.0, device=device).view(4, 2).requires_grad_()}
    opt = Adan(p, {"x": 0.1}, AdanConfig())
    p["x"].grad = torch.ones_like(p["x"])
    opt.step(p)
    before = {k: v.clone() for k, v in opt.state["x"].items()}
    opt.remap("x", np.array([3, 1, 1]))
    for k, v in before.items():
        assert torch.equal(opt.state["x"][k], v[[3, 1, 1]])
    saved = opt.state_dict()
    other = Adan(p, {"x": 0.1}, AdanConfig())
    other.load_state_dict(saved)
    assert int(other.step_count.item()) == 1 and torch.equal(other.state["x"]["prev"], opt.state["x"]["prev"])
