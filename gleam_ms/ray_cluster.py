"""Ray for the parallel commands (``--workers N``): a loopback-only local instance, or joining a cluster.

Ray is the optional extra ``pip install 'gleam-ms[ray]'``; nothing here imports it before it is asked for.

A plain ``ray.init()`` on Linux binds its GCS, raylet and workers to the machine's network address and listens
on all interfaces (even ``_node_ip_address="127.0.0.1"`` is replaced by that address). With
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` in the environment *before ray is imported*, Ray takes the node address
as 127.0.0.1 and every process stays on loopback. :func:`connect` sets it (and turns usage stats off) for a local
instance, starts Ray without its dashboard, and checks the node address it got.
"""

from __future__ import annotations

import importlib.util
import ipaddress
import os
from types import ModuleType
from typing import Optional

INSTALL_HINT = "--workers > 1 and --ray-address run on Ray, which is not installed: pip install 'gleam-ms[ray]'"
"""The one line printed when Ray is asked for and missing."""

LOCAL_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
"""Environment of a local instance: node address 127.0.0.1, no usage statistics sent."""


class RayNotInstalled(ImportError):
    """Ray was asked for (``workers > 1`` or a cluster address) but the ``ray`` extra is not installed."""

    def __init__(self) -> None:
        super().__init__(INSTALL_HINT)


def ray_installed() -> bool:
    return importlib.util.find_spec("ray") is not None


def is_loopback(address: str) -> bool:
    """Whether an IP address (IPv4, IPv6 or IPv4-mapped IPv6) is a loopback address."""
    ip = ipaddress.ip_address(address.split("%", 1)[0])
    mapped = getattr(ip, "ipv4_mapped", None)
    return (mapped or ip).is_loopback


CONNECT_TIMEOUT_S = 10.0
"""How long a ``HOST:PORT`` cluster address may take to accept a connection before it counts as unreachable."""


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """ValueError (one line) when a ``HOST:PORT`` address does not accept a TCP connection within ``timeout_s``
    (Ray itself retries such an address for minutes); other forms ("auto", "ray://...") are left to Ray."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "//" in address:
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as err:
        raise ValueError(f"cannot reach the Ray cluster at --ray-address {address} within {timeout_s:.0f} s "
                         f"({err.strerror or err}): check the address, or leave --ray-address out for a local "
                         "instance") from None


def resolve_cluster_address(address: str) -> str:
    """The cluster ``--ray-address`` names: itself, or for ``"auto"`` ``$RAY_ADDRESS`` or the cluster that
    ``ray start`` last started on this machine (Ray's ``<tmp>/ray/ray_current_cluster``).

    Ray's own "auto" falls back to any Ray process it finds running here, which may be another evaluation's private
    local instance, and then waits minutes for it; an "auto" with no cluster started is refused in one line instead.
    """
    if address != "auto":
        return address
    if os.environ.get("RAY_ADDRESS"):
        return os.environ["RAY_ADDRESS"]
    import tempfile
    from pathlib import Path

    current = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
    found = current.read_text().strip() if current.is_file() else ""
    if not found:
        raise ValueError("--ray-address auto found no cluster: no RAY_ADDRESS and no cluster started here with "
                         "'ray start --head'; start one, name its HOST:PORT, or leave --ray-address out for a local "
                         "instance")
    return found


def connect(address: Optional[str], num_cpus: int) -> tuple[ModuleType, bool]:
    """Ray, ready to take actors: joined to the cluster at ``address``, or a local loopback-only instance.

    An instance this process already started (``ray.is_initialized()``) is used as it is.

    Args:
        address: a cluster address for ``ray.init(address=...)`` ("auto", "HOST:PORT", "ray://HOST:PORT"), or
            None for a local instance.
        num_cpus: CPUs a local instance offers (one per worker: each worker actor asks for one).

    Returns:
        The ``ray`` module and whether this call started it (then the caller shuts it down).

    Raises:
        RayNotInstalled: the extra is missing.
        RuntimeError: a local instance did not come up on loopback (ray was imported before this call
            with the cluster mode on).
    """
    if not ray_installed():
        raise RayNotInstalled()
    if address is None:
        os.environ.update(LOCAL_ENV)  # read when ray is imported, and inherited by its processes
    import ray

    if ray.is_initialized():
        return ray, False
    if address is not None:
        address = resolve_cluster_address(address)
        check_reachable(address)
        try:
            ray.init(address=address, log_to_driver=True)
        except ConnectionError as err:
            raise ValueError(f"no Ray cluster at --ray-address {address} ({str(err).splitlines()[0]}): start one "
                             "(ray start --head) or leave --ray-address out for a local instance") from None
        return ray, True
    ray.init(num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=True)
    node_ips = [n["NodeManagerAddress"] for n in ray.nodes()]
    if not all(is_loopback(ip) for ip in node_ips):
        ray.shutdown()
        raise RuntimeError(f"the local Ray instance came up on {node_ips}, not on loopback: ray was imported before "
                           "gleam_ms started it; set RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 in the environment first")
    return ray, True
