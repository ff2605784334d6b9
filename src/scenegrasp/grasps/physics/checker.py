"""One grasp in a freshly reset PyBullet world: open, close, lift, shake, still held?"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet as pb
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.grasps.physics.config import GraspOutcome, GraspResult, PhysicsConfig
from scenegrasp.grasps.physics.decomposition import (
    _decomposition_key,
    _ObjectModel,
    _write_hulls_obj,
    convex_decomposition,
)
from scenegrasp.grasps.physics.hand import hand_urdf
from scenegrasp.gripper import PandaGripper


def _pose_to_pb(pose: np.ndarray) -> tuple[list[float], list[float]]:
    """4x4 -> (position, quaternion xyzw) lists."""
    return list(map(float, pose[:3, 3])), list(
        map(float, Rotation.from_matrix(pose[:3, :3]).as_quat())
    )


def _pb_to_pose(pos: Sequence[float], quat: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat).as_matrix()
    T[:3, 3] = pos
    return T


def _check_rigid(pose: np.ndarray, name: str) -> None:
    R = pose[..., :3, :3]
    eye = np.broadcast_to(np.eye(3), R.shape)
    if not np.allclose(R @ np.swapaxes(R, -1, -2), eye, atol=1e-4) or np.any(np.linalg.det(R) < 0):
        raise ValueError(f"{name} must hold rigid transforms (orthonormal rotation, det +1)")


class PhysicsGraspChecker:
    """Checks grasps by simulation in one PyBullet DIRECT client. Use as a context manager.

    >>> with PhysicsGraspChecker() as checker:  # doctest: +SKIP
    ...     outcomes = checker.check(mesh, np.eye(4), grasp_poses, widths)
    """

    LEFT, RIGHT = 0, 1  # finger link / joint indices of the hand

    def __init__(
        self, config: PhysicsConfig | None = None, gripper: PandaGripper | None = None
    ) -> None:
        self.config = config if config is not None else PhysicsConfig()
        self.gripper = gripper if gripper is not None else PandaGripper()
        self._client = pb.connect(pb.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet (DIRECT)")
        self._tmp = tempfile.mkdtemp(prefix="scenegrasp_physics_")
        self._hand_path = os.path.join(self._tmp, "panda_hand.urdf")
        Path(self._hand_path).write_text(hand_urdf(self.gripper, self.config))
        self._models: dict[str, _ObjectModel] = {}

    # -- lifetime ---------------------------------------------------------------------------
    def close(self) -> None:
        if self._client is not None and self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> PhysicsGraspChecker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; close() is the API
        try:
            self.close()
        except Exception:
            pass

    # -- object model -----------------------------------------------------------------------
    def _object_model(self, mesh: trimesh.Trimesh) -> _ObjectModel:
        key = _decomposition_key(mesh.vertices, mesh.faces, self.config)
        model = self._models.get(key)
        if model is not None:
            return model
        hulls = convex_decomposition(mesh, self.config, client=self._client)
        hull_volumes = np.array([max(h.volume, 0.0) for h in hulls])
        if mesh.is_watertight and mesh.volume > 1e-12:
            volume, com = float(mesh.volume), np.asarray(mesh.center_mass, dtype=np.float64)
        elif hull_volumes.sum() > 1e-12:
            volume = float(hull_volumes.sum())  # overlaps of hulls ignored
            centres = np.array([h.center_mass for h in hulls])
            com = hull_volumes @ centres / hull_volumes.sum()
        else:
            raise ValueError("object mesh has no volume (flat or open): cannot simulate it")
        path = Path(self._tmp) / f"{key}.obj"
        _write_hulls_obj(path, [(h.vertices, h.faces) for h in hulls])
        model = _ObjectModel(str(path), len(hulls), volume, com)
        self._models[key] = model
        return model

    def object_mass(self, mesh: trimesh.Trimesh) -> float:
        """Mass (kg) the object gets: volume x density clamped to ``config.mass_range``."""
        lo, hi = self.config.mass_range
        return float(np.clip(self._object_model(mesh).volume * self.config.density, lo, hi))

    # -- public -----------------------------------------------------------------------------
    def check(
        self,
        mesh: trimesh.Trimesh,
        object_pose: np.ndarray,
        grasp_poses: np.ndarray,
        widths: np.ndarray | float,
    ) -> list[GraspOutcome]:
        """Simulate every grasp on the object, each in a freshly reset world.

        Args:
            mesh: the object at metric scale (metres), in its own frame.
            object_pose: (4, 4) mesh frame -> world.
            grasp_poses: (G, 4, 4) or (4, 4) grasp frames -> world (z = approach, x = closing
                direction, origin at the gripper base, see :func:`scenegrasp.gripper.grasp_pose`).
            widths: (G,) or scalar, grasp widths (m); the hand opens to
                ``min(width + open_margin, w_max)``.
        Returns:
            G outcomes, in order.
        """
        if self._client < 0:
            raise RuntimeError("PhysicsGraspChecker is closed")
        if not isinstance(mesh, trimesh.Trimesh):
            raise TypeError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
        object_pose = np.asarray(object_pose, dtype=np.float64)
        if object_pose.shape != (4, 4):
            raise ValueError(f"object_pose must be (4, 4), got {object_pose.shape}")
        _check_rigid(object_pose, "object_pose")
        poses = np.asarray(grasp_poses, dtype=np.float64)
        if poses.shape == (4, 4):
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"grasp_poses must be (G, 4, 4), got {poses.shape}")
        _check_rigid(poses, "grasp_poses")
        w = np.broadcast_to(np.asarray(widths, dtype=np.float64), (len(poses),))
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("widths must be finite and >= 0")
        model = self._object_model(mesh)
        mass = self.object_mass(mesh)
        return [
            self._run_one(model, mass, object_pose, poses[i], float(w[i]))
            for i in range(len(poses))
        ]

    # -- simulation -------------------------------------------------------------------------
    def _setup_world(self, model: _ObjectModel, mass: float, object_pose: np.ndarray) -> int:
        c, cfg = self._client, self.config
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=cfg.time_step,
            numSubSteps=cfg.sub_steps,
            numSolverIterations=cfg.solver_iterations,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        pb.setGravity(0, 0, 0, physicsClientId=c)
        shape = pb.createCollisionShape(
            pb.GEOM_MESH,
            fileName=model.obj_path,
            collisionFramePosition=list(map(float, -model.com)),
            physicsClientId=c,
        )
        if shape < 0:
            raise RuntimeError(f"PyBullet could not load the object's hulls from {model.obj_path}")
        com_world = object_pose[:3, :3] @ model.com + object_pose[:3, 3]
        body_pose = object_pose.copy()
        body_pose[:3, 3] = com_world
        pos, quat = _pose_to_pb(body_pose)
        obj = pb.createMultiBody(
            baseMass=mass,
            baseCollisionShapeIndex=shape,
            basePosition=pos,
            baseOrientation=quat,
            physicsClientId=c,
        )
        pb.changeDynamics(
            obj, -1, lateralFriction=cfg.object_friction, rollingFriction=0.0,
            spinningFriction=0.0, linearDamping=0.0, angularDamping=0.0, physicsClientId=c,
        )  # fmt: skip
        return obj

    def _load_hand(self, pose: np.ndarray, open_width: float) -> tuple[int, int]:
        c, cfg = self._client, self.config
        pos, quat = _pose_to_pb(pose)
        hand = pb.loadURDF(self._hand_path, pos, quat, useFixedBase=False, physicsClientId=c)
        for j in (self.LEFT, self.RIGHT):
            pb.resetJointState(hand, j, open_width / 2.0, physicsClientId=c)
            pb.setJointMotorControl2(
                hand, j, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=cfg.finger_force,
                physicsClientId=c,
            )  # fmt: skip
            pb.changeDynamics(
                hand, j, lateralFriction=cfg.pad_friction,
                spinningFriction=cfg.pad_spinning_friction, physicsClientId=c,
            )  # fmt: skip
        pb.changeDynamics(hand, -1, lateralFriction=cfg.pad_friction, physicsClientId=c)
        if cfg.finger_coupling_force > 0:  # Panda fingers are mechanically coupled (mimic)
            gear = pb.createConstraint(
                hand, self.LEFT, hand, self.RIGHT, pb.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0],
                physicsClientId=c,
            )  # fmt: skip
            pb.changeConstraint(
                gear, gearRatio=-1, maxForce=cfg.finger_coupling_force, physicsClientId=c
            )
        cid = pb.createConstraint(
            hand, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, childFrameOrientation=quat,
            physicsClientId=c,
        )  # fmt: skip
        pb.changeConstraint(cid, pos, quat, maxForce=cfg.hand_max_force, physicsClientId=c)
        return hand, cid

    def _penetration(self, hand: int, obj: int) -> float:
        """Deepest hand-object overlap (m, >= 0) in the current configuration."""
        pb.performCollisionDetection(physicsClientId=self._client)
        pts = pb.getClosestPoints(hand, obj, 0.0, physicsClientId=self._client)
        return max((-p[8] for p in pts), default=0.0)

    def _finger_contacts(self, hand: int, obj: int) -> tuple[bool, bool]:
        c, tol = self._client, self.config.contact_tol
        return tuple(  # type: ignore[return-value]
            len(pb.getClosestPoints(hand, obj, tol, linkIndexA=j, physicsClientId=c)) > 0
            for j in (self.LEFT, self.RIGHT)
        )

    def _opening(self, hand: int) -> float:
        c = self._client
        return sum(pb.getJointState(hand, j, physicsClientId=c)[0] for j in (self.LEFT, self.RIGHT))

    def _run_one(
        self, model: _ObjectModel, mass: float, object_pose: np.ndarray, pose: np.ndarray,
        width: float,
    ) -> GraspOutcome:  # fmt: skip
        c, cfg, dt = self._client, self.config, self.config.time_step
        obj = self._setup_world(model, mass, object_pose)
        open_width = min(width + cfg.open_margin, self.gripper.max_width)
        hand, cid = self._load_hand(pose, open_width)
        obj_start = _pb_to_pose(*pb.getBasePositionAndOrientation(obj, physicsClientId=c))
        sim_time = 0.0

        def displacement() -> tuple[tuple[float, float, float], float]:
            now = _pb_to_pose(*pb.getBasePositionAndOrientation(obj, physicsClientId=c))
            dR = now[:3, :3] @ obj_start[:3, :3].T
            angle = float(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
            d = now[:3, 3] - obj_start[:3, 3]
            return (float(d[0]), float(d[1]), float(d[2])), angle

        def object_in_hand() -> np.ndarray:
            h = _pb_to_pose(*pb.getBasePositionAndOrientation(hand, physicsClientId=c))
            o = _pb_to_pose(*pb.getBasePositionAndOrientation(obj, physicsClientId=c))
            return np.linalg.inv(h) @ o

        def outcome(result: GraspResult, slip: float | None = None) -> GraspOutcome:
            d, r = displacement()
            return GraspOutcome(
                result, float(np.linalg.norm(d)), r, slip, self._opening(hand), sim_time, d
            )

        if self._penetration(hand, obj) > cfg.start_penetration_tol:
            return outcome(GraspResult.COLLISION_AT_START)

        # close (gravity off), stop once both fingers have stalled
        for j in (self.LEFT, self.RIGHT):
            pb.setJointMotorControl2(
                hand, j, pb.VELOCITY_CONTROL, targetVelocity=-cfg.closing_speed,
                force=cfg.finger_force, physicsClientId=c,
            )  # fmt: skip
        n_close = max(1, round(cfg.close_time / dt))
        check_every = max(1, round(0.02 / dt))
        for k in range(n_close):
            pb.stepSimulation(physicsClientId=c)
            sim_time += dt
            if k % check_every == check_every - 1 and k * dt > 0.05:
                vel = [pb.getJointState(hand, j, physicsClientId=c)[1] for j in (0, 1)]
                if max(abs(v) for v in vel) < 0.05 * cfg.closing_speed:
                    break
        for _ in range(round(cfg.settle_time / dt)):
            pb.stepSimulation(physicsClientId=c)
            sim_time += dt
        if not all(self._finger_contacts(hand, obj)):
            return outcome(GraspResult.NO_CONTACT_AFTER_CLOSE)
        rel0 = object_in_hand()

        # gravity on; lift, shake, hold: move the constraint's pivot along a smooth trajectory
        g = cfg.gravity * np.asarray(cfg.gravity_direction) / np.linalg.norm(cfg.gravity_direction)
        pb.setGravity(*map(float, g), physicsClientId=c)
        up, p0, R0 = cfg.up, pose[:3, 3].copy(), pose[:3, :3].copy()
        n_lift = round(cfg.lift_time / dt)
        n_shake = (
            round(cfg.shake_cycles / cfg.shake_frequency / dt) if cfg.shake_frequency > 0 else 0
        )
        n_hold = round(cfg.hold_time / dt)
        omega = 2 * math.pi * cfg.shake_frequency
        for k in range(n_lift + n_shake + n_hold):
            if k < n_lift:
                s = 0.5 - 0.5 * math.cos(math.pi * (k + 1) / n_lift)
                pos, R = p0 + up * cfg.lift_height * s, R0
            elif k < n_lift + n_shake:
                # smooth envelope (zero value and slope at both ends) x oscillation: vertical
                # translation and a wobble about the hand's own x and y axes (90 deg apart)
                t = (k - n_lift + 1) * dt
                env = math.sin(math.pi * (k - n_lift + 1) / n_shake) ** 2
                osc_s, osc_c = env * math.sin(omega * t), env * math.cos(omega * t)
                pos = p0 + up * (cfg.lift_height + cfg.shake_translation * osc_s)
                rot = [cfg.shake_rotation * osc_s, cfg.shake_rotation * osc_c, 0.0]
                R = R0 @ Rotation.from_rotvec(rot).as_matrix()
            else:
                pos, R = p0 + up * cfg.lift_height, R0
            quat = Rotation.from_matrix(R).as_quat()
            pb.changeConstraint(
                cid, list(map(float, pos)), list(map(float, quat)), maxForce=cfg.hand_max_force,
                physicsClientId=c,
            )  # fmt: skip
            pb.stepSimulation(physicsClientId=c)
            sim_time += dt
            if cfg.early_exit and k % check_every == check_every - 1:
                if not any(self._finger_contacts(hand, obj)):
                    slip = float(np.linalg.norm(object_in_hand()[:3, 3] - rel0[:3, 3]))
                    return outcome(GraspResult.DROPPED, slip)
        slip = float(np.linalg.norm(object_in_hand()[:3, 3] - rel0[:3, 3]))
        held = all(self._finger_contacts(hand, obj))
        return outcome(GraspResult.HELD if held else GraspResult.DROPPED, slip)
