"""The CBLF safety screen (paper sec. IV-B): its settings (:mod:`~gbsrl_sb3.safety.config`), the
maths (:mod:`~gbsrl_sb3.safety.cblf`, numpy, the reference), the same screen as one compiled loop
(:mod:`~gbsrl_sb3.safety.cblf_jit`), how an env is read (:mod:`~gbsrl_sb3.safety.adapter`) and the
env wrappers (:mod:`~gbsrl_sb3.safety.wrappers`, which need gymnasium and SB3)."""

from gbsrl_sb3.safety.cblf import CBLFConfig, CBLFWiringWarning, candidates, predict_arc, safety_value, screen

__all__ = ["CBLFConfig", "CBLFWiringWarning", "candidates", "predict_arc", "safety_value", "screen"]
