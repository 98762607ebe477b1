"""Attention over short rows with the batch innermost ("batch-last"), for CPU.

The graphs here are small: an actor attends over N_max slots, a GAT node over the N robots of its
world (4 in the zoo). A softmax over rows of 4 entries or a batched matmul of 2,048 products of
4 x 4 matrices spends its time in per-row and per-matrix overhead, not in arithmetic: on this
project's CPUs each costs about ten times what the same arithmetic costs as element-wise
operations on long, contiguous rows. With the batch as the innermost dimension, every such
operation runs over rows of B entries instead.

- :func:`permute_contiguous` moves the batch in and out (and keeps the gradient contiguous);
- :func:`aggregate` is the attention's weighted sum ``sum_j omega_ij x_j`` as a few
  multiply-adds over whole ``[..., B]`` planes, with a hand-written backward of the same kind.
"""

from __future__ import annotations

from typing import Any

import torch as th

from gbsrl_sb3.nn.cache import capturing_graph


class _ContiguousPermute(th.autograd.Function):
    """``x.permute(dims).contiguous()`` whose gradient is contiguous too."""

    @staticmethod
    def forward(ctx: Any, x: th.Tensor, dims: tuple[int, ...]) -> th.Tensor:
        ctx.inverse = tuple(sorted(range(len(dims)), key=dims.__getitem__))
        return x.permute(dims).contiguous()

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor, None]:
        return grad.permute(ctx.inverse).contiguous(), None


def permute_contiguous(x: th.Tensor, *dims: int) -> th.Tensor:
    """Permute into a contiguous tensor, with a contiguous gradient in backward.

    A plain ``permute`` would hand strided gradients to the neighbouring batched matmuls, whose
    backward then falls back to one small matmul per sample.

    :param x: tensor
    :param dims: the permutation, as for :meth:`torch.Tensor.permute`
    :return: contiguous ``x.permute(dims)``
    """
    if not (th.is_grad_enabled() and x.requires_grad) or capturing_graph():  # no autograd node (traceable)
        return x.permute(dims).contiguous()
    return _ContiguousPermute.apply(x, dims)


SMALL_BATCH = 128
"""Below this batch size :func:`aggregate` forms the products in one tensor and sums them, or is
one batched matmul: with few rows the loop's per-call cost dominates, and on this project's CPUs
the multiply-adds win from about 128 rows up (``results/speed.md``, "The attention batch-last")."""
SMALL_PRODUCT = 1 << 17
"""Below :data:`SMALL_BATCH` rows, the largest product tensor ``[H, C, N_q, N, B]`` that
:func:`aggregate` forms and sums; larger ones are one batched matmul (``einsum``): the product
and sum is the cheaper for small graphs (the actor's pooling of a rollout step), the matmul for
large ones (one world of 64 robots in the GAT)."""


def _weighted_sum(omega: th.Tensor, x: th.Tensor) -> th.Tensor:
    """``out[h, c, i, b] = sum_j omega[h, i, j, b] x[h, c, j, b]``, one multiply-add per ``j``."""
    out = omega[:, None, :, 0] * x[:, :, None, 0]  # [H, C, N_q, B]
    for j in range(1, x.shape[2]):
        out.addcmul_(omega[:, None, :, j], x[:, :, None, j])
    return out


class _Aggregate(th.autograd.Function):
    """:func:`aggregate` with its backward as multiply-adds over ``[..., B]`` planes too."""

    @staticmethod
    def forward(ctx: Any, omega: th.Tensor, x: th.Tensor) -> th.Tensor:
        ctx.save_for_backward(omega, x)
        return _weighted_sum(omega, x)

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor | None, th.Tensor | None]:
        # plain differentiable ops: with create_graph=True a second derivative runs through them
        omega, x = ctx.saved_tensors
        grad = grad.contiguous()  # [H, C, N_q, B]   (a strided gradient makes every plane below slow)
        g_omega = g_x = None
        if ctx.needs_input_grad[0]:  # d omega[h, i, j, b] = sum_c grad[h, c, i, b] x[h, c, j, b]
            g_omega = grad[:, 0, :, None] * x[:, 0, None]  # [H, N_q, N, B]
            for c in range(1, grad.shape[1]):
                g_omega.addcmul_(grad[:, c, :, None], x[:, c, None])
            g_omega = g_omega.sum_to_size(omega.shape)
        if ctx.needs_input_grad[1]:  # d x[h, c, j, b] = sum_i omega[h, i, j, b] grad[h, c, i, b]
            g_x = _weighted_sum(omega.transpose(1, 2), grad).sum_to_size(x.shape)
        return g_omega, g_x


def aggregate(omega: th.Tensor, x: th.Tensor) -> th.Tensor:
    """The attention's weighted sum with the batch innermost (GAT's ``sum_j omega_ij W h_j`` of
    eq. 11, the actor's ``sum_j a_ij E_ij`` of eq. 10):

    .. math::
        \\text{out}[h, c, i, b] = \\sum_j \\omega[h, i, j, b]\\, x[h, c, j, b]

    ``omega`` and ``x`` broadcast over ``h`` (size 1 in either), as in element-wise operations.

    :param omega: ``[H, N_q, N, B]`` attention weights of query ``i`` on node ``j``
    :param x: ``[H, C, N, B]`` values of node ``j``
    :return: ``[H, C, N_q, B]``
    """
    if x.shape[-1] < SMALL_BATCH:  # few rows: the loop's per-call cost dominates
        h = max(omega.shape[0], x.shape[0])
        if h * x.shape[1] * omega.shape[1] * omega.shape[2] * x.shape[3] <= SMALL_PRODUCT:
            return (omega[:, None] * x[:, :, None]).sum(3)  # [H, C, N_q, B]   via [H, C, N_q, N, B]
        return th.einsum("hijb,hcjb->hcib", omega.expand(h, -1, -1, -1), x.expand(h, -1, -1, -1))
    if th.is_grad_enabled() and (omega.requires_grad or x.requires_grad) and not capturing_graph():
        return _Aggregate.apply(omega, x)
    return _weighted_sum(omega, x)  # autograd of the plain ops, where tracing or exporting


__all__ = ["SMALL_BATCH", "SMALL_PRODUCT", "aggregate", "permute_contiguous"]
