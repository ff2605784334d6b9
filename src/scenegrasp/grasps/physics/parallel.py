"""Physics jobs over worker processes."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence

from scenegrasp.grasps.physics.checker import PhysicsGraspChecker
from scenegrasp.grasps.physics.config import GraspOutcome, PhysicsConfig, PhysicsJob
from scenegrasp.gripper import PandaGripper
from scenegrasp.utils.worker_lifetime import with_parent_watch

_WORKER: PhysicsGraspChecker | None = None


def _worker_init(config: PhysicsConfig, gripper: PandaGripper) -> None:
    global _WORKER
    _WORKER = PhysicsGraspChecker(config, gripper)


def _worker_run(job: PhysicsJob) -> list[GraspOutcome]:
    if _WORKER is None:
        raise RuntimeError("physics worker process was not initialised")
    return _WORKER.check(job.mesh(), job.object_pose, job.grasp_poses, job.widths)


def check_grasps_parallel(
    jobs: Sequence[PhysicsJob],
    workers: int = 2,
    config: PhysicsConfig | None = None,
    gripper: PandaGripper | None = None,
    start_method: str = "spawn",
) -> list[list[GraspOutcome]]:
    """Run many objects' grasps in a process pool, one PyBullet client per worker process.

    One job (= one object) is the unit of work, so a decomposition is computed once per job and
    worker (set ``config.cache_dir`` to share decompositions between workers and runs). Results
    are in job order and identical to a serial run. ``workers <= 1`` runs in this process.
    ``start_method``: "spawn" (default; safe next to torch / threads) or "fork"/"forkserver";
    with "spawn" a calling script needs the usual ``if __name__ == "__main__":`` guard.
    """
    config = config if config is not None else PhysicsConfig()
    gripper = gripper if gripper is not None else PandaGripper()
    jobs = list(jobs)
    if not jobs:
        return []
    if workers <= 1 or len(jobs) == 1:
        with PhysicsGraspChecker(config, gripper) as checker:
            return [checker.check(j.mesh(), j.object_pose, j.grasp_poses, j.widths) for j in jobs]
    ctx = mp.get_context(start_method)
    initializer, initargs = with_parent_watch(_worker_init, (config, gripper))
    with ctx.Pool(min(workers, len(jobs)), initializer=initializer, initargs=initargs) as pool:
        return pool.map(_worker_run, jobs, chunksize=1)
