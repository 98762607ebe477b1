"""Tensors derived from a module's weights, computed once per weight update when no gradient is asked.

The attention actor and the GAT layers fold products of weight matrices into one matrix per
forward (``W^K W^loc``, ``a^T W``, ...). During a rollout, SB3 calls the policy every step
without gradients, with the same weights until the next update: :class:`DerivedWeights` keeps
the folded matrices until a weight changes (its storage or its in-place version counter, which
every optimiser step, ``load_state_dict`` and ``copy_`` advance). With gradients, while tracing
or while exporting, it computes them afresh every time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch as th


def capturing_graph() -> bool:
    """Whether torch is tracing, exporting to ONNX or compiling: shapes and values read from the
    data (or kept from an earlier call) would be frozen into the graph."""
    return th.jit.is_tracing() or th.onnx.is_in_onnx_export() or th.compiler.is_compiling()


class DerivedWeights:
    """A cache of ``compute()``, a function of ``params`` only, for calls without gradients."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._value: object = None

    def get(self, params: Sequence[th.Tensor], compute: Callable[[], object]) -> object:
        """``compute()``, from the cache when no gradient is asked and no parameter changed.

        :param params: the tensors ``compute`` reads
        :param compute: builds the derived tensors from ``params``
        :return: what ``compute`` returns
        """
        if th.is_grad_enabled() or capturing_graph():
            return compute()
        key = tuple((p.data_ptr(), p._version, p.dtype, p.device) for p in params)
        if key != self._key:
            self._value, self._key = compute(), key
        return self._value

    def __getstate__(self) -> dict:  # pickled and deep-copied empty: a copy has other weights
        return {"_key": None, "_value": None}

    def __setstate__(self, state: dict) -> None:
        self._key, self._value = None, None


__all__ = ["DerivedWeights", "capturing_graph"]
