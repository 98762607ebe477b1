"""Which keys of two configuration mappings differ: the one answer to "does this saved config match?".

Resuming a run, a sweep finding its run dir taken, a table grouping seeds and a second tuning
process joining a study all ask it; each says which keys may differ (``allow``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any


def dotted(data: Any, key: str) -> Any:
    """The value at a dotted key (``"env.n_agents"``), None where a part is missing.

    :param data: a nested mapping
    :param key: the dotted key
    :return: the value or None
    """
    for part in key.split("."):
        data = data.get(part) if isinstance(data, Mapping) else None
    return data


def config_differences(saved: Mapping[str, Any], now: Mapping[str, Any], allow: Iterable[str] = ()) -> list[str]:
    """The dotted keys where two nested mappings differ, leaves compared with ``==``.

    A key missing on one side counts as None there (a file written before the key existed); a
    mapping is recursed into where both sides hold one, so the answer names the leaf
    (``env.n_agents``), not its section.

    :param saved: the mapping on disk (a run dir's ``config.yml``, a study's identity)
    :param now: the mapping asked for
    :param allow: dotted keys (or sections) that may differ: they and everything below them are left out
    :return: the differing dotted keys, sorted
    """
    allowed = tuple(allow)
    out: list[str] = []

    def walk(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str) -> None:
        for key in sorted(set(a) | set(b), key=str):
            full = f"{prefix}{key}"
            if any(full == k or full.startswith(k + ".") for k in allowed):
                continue
            va, vb = a.get(key), b.get(key)
            if isinstance(va, Mapping) and isinstance(vb, Mapping):
                walk(va, vb, full + ".")
            elif va != vb:
                out.append(full)

    walk(saved, now, "")
    return sorted(out)


def show_differences(saved: Mapping[str, Any], now: Mapping[str, Any], keys: list[str],
                     fmt: str = "{key} ({saved!r} there, {now!r} asked)", limit: int = 4) -> str:
    """The first ``limit`` differing keys with both values, for a message: ``env.n_agents (4 there, 6 asked)``.

    :param saved: the mapping on disk
    :param now: the mapping asked for
    :param keys: the keys, as :func:`config_differences` returns them
    :param fmt: one key's text, with the fields ``key``, ``saved`` and ``now``
    :param limit: how many keys to show before ``...``
    :return: the text
    """
    shown = ", ".join(fmt.format(key=k, saved=dotted(saved, k), now=dotted(now, k)) for k in keys[:limit])
    return shown + (" ..." if len(keys) > limit else "")
