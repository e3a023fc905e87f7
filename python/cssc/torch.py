"""The projection layer inside PyTorch: ``Project.apply(V, S, grid, camera, far)``.

A ``torch.autograd.Function`` over :func:`cssc.project` and :func:`cssc.project_backward`
(tensors go through numpy on the CPU, float32). Import it only where torch is installed:

    from cssc.torch import Project
    depth, seg = Project.apply(V, S, grid, camera)   # V (X, Y, Z), S (X, Y, Z, C)
    loss = ((depth - target) ** 2).mean(); loss.backward()
"""

import numpy as _np
import torch as _torch

import cssc as _cssc


class Project(_torch.autograd.Function):
    """Depth (H, W) and class probabilities (H, W, C) of a volume; differentiable in V and S."""

    @staticmethod
    def forward(ctx, V, S, grid, camera, far=6.0):
        v = V.detach().cpu().numpy().astype(_np.float32)
        s = S.detach().cpu().numpy().astype(_np.float32)
        depth, seg = _cssc.project(v, s, grid, camera, far)
        ctx.save_for_backward(V, S)
        ctx.cssc = (v, s, grid, camera, far)
        return (
            _torch.from_numpy(depth).to(device=V.device, dtype=V.dtype),
            _torch.from_numpy(seg).to(device=S.device, dtype=S.dtype),
        )

    @staticmethod
    def backward(ctx, grad_depth, grad_seg):
        v, s, grid, camera, far = ctx.cssc
        V, S = ctx.saved_tensors
        gd = _np.zeros((camera.height, camera.width), _np.float32)
        if grad_depth is not None:
            gd = grad_depth.detach().cpu().numpy().astype(_np.float32)
        gs = None
        if grad_seg is not None:
            gs = grad_seg.detach().cpu().numpy().astype(_np.float32)
        gv, gsv = _cssc.project_backward(v, s, grid, camera, gd, gs, far)
        return (
            _torch.from_numpy(gv).to(device=V.device, dtype=V.dtype),
            _torch.from_numpy(gsv).to(device=S.device, dtype=S.dtype),
            None,
            None,
            None,
        )
