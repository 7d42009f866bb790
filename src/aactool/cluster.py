"""Starting or joining Ray: the one place that does it, for seed grids (Tune trials) and for a
sharded population (actors). Imported only when ``--ray`` is asked for."""
from __future__ import annotations

from .errors import UsageError


def require_ray():
    try:
        import ray  # noqa: F401
        from ray import tune  # noqa: F401
    except ImportError:
        raise UsageError("--ray needs Ray Tune", "python -m pip install 'aactool[ray]'") from None


def init(address: str | None) -> None:
    """Connect to a cluster (``address``: ``auto``, ``ray://...`` or ``host:port``), or start a
    local Ray on this machine (``local`` / None)."""
    require_ray()
    import ray
    if ray.is_initialized():
        return
    if address in (None, "", "local"):
        ray.init(include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    else:
        ray.init(address=address, logging_level="ERROR", log_to_driver=False)


def check_gpus(address: str | None, gpus: float, key: str) -> None:
    """A local Ray without GPUs would keep GPU trials or actors pending for ever: say so instead."""
    if gpus <= 0 or address not in (None, "", "local"):
        return  # a cluster may add GPU nodes as it scales
    import ray
    have = float(ray.cluster_resources().get("GPU", 0))
    if have < gpus:
        raise UsageError(f"{key}={gpus:g}, but this machine's Ray has {have:g} GPUs",
                         f"drop --set {key}, or run on a cluster with GPU nodes (--ray auto)")
