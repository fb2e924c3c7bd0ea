"""Rig of N >= 2 cameras with camera-to-rig poses (spec 2.5, 4.1).

A pose is a Rodrigues rotation vector (radians) plus a translation in metres that maps camera
coordinates to rig coordinates: P_rig = R(rotvec) @ P_cam + t. So t is the camera centre in the rig
frame and the columns of R are the camera axes in the rig frame. Rig frame: X right, Y down, Z front.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ._xp import as_float, namespace
from .cameras import CameraModel


@dataclass(frozen=True)
class Pose:
    """Camera-to-rig pose: rotation vector (rad) and translation (m)."""

    rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_vector(cls, pose6) -> Pose:
        """From the config's [r1, r2, r3, t1, t2, t3]."""
        p = [float(v) for v in pose6]
        return cls(rotvec=tuple(p[:3]), translation_m=tuple(p[3:]))  # type: ignore[arg-type]

    @classmethod
    def from_matrix(cls, rotation: np.ndarray, translation_m) -> Pose:
        rv = Rotation.from_matrix(np.asarray(rotation, dtype=np.float64)).as_rotvec()
        return cls(rotvec=tuple(float(v) for v in rv), translation_m=tuple(float(v) for v in translation_m))

    def as_vector(self) -> list[float]:
        return [*self.rotvec, *self.translation_m]

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) camera-to-rig rotation, float64 (scipy's from_rotvec, active, right-handed)."""
        return Rotation.from_rotvec(np.asarray(self.rotvec, dtype=np.float64)).as_matrix()

    @property
    def centre_m(self) -> np.ndarray:
        """Camera centre in the rig frame, metres, (3,)."""
        return np.asarray(self.translation_m, dtype=np.float64)

    def cam_to_rig_matrix(self) -> np.ndarray:
        """(4, 4) homogeneous camera-to-rig transform."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.centre_m
        return m

    def rig_to_cam_matrix(self) -> np.ndarray:
        """(4, 4) homogeneous rig-to-camera transform (the loaders' `rig2cam`)."""
        return np.linalg.inv(self.cam_to_rig_matrix())

    def cam_to_rig(self, points_cam):
        """Camera-frame points (..., 3) -> rig-frame points (..., 3). numpy or torch."""
        points_cam = as_float(points_cam)
        xp = namespace(points_cam)
        return xp.matvec(self.rotation, points_cam) + xp.const(self.centre_m, points_cam)

    def rig_to_cam(self, points_rig):
        """Rig-frame points (..., 3) -> camera-frame points: R^T (P - t). numpy or torch."""
        points_rig = as_float(points_rig)
        xp = namespace(points_rig)
        return xp.matvec(self.rotation.T, points_rig - xp.const(self.centre_m, points_rig))

    def dirs_cam_to_rig(self, dirs_cam):
        """Directions (..., 3): rotation only."""
        dirs_cam = as_float(dirs_cam)
        return namespace(dirs_cam).matvec(self.rotation, dirs_cam)


@dataclass(frozen=True)
class Rig:
    """Cameras and their camera-to-rig poses. Camera k is stored in folder cam{k+1}."""

    cameras: tuple[CameraModel, ...]
    poses: tuple[Pose, ...]
    names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if len(self.cameras) != len(self.poses):
            raise ValueError(f"rig: {len(self.cameras)} cameras but {len(self.poses)} poses")
        if len(self.cameras) < 2:
            raise ValueError(f"rig: needs at least 2 cameras, got {len(self.cameras)}")
        if not self.names:
            object.__setattr__(self, "names", tuple(f"cam{i + 1}" for i in range(len(self.cameras))))

    @property
    def num_cameras(self) -> int:
        return len(self.cameras)

    def centres_m(self) -> np.ndarray:
        """(N, 3) camera centres in the rig frame, metres."""
        return np.stack([p.centre_m for p in self.poses])

    def radius_m(self) -> float:
        """Largest distance of a camera centre from the rig origin, metres."""
        return float(np.linalg.norm(self.centres_m(), axis=1).max())

    def scaled(self, factor: float) -> Rig:
        """Every camera resampled by `factor` (poses unchanged)."""
        return Rig(tuple(c.scaled(factor) for c in self.cameras), self.poses, self.names)

    def project(self, points_rig, cam_index: int):
        """Rig-frame points (..., 3) -> (col, row) pixels (..., 2) of one camera and validity (FOV)."""
        return self.cameras[cam_index].ray_to_pixel(self.poses[cam_index].rig_to_cam(points_rig))

    def project_all(self, points_rig):
        """Rig-frame points (..., 3) -> pixels (N_cam, ..., 2) and validity (N_cam, ...) for every camera."""
        outs = [self.project(points_rig, i) for i in range(self.num_cameras)]
        xp = namespace(outs[0][0])
        return xp.stack([o[0] for o in outs], 0), xp.stack([o[1] for o in outs], 0)

    def pixel_rays_rig(self, cam_index: int, dtype=np.float64):
        """Origins (3,) and unit rig-frame ray directions (H, W, 3) of every pixel of a camera, validity."""
        rays_cam, valid = self.cameras[cam_index].pixel_rays(dtype)
        pose = self.poses[cam_index]
        return pose.centre_m, pose.dirs_cam_to_rig(rays_cam), valid
