"""The ground truth of the digital twin: where the scanner, belt and robot stand.

These are the twin's true values, which the methods must recover; no method
reads them except through simulated measurements. Frames (docs/conventions.md):

- R, the robot base frame: the belt runs along +X, Z points up, the belt's
  top surface is the plane Z = ``BELT_HEIGHT_MM``, its centre line Y = ``BELT_Y_MM``.
- S, the scanner frame: origin at the scanner's optical centre above the
  conveyor entrance, Z_S the viewing axis (pointing down at the belt), X_S
  roughly along the belt, Y_S completing a right-handed frame (roughly -Y_R).
  The mounting is a few degrees off the nominal, as a real bracket would be.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from iiir import paper
from iiir.frames import make_transform

#: Conveyor speed V (mm/s) and direction in R, Section 2 of the paper (one source: iiir.paper).
BELT_SPEED_MM_S = paper.BELT_SPEED_MM_S
BELT_DIRECTION = np.array([1.0, 0.0, 0.0])
#: Height of the belt's top surface and its centre line in R (mm).
BELT_HEIGHT_MM = 0.0
BELT_Y_MM = 650.0

#: Scanner optical centre in R (mm): above the belt, upstream of the robot.
SCANNER_ORIGIN_IN_ROBOT = np.array([-800.0, BELT_Y_MM, 1000.0])
#: Nominal mounting (Z_S down, X_S along the belt) times a small misalignment.
SCANNER_ROTATION = Rotation.from_euler("ZYX", [2.5, -0.8, 181.2], degrees=True)
#: The true scanner-to-robot transform, the paper's R_T_S.
TRUE_SCANNER2ROBOT = make_transform(SCANNER_ROTATION, SCANNER_ORIGIN_IN_ROBOT)

#: The scanner's inspection range in S (mm): lateral box and depth interval.
#: Depth 780-980 mm covers parts up to 220 mm tall on the belt (depth 1000 mm).
INSPECTION_RANGE_LO_IN_SCANNER = np.array([-150.0, -120.0, 780.0])
INSPECTION_RANGE_HI_IN_SCANNER = np.array([150.0, 120.0, 980.0])

#: The twin's working range of the camera's X in R (mm), the paper's [P_x,min, P_x,max]:
#: the middle of the IRB 2400's reach along the belt for the plate (notebook 06).
WORKING_RANGE_X_MM = (-300.0, 300.0)

#: Origin of the belt frame B in R at t = 0: on the belt surface below the scanner.
BELT_ORIGIN_IN_ROBOT = np.array([SCANNER_ORIGIN_IN_ROBOT[0], BELT_Y_MM, BELT_HEIGHT_MM])


def belt2robot(
    t: float, speed_mm_s: float = BELT_SPEED_MM_S, direction: np.ndarray = BELT_DIRECTION
) -> np.ndarray:
    """The belt frame B at time t (s) in R: axes parallel to R, carried along ``direction``."""
    d = np.asarray(direction, dtype=float)
    return make_transform(np.eye(3), BELT_ORIGIN_IN_ROBOT + speed_mm_s * t * d / np.linalg.norm(d))


#: Where the inspection camera really sits on the flange: the design's 100 mm out along the
#: flange's Z (``iiir.kinematics.robot.DEFAULT_CAMERA2FLANGE``), off by what a bracket's
#: tolerances and a camera's mounting leave (about a millimetre, a few tenths of a degree).
TRUE_CAMERA2FLANGE = make_transform(
    Rotation.from_euler("xyz", [0.31, -0.22, 0.46], degrees=True), [0.9, -1.4, 101.7]
)

#: Per-axis scanner noise in S (mm) chosen so that the LSA residuals land on
#: Table 1: sigma = Table-1 std * sqrt(N / (N - 4)) (an affine row fit leaves
#: N - 4 degrees of freedom), i.e. 0.9844, 0.8312, 1.9227 -> 1.005, 0.848,
#: 1.962, less the robot's own share (0.03 mm), rounded.
TABLE1_NOISE_MM = np.array([1.00, 0.85, 1.96])
