"""``simulate_grasps``: the grasp-trial simulator over many grasps, in parallel Ray tasks.

Each task builds its own simulator and runs a contiguous chunk; chunks come back in order, and a
trial depends only on its grasp, so results are the same whatever the number of workers.
"""

from __future__ import annotations

import numpy as np

from dexgrasp_system.grasp.representation import check_grasps
from dexgrasp_system.objects.model import ObjectModel
from dexgrasp_system.sim.protocol import Protocol, load_protocol
from dexgrasp_system.sim.trial import GraspTrialSimulator, TrialResults


def _run_chunk(obj: ObjectModel, protocol: Protocol, grasps: np.ndarray) -> TrialResults:
    return GraspTrialSimulator(obj, protocol).run(grasps)


def ensure_ray(num_workers: int | None = None, address: str | None = None):
    """Starts (or connects to) Ray: a local instance with ``num_workers`` CPUs, or a cluster at ``address``."""
    try:
        import ray
    except ImportError as e:  # pragma: no cover - ray is a declared dependency
        raise ImportError("parallel simulation needs ray: pip install 'ray>=2.9'") from e
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_workers, include_dashboard=False, log_to_driver=False,
                     configure_logging=False, _node_ip_address="127.0.0.1")
    return ray


def simulate_grasps(obj: ObjectModel, grasps_M, protocol: Protocol | str, num_workers: int = 1,
                    chunk_size: int | None = None, ray_address: str | None = None) -> TrialResults:
    """Simulates grasps (B, 25) in the object frame M under a protocol; returns per-grasp results.

    ``num_workers`` > 1 (or a ``ray_address``) spreads chunks of grasps over Ray tasks.
    """
    g = check_grasps(grasps_M).double().numpy()
    protocol = load_protocol(protocol)
    if g.shape[0] == 0:
        raise ValueError("no grasps to simulate")
    if num_workers <= 1 and ray_address is None:
        return _run_chunk(obj, protocol, g)
    ray = ensure_ray(num_workers, ray_address)
    size = chunk_size or max(1, int(np.ceil(g.shape[0] / max(num_workers, 1))))
    remote = ray.remote(num_cpus=1)(_run_chunk)
    obj_ref = ray.put(obj)
    futures = [remote.remote(obj_ref, protocol, g[i:i + size]) for i in range(0, g.shape[0], size)]
    return TrialResults.concatenate(ray.get(futures))
