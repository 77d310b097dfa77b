"""The cell description, ``cell.json``: everything a method may know about the cell.

A method learns about the cell from this file and from nothing else (no
constant of the twin stands in for it)::

    {
      "name": "my cell",
      "scanner2robot": [[...], [...], [...], [0, 0, 0, 1]],    (or)
      "calibration": "cal.json",          an `iiir calibrate` output, relative to this file
      "belt": {                                                  (optional)
        "point_in_robot": [x, y, z],      a point on the belt's top surface in R (mm)
        "normal_in_robot": [0, 0, 1],     the belt's upward normal in R
        "direction_in_robot": [1, 0, 0],  the way the belt runs, in R
        "speed_mm_s": 33.8
      },
      "scanner": {                                               (optional)
        "noise_mm": 2.3,                  noise std where parts lie: along the viewing axis,
                                          or [x, y, z] per scanner axis (mm)
        "viewpoints_in_scanner": [[x, y, z], ...]   the scanner's camera centre(s) in S
      },
      "robot": "abb_irb2400",                                    (optional)
      "working_range_x_mm": [-300, 300],  the paper's box range of the camera's X (optional)
      "camera": {                                                (optional)
        "intrinsics": {"fx": .., "fy": .., "cx": .., "cy": .., "dist": [k1, k2, p1, p2, k3]},
        "image_size_px": [640, 480],
        "camera2flange": [[...], ..., [0, 0, 0, 1]]   the inspection camera on the flange (mm)
      },
      "delays": {"loop_s": .., "command_s": ..},                 (optional)
      "provenance": {                     where each value came from (optional)
        "belt.speed_mm_s": {"kind": "measured", "procedure": "...", "n": 240, "std": 0.02},
        ...
      },
      "truth": false                      true: the twin's own truth, for scoring only
    }

``iiir commission --twin inspection --seed S --out cell.json`` measures a cell
on the twin by the procedures an integrator runs (:mod:`iiir.inspect.commission`);
``iiir cell --twin`` writes the twin's commissioned description, ``iiir cell
--twin --truth`` its truth (marked ``"truth": true``).
Without a belt, registration uses the general method; with one, the belt
prior. Unknown fields are refused, so a misspelt field is not silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, model_validator

from iiir.frames import check_transform, invert_transform, make_transform, nearest_rotation
from iiir.io import FileModel, Matrix4, Positive, Vec3, read_json, validated, write_json
from iiir.provenance import Provenance


class BeltFile(FileModel):
    point_in_robot: Vec3
    normal_in_robot: Vec3
    direction_in_robot: Vec3
    speed_mm_s: Positive


class ScannerFile(FileModel):
    noise_mm: Positive | tuple[Positive, Positive, Positive] | None = None
    viewpoints_in_scanner: list[Vec3] | None = Field(default=None, min_length=1)


class IntrinsicsFile(FileModel):
    fx: Positive
    fy: Positive
    cx: float = Field(allow_inf_nan=False)
    cy: float = Field(allow_inf_nan=False)
    dist: list[Annotated[float, Field(allow_inf_nan=False)]] = Field(default=[], max_length=14)


class CameraFile(FileModel):
    intrinsics: IntrinsicsFile
    image_size_px: tuple[Annotated[int, Field(gt=0)], Annotated[int, Field(gt=0)]] = (640, 480)
    camera2flange: Matrix4 | None = None


class DelaysFile(FileModel):
    loop_s: float = Field(ge=0, allow_inf_nan=False)
    command_s: float = Field(ge=0, allow_inf_nan=False)


class ProvenanceFile(FileModel):
    kind: Literal["measured", "input", "truth"]
    procedure: str = ""
    n: int | None = None
    std: float | list[float] | None = None


class CellFile(FileModel):
    """``cell.json`` as written (see the module)."""

    name: str = ""
    scanner2robot: Matrix4 | None = None
    calibration: str | None = None
    belt: BeltFile | None = None
    scanner: ScannerFile | None = None
    robot: str | None = None
    working_range_x_mm: tuple[float, float] | None = None
    camera: CameraFile | None = None
    delays: DelaysFile | None = None
    provenance: dict[str, ProvenanceFile] = {}
    truth: bool = False

    @model_validator(mode="after")
    def _consistent(self):
        if (self.scanner2robot is None) == (self.calibration is None):
            raise ValueError("needs exactly one of 'scanner2robot' or 'calibration'")
        rng = self.working_range_x_mm
        if rng is not None and not (np.all(np.isfinite(rng)) and rng[0] < rng[1]):
            raise ValueError("working_range_x_mm must be [min, max] with min < max")
        return self


def _unit(value, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if np.linalg.norm(v) < 1e-12:
        raise ValueError(f"{what} must not be zero")
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Intrinsics:
    """A camera's intrinsics (pixels; OpenCV's model): focal lengths, principal point, the
    distortion coefficients (k1, k2, p1, p2, k3, ...), the image size."""

    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()
    width: int = 640
    height: int = 480

    @property
    def focal_px(self) -> float:
        """One focal length for scale: the geometric mean of fx and fy."""
        return float(np.sqrt(self.fx * self.fy))

    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def distortion(self) -> np.ndarray:
        return np.asarray(self.dist if self.dist else np.zeros(5), dtype=float)

    def scale_mm_per_px(self, distance_mm: float) -> float:
        """The image scale of a fronto-parallel plane at this distance."""
        return float(distance_mm) / self.focal_px

    def undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) distorted pixels to where an ideal pinhole with the same K puts them."""
        import cv2

        p = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if not self.dist or not np.any(self.dist):
            return p.reshape(-1, 2).copy()
        K = self.K()
        return cv2.undistortPoints(p, K, self.distortion(), P=K).reshape(-1, 2)

    def to_dict(self) -> dict[str, Any]:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "dist": self.dist}


@dataclass(frozen=True)
class CameraCalibration:
    """The inspection camera as the cell knows it: intrinsics and where it sits on the flange."""

    intrinsics: Intrinsics
    camera2flange: np.ndarray | None = None


@dataclass(frozen=True)
class Delays:
    """The control loop's delays (s): a command's way to the arm's motion (``command_s``),
    and from a command to the camera seeing its effect settle (``loop_s``, dead time + lag)."""

    loop_s: float
    command_s: float


@dataclass(frozen=True)
class Belt:
    """The conveyor: its top surface (a point and the upward normal), direction and speed, in R."""

    point_in_robot: np.ndarray
    normal_in_robot: np.ndarray
    direction_in_robot: np.ndarray
    speed_mm_s: float

    @classmethod
    def from_dict(cls, d: Any, what: str = "belt") -> Belt:
        return cls.from_file(validated(BeltFile, d, what), what)

    @classmethod
    def from_file(cls, f: BeltFile, what: str = "belt") -> Belt:
        normal = _unit(f.normal_in_robot, f"{what}.normal_in_robot")
        direction = _unit(f.direction_in_robot, f"{what}.direction_in_robot")
        if abs(direction @ normal) > np.sin(np.radians(5.0)):
            raise ValueError(
                f"{what}.direction_in_robot must lie in the belt's plane (it is "
                f"{np.degrees(np.arcsin(min(abs(direction @ normal), 1.0))):.1f} deg out of it)"
            )
        # the direction, made exactly orthogonal to the normal
        direction = direction - (direction @ normal) * normal
        return cls(
            np.array(f.point_in_robot),
            normal,
            direction / np.linalg.norm(direction),
            float(f.speed_mm_s),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "point_in_robot": self.point_in_robot,
            "normal_in_robot": self.normal_in_robot,
            "direction_in_robot": self.direction_in_robot,
            "speed_mm_s": self.speed_mm_s,
        }

    def belt2robot(self, t: float = 0.0) -> np.ndarray:
        """The belt frame B at time t in R: origin at the belt point carried V t along the
        direction, X the direction, Z the upward normal."""
        z, x = self.normal_in_robot, self.direction_in_robot
        R = np.stack([x, np.cross(z, x), z], axis=1)
        return make_transform(R, self.point_in_robot + self.speed_mm_s * t * x)


def rigid_near(scanner2robot: np.ndarray, point_in_robot: np.ndarray) -> np.ndarray:
    """The rigid transform nearest an (affine) scanner2robot that agrees with it at a point.

    The paper's LSA fit is affine; its nearest rotation (polar decomposition)
    is translated so that it maps that point (in S) where the affine fit does:
    an affine fit's scale would otherwise shift the belt by millimetres.
    """
    A, t = scanner2robot[:3, :3], scanner2robot[:3, 3]
    U = nearest_rotation(A)[0]
    p = np.linalg.solve(A, point_in_robot - t)  # the point in S
    return make_transform(U, A @ p + t - U @ p)


@dataclass(frozen=True)
class Cell:
    """What a real cell knows of itself (see the module docstring)."""

    scanner2robot: np.ndarray
    belt: Belt | None = None
    noise_mm: float | np.ndarray | None = None  # depth noise, or per scanner axis (mm)
    viewpoints_in_scanner: np.ndarray | None = None
    robot: str | None = None
    working_range_x_mm: tuple[float, float] | None = None
    name: str = ""
    camera: CameraCalibration | None = None
    delays: Delays | None = None
    provenance: dict[str, Provenance] = field(default_factory=dict)
    truth: bool = False

    def belt2scanner(self) -> np.ndarray | None:
        """The belt frame at t = 0 in S, rigid (None without a belt)."""
        if self.belt is None:
            return None
        b2r = self.belt.belt2robot(0.0)
        return invert_transform(rigid_near(self.scanner2robot, b2r[:3, 3])) @ b2r

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "scanner2robot": self.scanner2robot}
        if self.belt is not None:
            out["belt"] = self.belt.to_dict()
        scanner = {}
        if self.noise_mm is not None:
            scanner["noise_mm"] = self.noise_mm
        if self.viewpoints_in_scanner is not None:
            scanner["viewpoints_in_scanner"] = self.viewpoints_in_scanner
        if scanner:
            out["scanner"] = scanner
        if self.robot is not None:
            out["robot"] = self.robot
        if self.working_range_x_mm is not None:
            out["working_range_x_mm"] = list(self.working_range_x_mm)
        if self.camera is not None:
            i = self.camera.intrinsics
            out["camera"] = {"intrinsics": i.to_dict(), "image_size_px": [i.width, i.height]}
            if self.camera.camera2flange is not None:
                out["camera"]["camera2flange"] = self.camera.camera2flange
        if self.delays is not None:
            out["delays"] = {"loop_s": self.delays.loop_s, "command_s": self.delays.command_s}
        if self.provenance:
            out["provenance"] = {k: v.to_dict() for k, v in self.provenance.items()}
        if self.truth:
            out["truth"] = True
        return out

    def save(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: Any, base: Path | None = None, what: str = "cell") -> Cell:
        from iiir.inspect.calibration import Calibration

        if not isinstance(d, dict):
            raise ValueError(f"{what} must be a JSON object")
        f: CellFile = validated(CellFile, d, what)
        if f.calibration is not None:
            cal_path = Path(f.calibration)
            if not cal_path.is_absolute() and base is not None:
                cal_path = base / cal_path
            s2r = Calibration.load(cal_path).scanner2robot
        else:
            s2r = check_transform(f.scanner2robot, f"{what}.scanner2robot")
        if abs(np.linalg.det(s2r[:3, :3])) < 1e-9:
            raise ValueError(f"{what}.scanner2robot is singular")
        belt = Belt.from_file(f.belt, f"{what}.belt") if f.belt is not None else None
        noise = viewpoints = None
        if f.scanner is not None:
            if f.scanner.noise_mm is not None:
                noise = np.asarray(f.scanner.noise_mm, dtype=float)
                noise = float(noise) if noise.ndim == 0 else noise
            if f.scanner.viewpoints_in_scanner is not None:
                viewpoints = np.asarray(f.scanner.viewpoints_in_scanner, dtype=float)
        rng = f.working_range_x_mm
        rng = None if rng is None else (float(rng[0]), float(rng[1]))
        camera = None
        if f.camera is not None:
            i, (w, h) = f.camera.intrinsics, f.camera.image_size_px
            intr = Intrinsics(i.fx, i.fy, i.cx, i.cy, tuple(i.dist), int(w), int(h))
            c2f = f.camera.camera2flange
            if c2f is not None:
                c2f = check_transform(c2f, f"{what}.camera.camera2flange", rigid=True)
            camera = CameraCalibration(intr, c2f)
        delays = None if f.delays is None else Delays(f.delays.loop_s, f.delays.command_s)
        prov = {k: Provenance(v.kind, v.procedure, v.n, v.std) for k, v in f.provenance.items()}
        return cls(
            s2r, belt, noise, viewpoints, f.robot, rng, f.name, camera, delays, prov, f.truth
        )

    @classmethod
    def load(cls, path: str | Path) -> Cell:
        p = Path(path)
        return cls.from_dict(read_json(p, "cell file"), p.parent, f"cell file {p}")

    def registration_inputs(self) -> dict[str, Any]:
        """What the cell tells a registration (``register(model, scan, **these)``, as
        ``iiir register --cell`` does): the belt in S, the scanner's viewpoint(s), its noise
        along the viewing axis. Each is None where the cell does not know it."""
        return {
            "belt2scanner": self.belt2scanner(),
            "viewpoint": self.viewpoints_in_scanner,
            "noise_mm": self.depth_noise_mm,
        }

    @property
    def depth_noise_mm(self) -> float | None:
        """The scanner's noise along its viewing axis (the registration's noise)."""
        if self.noise_mm is None:
            return None
        n = np.atleast_1d(self.noise_mm)
        return float(n[-1])
