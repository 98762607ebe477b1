"""Connecting to Ray for ``gbsrl sweep``: a local instance, or a cluster whose address is checked
first, so that an address where nothing listens fails in bounded time with one line instead of
Ray's minutes of retries.
"""

from __future__ import annotations

import logging
import os
import socket
import time

CONNECT_TIMEOUT_S = 30.0
"""How long :func:`connect_ray` waits for a cluster's address to accept a connection before it
gives up (a head that is starting answers within it; Ray itself would go on retrying for minutes)."""

# --- the driver side -----------------------------------------------------------------------------
def connect_ray(address: str | None = None, num_cpus: int | None = None, log_to_driver: bool = False) -> bool:
    """Connect to Ray: a new local instance (``address`` None) or a cluster; nothing when Ray is up already.

    :param address: None = start a local Ray on this machine; else a cluster address
        (``ray://head:10001``, ``head:6379`` or ``auto``)
    :param num_cpus: CPUs of the local Ray (default: this machine's cores); not with ``address``
    :param log_to_driver: print the workers' output (training log lines) here
    :return: whether this call started the connection (then the caller shuts it down)
    :raises ConnectionError: when nothing accepts a connection at ``address`` within
        :data:`CONNECT_TIMEOUT_S` seconds
    """
    import ray

    if num_cpus is not None and address is not None:
        raise ValueError("--num-cpus: only for a local Ray; a cluster's CPUs are those its nodes were started with")
    if num_cpus is not None and num_cpus < 1:
        raise ValueError(f"--num-cpus: must be >= 1, got {num_cpus}")
    if ray.is_initialized():
        return False
    quiet = {"log_to_driver": log_to_driver, "logging_level": logging.WARNING}
    if address is None:
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False, **quiet)
    else:
        wait_for_address(address)
        ray.init(address=address, **quiet)
    return True


def _target(address: str) -> tuple[str, int] | None:
    """The host and port Ray connects to for a cluster address (``ray://`` stripped, ``auto`` looked up,
    the local host replaced by this node's address as Ray does); None when there is nothing to wait for."""
    target: str | None = address.removeprefix("ray://").split("/", 1)[0]
    if not address.startswith("ray://"):
        try:
            from ray._private.services import canonicalize_bootstrap_address
        except ImportError:  # another Ray: the address as it is
            pass
        else:
            try:
                target = canonicalize_bootstrap_address(address)
            except Exception:  # a malformed address: ray.init says so
                return None
    host, sep, port = (target or "").rpartition(":")
    return (host.strip("[]"), int(port)) if sep and host and port.isdigit() else None


def wait_for_address(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Wait until a Ray cluster's address accepts a TCP connection, for at most ``timeout`` seconds.

    ``ray.init`` retries an address where nothing listens for many minutes; this gives up with
    one line saying what to check. An address that accepts connections is left to ``ray.init``.

    :param address: the cluster address (``ray://head:10001``, ``head:6379`` or ``auto``)
    :param timeout: seconds
    :raises ConnectionError: naming the address when nothing answers in time
    """
    target = _target(address)
    if target is None:
        return
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection(target, timeout=max(0.5, min(5.0, deadline - time.monotonic()))):
                return
        except socket.gaierror as err:  # an unknown host does not become known by waiting
            last: OSError = err
            break
        except OSError as err:
            last = err
        if time.monotonic() + 1.0 >= deadline:
            break
        time.sleep(1.0)
    hostport = f"{target[0]}:{target[1]}"
    given = f"--address {address}" + ("" if address.removeprefix("ray://") == hostport else f" (Ray connects to {hostport})")
    what = "unknown host" if isinstance(last, socket.gaierror) else f"nothing answered within {timeout:g} s"
    raise ConnectionError(f"{given}: {what} ({last.strerror or last}); check that the Ray head node is up (`ray status` "
                          "on it) and the address: HOST:6379 for its GCS, ray://HOST:10001 for Ray Client, auto on a "
                          "node of the cluster")
