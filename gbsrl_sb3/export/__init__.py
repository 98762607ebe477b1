"""A trained controller as a file: the deterministic actor as ONNX, its screen beside it.

* :mod:`gbsrl_sb3.export.exporter` (torch, SB3) writes ``controller.onnx`` and
  ``controller.onnx.json`` from a run dir (``gbsrl export RUN -o controller.onnx``);
* :mod:`gbsrl_sb3.export.runtime` (numpy, onnxruntime and the numpy screen; no torch, no SB3)
  loads them and maps observation rows to the executed (v, w);
* :mod:`gbsrl_sb3.export.sidecar` is the format of the ``.json`` file both of them share.

This ``__init__`` imports nothing, so that importing the runtime loads no heavy library.
See ``docs/export.md``.
"""
