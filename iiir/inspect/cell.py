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
      "working_range_x_mm": [-300, 300]   the paper's box range of the camera's X (optional)
    }

``iiir cell --twin --out cell.json`` writes the twin's own description.
Without a belt, registration uses the general method; with one, the belt
prior. Unknown fields are refused, so a misspelt field is not silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from iiir.frames import check_transform, invert_transform, make_transform, nearest_rotation
from iiir.io import read_json, write_json

CELL_FIELDS = {
    "name",
    "scanner2robot",
    "calibration",
    "belt",
    "scanner",
    "robot",
    "working_range_x_mm",
}
BELT_FIELDS = {"point_in_robot", "normal_in_robot", "direction_in_robot", "speed_mm_s"}
SCANNER_FIELDS = {"noise_mm", "viewpoints_in_scanner"}


def _vector(value, what: str, n: int = 3) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be {n} numbers") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what} must be {n} finite numbers")
    return v


def _unit(value, what: str) -> np.ndarray:
    v = _vector(value, what)
    if np.linalg.norm(v) < 1e-12:
        raise ValueError(f"{what} must not be zero")
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Belt:
    """The conveyor: its top surface (a point and the upward normal), direction and speed, in R."""

    point_in_robot: np.ndarray
    normal_in_robot: np.ndarray
    direction_in_robot: np.ndarray
    speed_mm_s: float

    @classmethod
    def from_dict(cls, d: Any, what: str = "belt") -> Belt:
        if not isinstance(d, dict):
            raise ValueError(f"{what} must be an object with {', '.join(sorted(BELT_FIELDS))}")
        unknown = set(d) - BELT_FIELDS
        if unknown:
            raise ValueError(f"{what}: unknown field {sorted(unknown)[0]!r}")
        missing = BELT_FIELDS - set(d)
        if missing:
            raise ValueError(f"{what}: missing field {sorted(missing)[0]!r}")
        normal = _unit(d["normal_in_robot"], f"{what}.normal_in_robot")
        direction = _unit(d["direction_in_robot"], f"{what}.direction_in_robot")
        if abs(direction @ normal) > np.sin(np.radians(5.0)):
            raise ValueError(
                f"{what}.direction_in_robot must lie in the belt's plane (it is "
                f"{np.degrees(np.arcsin(min(abs(direction @ normal), 1.0))):.1f} deg out of it)"
            )
        try:
            speed = float(d["speed_mm_s"])
        except (TypeError, ValueError):
            raise ValueError(f"{what}.speed_mm_s must be a number") from None
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"{what}.speed_mm_s must be a positive number of mm/s")
        # the direction, made exactly orthogonal to the normal
        direction = direction - (direction @ normal) * normal
        return cls(
            _vector(d["point_in_robot"], f"{what}.point_in_robot"),
            normal,
            direction / np.linalg.norm(direction),
            speed,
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
        return out

    def save(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: Any, base: Path | None = None, what: str = "cell") -> Cell:
        from iiir.inspect.calibration import Calibration

        if not isinstance(d, dict):
            raise ValueError(f"{what} must be a JSON object")
        unknown = set(d) - CELL_FIELDS
        if unknown:
            raise ValueError(f"{what}: unknown field {sorted(unknown)[0]!r}")
        if ("scanner2robot" in d) == ("calibration" in d):
            raise ValueError(f"{what} needs exactly one of 'scanner2robot' or 'calibration'")
        if "calibration" in d:
            if not isinstance(d["calibration"], str):
                raise ValueError(f"{what}.calibration must be the path of an iiir calibrate output")
            cal_path = Path(d["calibration"])
            if not cal_path.is_absolute() and base is not None:
                cal_path = base / cal_path
            s2r = Calibration.load(cal_path).scanner2robot
        else:
            s2r = check_transform(d["scanner2robot"], f"{what}.scanner2robot")
        if abs(np.linalg.det(s2r[:3, :3])) < 1e-9:
            raise ValueError(f"{what}.scanner2robot is singular")
        belt = Belt.from_dict(d["belt"], f"{what}.belt") if d.get("belt") is not None else None
        noise = viewpoints = None
        scanner = d.get("scanner")
        if scanner is not None:
            if not isinstance(scanner, dict):
                raise ValueError(f"{what}.scanner must be an object")
            unknown = set(scanner) - SCANNER_FIELDS
            if unknown:
                raise ValueError(f"{what}.scanner: unknown field {sorted(unknown)[0]!r}")
            if scanner.get("noise_mm") is not None:
                try:
                    noise = np.asarray(scanner["noise_mm"], dtype=float).reshape(-1)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"{what}.scanner.noise_mm must be a number or [x, y, z] numbers"
                    ) from None
                if noise.shape not in ((1,), (3,)) or not np.all(np.isfinite(noise) & (noise > 0)):
                    raise ValueError(
                        f"{what}.scanner.noise_mm must be a positive number of mm, or three "
                        "(per scanner axis)"
                    )
                noise = float(noise[0]) if noise.shape == (1,) else noise
            if scanner.get("viewpoints_in_scanner") is not None:
                try:
                    viewpoints = np.asarray(scanner["viewpoints_in_scanner"], float).reshape(-1, 3)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"{what}.scanner.viewpoints_in_scanner must be a list of [x, y, z]"
                    ) from None
                if not len(viewpoints) or not np.all(np.isfinite(viewpoints)):
                    raise ValueError(
                        f"{what}.scanner.viewpoints_in_scanner must be finite [x, y, z] points"
                    )
        robot = d.get("robot")
        if robot is not None and not isinstance(robot, str):
            raise ValueError(f"{what}.robot must be a robot's name (see `iiir robots`)")
        rng = d.get("working_range_x_mm")
        if rng is not None:
            lo, hi = _vector(rng, f"{what}.working_range_x_mm", 2)
            if not lo < hi:
                raise ValueError(f"{what}.working_range_x_mm must be [min, max] with min < max")
            rng = (float(lo), float(hi))
        return cls(s2r, belt, noise, viewpoints, robot, rng, str(d.get("name", "")))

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
