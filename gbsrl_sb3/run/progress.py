"""What a person watching a training run sees: one compact line every so often, and the same
figures in SB3's logger (``progress.csv``, TensorBoard when asked for).

A line looks like::

    ours  410k/2.00M agent-steps (20%)  3.3k/s  return -12.3  success 85%  collision 0%  timeout 15%
    screen 4.1%  2m04s, ~8m16s left

(one line, cut in two here).

Rates are over the last ``window`` world episodes (:class:`~gbsrl_sb3.run.monitor.WorldMonitor`);
``screen`` is the intervention rate of the robots that could still move. The line is printed with
``flush=True``, so it shows in a terminal and in a redirected log (nohup, Slurm) alike.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from gbsrl_sb3.run.monitor import WorldMonitor


def _si(x: float) -> str:
    """``410k``, ``2.00M``, ``512``."""
    for div, unit in ((1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            v = x / div
            return f"{v:.2f}{unit}" if v < 10 else f"{v:.0f}{unit}" if v >= 100 else f"{v:.1f}{unit}"
    return f"{x:.0f}"


def _clock(seconds: float) -> str:
    """``2m04s``, ``1h05m``, ``42s``."""
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


def episode_rates(episodes: list[dict], window: int) -> dict[str, float]:
    """Team return and outcome rates over the last ``window`` world episodes.

    :param episodes: :attr:`WorldMonitor.episodes` records
    :param window: number of episodes
    :return: ``return``, ``success``, ``collision``, ``timeout``, ``intervention`` (nan where
        there is no episode, or no screen)
    """
    last = episodes[-window:]
    if not last:
        return dict.fromkeys(("return", "success", "collision", "timeout", "intervention"), math.nan)
    outcomes = [e["outcome"] for e in last]
    screen = [e["intervention_rate"] for e in last if not math.isnan(e["intervention_rate"])]
    return {
        "return": float(np.mean([e["r"] for e in last])),
        **{k: outcomes.count(k) / len(last) for k in ("success", "collision", "timeout")},
        "intervention": float(np.mean(screen)) if screen else math.nan,
    }


class TrainingLog(BaseCallback):
    """Records success / collision / timeout rates to SB3's logger at every rollout end
    (``rollout/success_rate`` ...) and prints a compact line every ``every_s`` seconds and at the end.

    :param monitor: the run's world monitor
    :param name: the configuration's name, first word of the line
    :param total: the run's budget in agent-steps
    :param every_s: seconds between lines (0: every rollout; None: never print)
    :param window: world episodes in the rolling rates
    :param echo: where lines go
    """

    def __init__(self, monitor: WorldMonitor, name: str, total: int, every_s: float | None = 30.0,
                 window: int = 100, echo: Callable[[str], None] = lambda line: print(line, flush=True)) -> None:
        super().__init__()
        self.monitor, self.name, self.total, self.every_s, self.window, self.echo = (
            monitor, name, total, every_s, window, echo)
        self._t0 = self._last_print = 0.0
        self._steps0 = 0

    def _on_training_start(self) -> None:
        self._t0 = self._last_print = time.time()
        self._steps0 = self.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        rates = episode_rates(self.monitor.episodes, self.window)
        for key in ("success", "collision", "timeout"):
            if not math.isnan(rates[key]):
                self.logger.record(f"rollout/{key}_rate", rates[key])
        if self.every_s is not None and time.time() - self._last_print >= self.every_s:
            self._print(rates)

    def _on_training_end(self) -> None:
        if self.every_s is not None:
            self._print(episode_rates(self.monitor.episodes, self.window))

    def line(self, rates: dict[str, float]) -> str:
        """The log line for the current state (see the module docstring)."""
        elapsed = time.time() - self._t0
        done = self.num_timesteps - self._steps0
        fps = done / elapsed if elapsed > 0 else math.nan
        left = (self.total - self.num_timesteps) / fps if fps and fps > 0 else math.nan
        parts = [self.name, f"{_si(self.num_timesteps)}/{_si(self.total)} agent-steps "
                            f"({self.num_timesteps / self.total:.0%})", f"{_si(fps)}/s" if fps == fps else "-/s"]
        if math.isnan(rates["return"]):
            parts.append("no episode finished yet")
        else:
            parts += [f"return {rates['return']:.1f}", f"success {rates['success']:.0%}",
                      f"collision {rates['collision']:.0%}", f"timeout {rates['timeout']:.0%}"]
            if not math.isnan(rates["intervention"]):
                parts.append(f"screen {rates['intervention']:.1%}")
        tail = _clock(elapsed) + (f", ~{_clock(left)} left" if left == left and left > 0 else "")
        return "  ".join([*parts, tail])

    def _print(self, rates: dict[str, float]) -> None:
        self._last_print = time.time()
        self.echo(self.line(rates))
