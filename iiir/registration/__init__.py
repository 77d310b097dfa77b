"""CAD-to-scan registration (Section 3, Eq. (7)): the part's pose in the scan, honestly graded.

One file a concern:

| module | what |
|---|---|
| ``model`` | the model (samples, normals, mesh) and its caches; ``load_model`` |
| ``prepared`` | a model's preparation kept on disk between processes |
| ``scanstats`` | what a scan says of itself: spacing, noise, outliers, viewpoint |
| ``steps`` | Open3D building blocks: cleaning, FPFH, RANSAC (the paper), FGR, ICP |
| ``search`` | the view search and the belt prior on distance fields |
| ``surface`` | refinement against the exact surface (ray residuals) |
| ``symmetry`` | the model's own symmetries, the canonical pose |
| ``visibility`` | what the scanner should see of the posed model |
| ``verify`` | scores, the status rules |
| ``problem`` | what every method receives and proposes |
| ``settle`` | the contenders refined, the turned twins, the finish |
| ``grade`` | support, belt rest, slides, the status |
| ``methods`` | the method registry and :func:`register` |
| ``scan`` | a scan as a method receives it (points), read and written |
| ``result`` | :class:`RegistrationResult` (save and load) |

Open3D types stay inside this package; results are numpy.
"""

from iiir.native import quiet_open3d
from iiir.registration.grade import rests_on_belt
from iiir.registration.methods import METHODS, default_method, register
from iiir.registration.model import CLOUD_EXTENSIONS, Model, load_model
from iiir.registration.pose import PoseErrors, carry_normal, carry_target, pose_errors
from iiir.registration.result import STATUSES, RegistrationResult
from iiir.registration.scan import Scan, read_scan, write_scan
from iiir.registration.scanstats import ScanStats, estimate_viewpoint, scan_stats
from iiir.registration.settle import principal_turns
from iiir.registration.steps import (
    clean_scan,
    fgr,
    paper_pipeline,
    preprocess,
    refine_icp,
    to_cloud,
)
from iiir.registration.surface import refine_surface
from iiir.registration.symmetry import Symmetries, canonical, model_symmetries
from iiir.registration.verify import Candidate, PoseStd, decide, pose_distance, pose_std

__all__ = [
    "CLOUD_EXTENSIONS",
    "METHODS",
    "STATUSES",
    "Candidate",
    "Model",
    "RegistrationResult",
    "Scan",
    "ScanStats",
    "Symmetries",
    "canonical",
    "carry_normal",
    "carry_target",
    "clean_scan",
    "decide",
    "default_method",
    "estimate_viewpoint",
    "fgr",
    "load_model",
    "model_symmetries",
    "paper_pipeline",
    "pose_distance",
    "pose_errors",
    "pose_std",
    "PoseErrors",
    "PoseStd",
    "preprocess",
    "principal_turns",
    "quiet_open3d",
    "refine_icp",
    "refine_surface",
    "register",
    "rests_on_belt",
    "read_scan",
    "scan_stats",
    "to_cloud",
    "write_scan",
]
